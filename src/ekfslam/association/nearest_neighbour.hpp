#pragma once
// Nearest-neighbour association on a table of individually compatible pairings.

#include "ekfslam/association/compatibility.hpp"

namespace ekfslam::association {

/// NN: each reading to its most compatible landmark (lowest individual distance).
/// With `one_to_one`, a landmark takes at most one reading per scan: pairings are
/// taken greedily in ascending distance, so a conflict goes to the closer reading
/// and the loser falls back to its next candidate still free, if any.
Association nearest_neighbour(const CompatibilityTable& table, bool one_to_one = false);

/// GNN: the one-to-one assignment minimising the summed squared Mahalanobis
/// distance, leaving a reading unpaired at the cost of its gate (so any gated
/// pairing is worth taking unless it forces a worse one elsewhere). Solved exactly
/// by the Hungarian algorithm on the readings that have candidates and the landmarks
/// they can see: O((r + l)^3) for r such readings and l landmarks, tiny per scan.
Association global_nearest_neighbour(const CompatibilityTable& table);

}  // namespace ekfslam::association
