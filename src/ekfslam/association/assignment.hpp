#pragma once
// Linear assignment (Hungarian / Kuhn-Munkres with potentials), for global nearest
// neighbour association on a handful of gated pairings.

#include <Eigen/Core>
#include <vector>

namespace ekfslam::association {

/// Minimum-cost assignment: each row gets a distinct column minimising the total
/// cost (every row assigned if rows <= cols; otherwise every column is used and
/// rows - cols rows get -1). Costs must be finite; encode a forbidden pair with a
/// cost larger than any feasible total. O(min^2 max) for a min x max matrix.
/// Returns the column of each row. Throws std::invalid_argument on a non-finite cost.
std::vector<int> solve_assignment(const Eigen::MatrixXd& cost);

}  // namespace ekfslam::association
