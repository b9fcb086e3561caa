#pragma once
// The k cheapest one-to-one associations of a scan, for multiple-hypothesis
// association (Cox & Leonard 1994; Reid 1979): each reading goes to one of its
// candidates or to no landmark (a new one), and every alternative is scored by
// -2 log likelihood, so that a beam over whole filters can keep the runners-up alive
// until later scans decide.
//
// Cost of a pairing: min(d^2, distance_cap) + ln det S. The cap makes the likelihood
// robust: a reading beyond it still belongs to its landmark (after a blind stretch,
// or an outlier) at a bounded cost, instead of forcing a new landmark. Cost of "no
// landmark": the caller's per reading (e.g. the prior odds of a new landmark plus
// ln det R). Callers keep the candidates per reading few
// (CompatibilityOptions::max_candidates_per_reading): the tree grows exponentially.

#include <cstddef>
#include <functional>
#include <vector>

#include "ekfslam/association/compatibility.hpp"

namespace ekfslam::association {

struct ScoredAssociation {
  Association association;  ///< kNoLandmark: the reading starts a new landmark
  double cost = 0.0;        ///< -2 log likelihood, up to a constant
};

/// -2 log likelihood of one pairing, up to a constant: min(d^2, distance_cap) + ln det S.
double pairing_cost(double distance_squared, const Eigen::MatrixXd& S, double distance_cap);

/// Up to `keep` associations, cheapest first, that `accept` (if given) admits.
/// `no_landmark_cost` has one entry per reading. Depth-first with branch and bound (a
/// branch is cut when its cost plus each remaining reading's cheapest option cannot
/// beat the keep-th best), so the search is exact and usually visits few leaves.
/// Throws std::invalid_argument if the sizes differ or more than `max_leaves` leaves
/// would have to be scored.
std::vector<ScoredAssociation> k_best_associations(const CompatibilityTable& table,
                                                   const std::vector<double>& no_landmark_cost,
                                                   double distance_cap, std::size_t keep,
                                                   const std::function<bool(const Association&)>& accept = {},
                                                   std::size_t max_leaves = 200000);

/// The same with the caller's cost of every pairing (`pairing_costs[k][c]` for the
/// table's candidate c of reading k), e.g. a likelihood with a different noise model.
std::vector<ScoredAssociation> k_best_associations(const CompatibilityTable& table,
                                                   const std::vector<std::vector<double>>& pairing_costs,
                                                   const std::vector<double>& no_landmark_cost, std::size_t keep,
                                                   const std::function<bool(const Association&)>& accept = {},
                                                   std::size_t max_leaves = 200000);

/// -2 log likelihood of a whole association, up to a constant, with its pairings
/// inside `distance_cap` scored jointly: v^T S^-1 v + ln det S of their stacked
/// innovation (stack_pairings; S with the cross-covariances through the shared pose).
/// Pairings beyond the cap cost their `pairing_costs` entry, unpaired readings their
/// `no_landmark_cost`. Summing one-reading costs counts a shared pose error once per
/// reading, so two readings of neighbours with their labels swapped (innovations in
/// opposite directions) score about like the right labels under a common pose offset;
/// jointly the swap costs more. Without cross-covariances the two are equal.
/// `extra_noise`, if given, is added to reading k's diagonal block of S (e.g. a
/// correlated-error inflation). Throws std::invalid_argument on mismatched sizes.
double joint_association_cost(const EkfSlam& filter, const CompatibilityTable& table, const Association& association,
                              const std::vector<std::vector<double>>& pairing_costs,
                              const std::vector<double>& no_landmark_cost, double distance_cap,
                              const std::function<Eigen::MatrixXd(std::size_t reading, const Candidate&)>& extra_noise = {});

}  // namespace ekfslam::association
