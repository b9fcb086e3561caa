#include "ekfslam/association/k_best.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <fmt/format.h>

namespace ekfslam::association {

double pairing_cost(double distance_squared, const Eigen::MatrixXd& S, double distance_cap) {
  return std::min(distance_squared, distance_cap) + std::log(S.determinant());
}

std::vector<ScoredAssociation> k_best_associations(const CompatibilityTable& table,
                                                   const std::vector<double>& no_landmark_cost,
                                                   double distance_cap, std::size_t keep,
                                                   const std::function<bool(const Association&)>& accept,
                                                   std::size_t max_leaves) {
  std::vector<std::vector<double>> costs(table.reading_count());
  for (std::size_t k = 0; k < table.reading_count(); ++k) {
    for (const Candidate& c : table.candidates[k]) {
      costs[k].push_back(association::pairing_cost(c.distance_squared, c.S, distance_cap));
    }
  }
  return k_best_associations(table, costs, no_landmark_cost, keep, accept, max_leaves);
}

std::vector<ScoredAssociation> k_best_associations(const CompatibilityTable& table,
                                                   const std::vector<std::vector<double>>& pairing_cost,
                                                   const std::vector<double>& no_landmark_cost, std::size_t keep,
                                                   const std::function<bool(const Association&)>& accept,
                                                   std::size_t max_leaves) {
  const std::size_t n = table.reading_count();
  if (no_landmark_cost.size() != n || pairing_cost.size() != n) {
    throw std::invalid_argument(fmt::format("k_best_associations: {} no-landmark and {} pairing costs for {} readings",
                                            no_landmark_cost.size(), pairing_cost.size(), n));
  }
  for (std::size_t k = 0; k < n; ++k) {
    if (pairing_cost[k].size() != table.candidates[k].size()) {
      throw std::invalid_argument(fmt::format("k_best_associations: reading {} has {} candidates but {} pairing costs",
                                              k, table.candidates[k].size(), pairing_cost[k].size()));
    }
  }
  // A lower bound on what the readings from k on add (each its cheapest option,
  // ignoring the one-to-one constraint), for pruning.
  std::vector<double> bound_from(n + 1, 0.0);
  for (std::size_t k = n; k-- > 0;) {
    double cheapest = no_landmark_cost[k];
    for (double c : pairing_cost[k]) cheapest = std::min(cheapest, c);
    bound_from[k] = bound_from[k + 1] + cheapest;
  }
  // Depth-first, cutting every branch that cannot beat the keep-th best accepted leaf.
  std::vector<ScoredAssociation> best;  // sorted, at most `keep`
  std::size_t leaves = 0;
  ScoredAssociation partial{empty_association(table), 0.0};
  const auto worst_kept = [&] {
    return best.size() < keep ? std::numeric_limits<double>::infinity() : best.back().cost;
  };
  // The cost travels down the path (not added and taken back), so a leaf's cost does
  // not depend on which branches were cut before it.
  const auto search = [&](const auto& self, std::size_t k, double cost) -> void {
    if (cost + bound_from[k] >= worst_kept()) return;
    if (k == n) {
      if (++leaves > max_leaves) {
        throw std::invalid_argument(
            fmt::format("k_best_associations: more than {} interpretations to score", max_leaves));
      }
      if (accept && !accept(partial.association)) return;
      partial.cost = cost;
      const auto at = std::upper_bound(best.begin(), best.end(), cost,
                                       [](double c, const ScoredAssociation& a) { return c < a.cost; });
      best.insert(at, partial);
      if (best.size() > keep) best.pop_back();
      return;
    }
    // No landmark for this reading.
    self(self, k + 1, cost + no_landmark_cost[k]);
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
      self(self, k + 1, cost + pairing_cost[k][c]);
      partial.association.distance_squared -= table.candidates[k][c].distance_squared;
      --partial.association.pairings;
      partial.association.candidate_of_reading[k] = -1;
      partial.association.landmark_of_reading[k] = kNoLandmark;
    }
  };
  if (keep > 0) search(search, 0, 0.0);
  return best;
}

double joint_association_cost(const EkfSlam& filter, const CompatibilityTable& table, const Association& association,
                              const std::vector<std::vector<double>>& pairing_costs,
                              const std::vector<double>& no_landmark_cost, double distance_cap,
                              const std::function<Eigen::MatrixXd(std::size_t, const Candidate&)>& extra_noise) {
  const std::size_t n = table.reading_count();
  if (no_landmark_cost.size() != n || pairing_costs.size() != n || association.candidate_of_reading.size() != n ||
      association.landmark_of_reading.size() != n) {
    throw std::invalid_argument(fmt::format(
        "joint_association_cost: {} no-landmark costs, {} pairing costs and an association of {} for {} readings",
        no_landmark_cost.size(), pairing_costs.size(), association.candidate_of_reading.size(), n));
  }
  double cost = 0.0;
  Association inside = association;
  for (std::size_t k = 0; k < n; ++k) {
    const int c = association.candidate_of_reading[k];
    if (c < 0) {
      cost += no_landmark_cost[k];
      continue;
    }
    if (static_cast<std::size_t>(c) >= pairing_costs[k].size()) {
      throw std::invalid_argument(fmt::format("joint_association_cost: reading {} has {} pairing costs, candidate {}",
                                              k, pairing_costs[k].size(), c));
    }
    if (association.chosen(table, k).distance_squared > distance_cap) {
      cost += pairing_costs[k][static_cast<std::size_t>(c)];
      inside.landmark_of_reading[k] = kNoLandmark;
      inside.candidate_of_reading[k] = -1;
      --inside.pairings;
    }
  }
  if (inside.pairings <= 0) return cost;
  const LinearizedObservation joint = stack_pairings(table, inside);
  Eigen::MatrixXd S = filter.innovation_covariance(joint);
  if (extra_noise) {
    Eigen::Index row = 0;
    for (std::size_t k = 0; k < n; ++k) {
      if (inside.candidate_of_reading[k] < 0) continue;
      const Candidate& chosen = inside.chosen(table, k);
      const Eigen::Index dof = chosen.observation.innovation.size();
      S.block(row, row, dof, dof) += extra_noise(k, chosen);
      row += dof;
    }
  }
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(S);
  const Eigen::VectorXd& v = joint.innovation;
  return cost + v.dot(ldlt.solve(v)) + ldlt.vectorD().array().log().sum();
}

}  // namespace ekfslam::association
