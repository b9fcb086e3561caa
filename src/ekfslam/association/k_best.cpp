#include "ekfslam/association/k_best.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <Eigen/LU>
#include <fmt/format.h>

namespace ekfslam::association {

std::vector<ScoredAssociation> k_best_associations(const CompatibilityTable& table,
                                                   const std::vector<double>& no_landmark_cost,
                                                   double distance_cap, std::size_t keep,
                                                   const std::function<bool(const Association&)>& accept,
                                                   std::size_t max_leaves) {
  const std::size_t n = table.reading_count();
  if (no_landmark_cost.size() != n) {
    throw std::invalid_argument(fmt::format("k_best_associations: {} no-landmark costs for {} readings",
                                            no_landmark_cost.size(), n));
  }
  double leaves = 1.0;
  for (const auto& candidates : table.candidates) leaves *= static_cast<double>(candidates.size() + 1);
  if (leaves > static_cast<double>(max_leaves)) {
    throw std::invalid_argument(fmt::format("k_best_associations: {:.0f} interpretations exceed the cap of {}",
                                            leaves, max_leaves));
  }
  // Pairing costs once per candidate.
  std::vector<std::vector<double>> pairing_cost(n);
  for (std::size_t k = 0; k < n; ++k) {
    for (const Candidate& c : table.candidates[k]) {
      pairing_cost[k].push_back(std::min(c.distance_squared, distance_cap) + std::log(c.S.determinant()));
    }
  }
  std::vector<ScoredAssociation> all;
  ScoredAssociation partial{empty_association(table), 0.0};
  const auto search = [&](const auto& self, std::size_t k) -> void {
    if (k == n) {
      all.push_back(partial);
      return;
    }
    // No landmark for this reading.
    partial.cost += no_landmark_cost[k];
    self(self, k + 1);
    partial.cost -= no_landmark_cost[k];
    for (std::size_t c = 0; c < table.candidates[k].size(); ++c) {
      const LandmarkId id = table.candidates[k][c].landmark;
      const auto& taken = partial.association.landmark_of_reading;
      if (std::find(taken.begin(), taken.begin() + static_cast<std::ptrdiff_t>(k), id) !=
          taken.begin() + static_cast<std::ptrdiff_t>(k)) {
        continue;  // one reading per landmark per scan
      }
      partial.association.landmark_of_reading[k] = id;
      partial.association.candidate_of_reading[k] = static_cast<int>(c);
      ++partial.association.pairings;
      partial.association.distance_squared += table.candidates[k][c].distance_squared;
      partial.cost += pairing_cost[k][c];
      self(self, k + 1);
      partial.cost -= pairing_cost[k][c];
      partial.association.distance_squared -= table.candidates[k][c].distance_squared;
      --partial.association.pairings;
      partial.association.candidate_of_reading[k] = -1;
      partial.association.landmark_of_reading[k] = kNoLandmark;
    }
  };
  search(search, 0);
  std::stable_sort(all.begin(), all.end(),
                   [](const ScoredAssociation& a, const ScoredAssociation& b) { return a.cost < b.cost; });
  std::vector<ScoredAssociation> best;
  for (ScoredAssociation& a : all) {
    if (best.size() == keep) break;
    if (!accept || accept(a.association)) best.push_back(std::move(a));
  }
  return best;
}

}  // namespace ekfslam::association
