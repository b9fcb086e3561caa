#include "ekfslam/association/compatibility.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>

#include "ekfslam/core/chi_square.hpp"

namespace ekfslam::association {

using Eigen::Index;
using Eigen::MatrixXd;

double chi_square_gate(double probability, Index dof) {
  struct Gates {
    double probability;
    std::vector<double> of_dof;  // NaN = not computed yet
  };
  thread_local std::vector<Gates> cache;
  auto it = std::find_if(cache.begin(), cache.end(),
                         [&](const Gates& g) { return g.probability == probability; });
  if (it == cache.end()) {
    if (cache.size() >= 8) cache.erase(cache.begin());
    cache.push_back({probability, {}});
    it = cache.end() - 1;
  }
  const auto d = static_cast<std::size_t>(std::max<Index>(dof, 0));
  if (it->of_dof.size() <= d) it->of_dof.resize(d + 1, std::numeric_limits<double>::quiet_NaN());
  double& gate = it->of_dof[d];
  if (std::isnan(gate)) gate = chi_square_quantile(probability, static_cast<double>(dof));
  return gate;
}

CompatibilityTable individual_compatibility(const EkfSlam& filter, std::size_t reading_count,
                                            const std::vector<LandmarkId>& landmarks,
                                            const LinearizeFunction& linearize,
                                            const CompatibilityOptions& options) {
  CompatibilityTable table;
  table.gate_probability = options.gate_probability;
  table.candidates.resize(reading_count);
  auto gate = [&](Index dof) { return chi_square_gate(options.gate_probability, dof); };
  for (std::size_t i = 0; i < reading_count; ++i) {
    auto& list = table.candidates[i];
    for (const LandmarkId id : landmarks) {
      if (options.pair_filter && !options.pair_filter(i, id)) {
        ++table.pairs_filtered;
        continue;
      }
      std::optional<LinearizedObservation> obs = linearize(i, id);
      if (!obs) continue;
      ++table.pairs_tested;
      MatrixXd S = filter.innovation_covariance(*obs);
      const Eigen::LLT<MatrixXd> llt(S);
      if (llt.info() != Eigen::Success) continue;
      const double d2 = obs->innovation.dot(llt.solve(obs->innovation));
      if (!(d2 <= gate(obs->size()))) continue;  // also drops NaN
      list.push_back(Candidate{id, d2, std::move(*obs), std::move(S)});
    }
    std::stable_sort(list.begin(), list.end(), [](const Candidate& a, const Candidate& b) {
      return a.distance_squared < b.distance_squared;
    });
    if (options.max_candidates_per_reading > 0 &&
        list.size() > options.max_candidates_per_reading) {
      list.resize(options.max_candidates_per_reading);
    }
  }
  return table;
}

Association empty_association(const CompatibilityTable& table) {
  Association a;
  a.landmark_of_reading.assign(table.reading_count(), kNoLandmark);
  a.candidate_of_reading.assign(table.reading_count(), -1);
  return a;
}

MatrixXd cross_covariance(const EkfSlam& filter, const LinearizedObservation& a,
                          const LinearizedObservation& b) {
  MatrixXd C = MatrixXd::Zero(a.size(), b.size());
  // Only the blocks H touches: O(1) in the state size (covariance() would copy all of P).
  for (const auto& ba : a.H) {
    for (const auto& bb : b.H) {
      C.block(ba.row, bb.row, ba.J.rows(), bb.J.rows()).noalias() +=
          ba.J * filter.covariance_block(ba.col, bb.col, ba.J.cols(), bb.J.cols()) *
          bb.J.transpose();
    }
  }
  return C;
}

LinearizedObservation stack_pairings(const CompatibilityTable& table,
                                     const Association& association) {
  std::vector<LinearizedObservation> chosen;
  for (std::size_t i = 0; i < association.candidate_of_reading.size(); ++i) {
    if (association.candidate_of_reading[i] < 0) continue;
    chosen.push_back(association.chosen(table, i).observation);
  }
  return stack_observations(chosen);
}

double joint_distance_squared(const EkfSlam& filter, const CompatibilityTable& table,
                              const Association& association) {
  const LinearizedObservation joint = stack_pairings(table, association);
  if (joint.size() == 0) return 0.0;
  return filter.mahalanobis_squared(joint);
}

bool jointly_compatible(const EkfSlam& filter, const CompatibilityTable& table,
                        const Association& association, double probability) {
  const LinearizedObservation joint = stack_pairings(table, association);
  if (joint.size() == 0) return true;
  return filter.mahalanobis_squared(joint) <= chi_square_gate(probability, joint.size());
}

}  // namespace ekfslam::association
