#pragma once
// Data association with unknown correspondences, independent of the observation
// model: the caller linearises "reading i as landmark j" with its own sensor model
// (range-bearing, laser-camera, ceiling camera, ...) and this module scores and
// chooses pairings from the filter's covariance blocks.
//
// The pieces:
//   individual_compatibility   every (reading, candidate landmark) pair, squared
//                              Mahalanobis distance with S from
//                              EkfSlam::innovation_covariance (O(1) in the state
//                              size), gated on the chi-square quantile; optional
//                              cheap pre-filter of pairs before they are linearised;
//   nearest_neighbour.hpp      NN (shared or one-to-one by lowest distance) and GNN
//                              (optimal assignment on the gated pairs);
//   jcbb.hpp                   joint compatibility branch and bound;
//   associate.hpp              one entry point choosing among them.

#include <Eigen/Core>
#include <cstddef>
#include <functional>
#include <optional>
#include <vector>

#include "ekfslam/core/ekf_slam.hpp"

namespace ekfslam::association {

/// "No landmark": the reading stays unpaired (new landmark, clutter, ambiguous).
inline constexpr LandmarkId kNoLandmark = -1;

/// chi_square_quantile(probability, dof), memoised per thread: the association asks
/// for the same few gates every scan, and each quantile costs a bisection of the
/// incomplete gamma function (tens of microseconds).
double chi_square_gate(double probability, Eigen::Index dof);

/// Linearises reading `reading` as an observation of landmark `landmark` at the
/// current mean: innovation z - h(x), Jacobian blocks, noise. Returns nothing when
/// that landmark cannot have produced the reading at all (behind a camera, under
/// the sensor); such a pair is not a candidate.
using LinearizeFunction =
    std::function<std::optional<LinearizedObservation>(std::size_t reading, LandmarkId landmark)>;

/// A cheap test of a pair before it is linearised (e.g. the Euclidean distance in
/// the map between the reading's placement and the landmark): false skips the pair.
using PairFilter = std::function<bool(std::size_t reading, LandmarkId landmark)>;

struct CompatibilityOptions {
  /// Individual gate: a pair is a candidate if its squared Mahalanobis distance is
  /// at most the chi-square quantile of this probability for the observation's dof.
  double gate_probability = 0.9999;
  /// Optional pre-filter, applied before linearising.
  PairFilter pair_filter;
  /// Keep at most this many candidates per reading, the most compatible (0 = all).
  /// Bounds JCBB's branching factor in a crowded scan.
  std::size_t max_candidates_per_reading = 0;
};

/// One individually compatible pairing of a reading.
struct Candidate {
  LandmarkId landmark = kNoLandmark;
  double distance_squared = 0.0;      ///< v^T S^-1 v
  LinearizedObservation observation;  ///< as linearised for this landmark
  Eigen::MatrixXd S;                  ///< its innovation covariance H P H^T + R
};

struct CompatibilityTable {
  /// Per reading, its candidates in ascending distance, all within the gate.
  std::vector<std::vector<Candidate>> candidates;
  double gate_probability = 0.9999;
  std::size_t pairs_filtered = 0;  ///< pairs skipped by the pre-filter
  std::size_t pairs_tested = 0;    ///< pairs linearised and scored

  std::size_t reading_count() const { return candidates.size(); }
  bool has_candidate(std::size_t reading) const { return !candidates[reading].empty(); }
};

/// Scores every reading against every landmark in `landmarks` (the caller's
/// candidate set, e.g. the landmarks near the sensor's footprint). Cost
/// O(readings x landmarks) small products, independent of the state size.
/// Pairs whose S is not positive definite are dropped.
CompatibilityTable individual_compatibility(const EkfSlam& filter, std::size_t reading_count,
                                            const std::vector<LandmarkId>& landmarks,
                                            const LinearizeFunction& linearize,
                                            const CompatibilityOptions& options = {});

/// The result of any association method.
struct Association {
  /// Per reading, the landmark it is paired with, or kNoLandmark.
  std::vector<LandmarkId> landmark_of_reading;
  /// Per reading, the index of the chosen pairing in the table's candidates, or -1.
  std::vector<int> candidate_of_reading;
  int pairings = 0;
  /// Squared Mahalanobis distance of the chosen pairings: joint (all pairings
  /// stacked, cross-covariances included) for JCBB; the sum of the individual
  /// distances for NN and GNN.
  double distance_squared = 0.0;
  std::size_t nodes = 0;  ///< JCBB: interpretation-tree nodes visited
  bool complete = true;   ///< JCBB: false if the node cap cut the search short

  /// The candidate chosen for a reading (undefined if unpaired).
  const Candidate& chosen(const CompatibilityTable& table, std::size_t reading) const {
    return table.candidates[reading][static_cast<std::size_t>(candidate_of_reading[reading])];
  }
};

/// An association with every reading unpaired, sized for the table.
Association empty_association(const CompatibilityTable& table);

/// H_a P H_b^T from the covariance blocks the two Jacobians touch (the
/// cross-covariance of two innovations; their noises are independent).
Eigen::MatrixXd cross_covariance(const EkfSlam& filter, const LinearizedObservation& a,
                                 const LinearizedObservation& b);

/// The chosen pairings stacked into one observation (reading order), ready for a
/// batch update or a joint test.
LinearizedObservation stack_pairings(const CompatibilityTable& table,
                                     const Association& association);

/// Joint squared Mahalanobis distance of the chosen pairings, computed from scratch
/// (stacked observation, S from EkfSlam::innovation_covariance). 0 if none.
double joint_distance_squared(const EkfSlam& filter, const CompatibilityTable& table,
                              const Association& association);

/// Whether the chosen pairings pass the joint test: joint distance within the
/// chi-square quantile of `probability` for their total dof.
bool jointly_compatible(const EkfSlam& filter, const CompatibilityTable& table,
                        const Association& association, double probability);

}  // namespace ekfslam::association
