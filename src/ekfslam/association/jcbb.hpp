#pragma once
// Joint Compatibility Branch and Bound (Neira & Tardos 2001, "Data association in
// stochastic mapping using the joint compatibility test", IEEE T-RA 17(6)).
//
// The readings of a scan share one pose error, so their innovations are
// correlated; testing each pairing on its own (NN) accepts a pairing that is
// plausible alone but not together with the others, e.g. two close landmarks seen
// from a pose that drifted sideways. JCBB searches the interpretation tree
// (reading 1 -> candidate or "unpaired", reading 2 -> ...) for the hypothesis with
// the most pairings whose joint innovation, with the full joint covariance
// H P H^T + R of the stacked Jacobians, passes the chi-square test with the total
// dof (2k for k range-bearing pairings); ties go to the lowest joint distance.
//
// Implementation:
//  * candidates come from individual compatibility (the table), the pruning step:
//    a pairing individually incompatible cannot be jointly compatible;
//  * the joint test is incremental: the Cholesky factor L of the hypothesis' joint
//    S and the whitened innovation w = L^-1 v grow by one block row per pairing
//    (Schur complement: for a new pairing with innovation v_n, S_n and
//    cross-covariance C = H_old P H_n^T, Y = L^-1 C, L_n = chol(S_n - Y^T Y),
//    w_n = L_n^-1 (v_n - Y^T w), D^2 += |w_n|^2), O(M^2) per node for M rows; the
//    depth-first search shares L's leading rows between a node and its children;
//  * bounds: a branch is cut when its pairings plus the readings left cannot beat
//    the best, or can only tie it with a joint distance (which never decreases as
//    pairings are added) already no better; the "unpaired" branch, as in the paper,
//    only when it can add pairings (`exhaustive_ties` to search ties fully);
//  * look-ahead (forward checking, `look_ahead`, off by default): once a first
//    hypothesis leaves some reading unpaired, each node tests the remaining
//    readings' free candidates against its hypothesis, strikes those that fail for
//    its whole subtree and bounds with the readings that still have one, so
//    unpairable readings (a new landmark next to a mapped one, clutter) are found
//    dead early instead of being left out in every combination. The price: the
//    chi-square threshold grows with the dof, so the plain tree could still accept a
//    struck pairing deeper down when the readings in between add less distance than
//    the threshold grows; the look-ahead forgoes those marginal hypotheses (the
//    result is still jointly compatible; on the unit tests' random scenes it changed
//    1 answer in 200). Measured on the crowded simulator (400 landmarks, ~25
//    readings a scan) it visits only 15-20 % fewer nodes (a third fewer on the worst
//    scan) while each node tests every remaining candidate, so a scan costs 1.4-1.9x
//    more: hence off, i.e. the paper's search;
//  * readings are visited fewest-candidates first, candidates nearest first, so
//    the first leaf is the sequential-compatibility nearest neighbour hypothesis;
//  * the node cap: when `max_nodes` nodes have been visited (and a leaf has been
//    reached, which the first descent guarantees after at most one node per reading)
//    the search stops and returns the best hypothesis found so far, flagged
//    complete = false. That fall-back is always jointly compatible and at least as
//    good (pairings, then joint distance) as the first descent: each reading in
//    turn takes its nearest free candidate that keeps the hypothesis jointly
//    compatible, the "sequential compatibility NN" of the paper.

#include <cstddef>

#include "ekfslam/association/compatibility.hpp"

namespace ekfslam::association {

struct JcbbOptions {
  /// The joint test: the hypothesis' joint squared distance must lie within the
  /// chi-square quantile of this probability for its total dof.
  double joint_probability = 0.9999;
  /// Interpretation-tree nodes to visit at most before falling back to the best
  /// hypothesis found so far (see above). 0 = no cap. A node costs ~10 us with 25
  /// readings in the hypothesis, so the default bounds a scan near 0.1 s; the most
  /// any scan of the crowded and sparse-scan simulator runs needed was 3436.
  std::size_t max_nodes = 10000;
  /// Forward checking, see above. false = the plain search of the paper.
  bool look_ahead = false;
  /// The paper explores the "reading unpaired" branch only when it could add
  /// pairings, so a tie in pairings goes to the lowest joint distance among the
  /// hypotheses visited, not among all. true also explores branches that can only
  /// tie but might have a lower distance: ties then go to the true minimum (up to
  /// the prefix tests), at several times the nodes in a crowded scan.
  bool exhaustive_ties = false;
};

Association joint_compatibility_branch_and_bound(const EkfSlam& filter,
                                                 const CompatibilityTable& table,
                                                 const JcbbOptions& options = {});

}  // namespace ekfslam::association
