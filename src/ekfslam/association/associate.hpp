#pragma once
// One entry point for the association methods, for pipelines that let the user pick.

#include <string_view>

#include "ekfslam/association/compatibility.hpp"
#include "ekfslam/association/jcbb.hpp"
#include "ekfslam/association/nearest_neighbour.hpp"

namespace ekfslam::association {

enum class AssociationMethod {
  kNearestNeighbour,          ///< NN, two readings may pair with one landmark
  kNearestNeighbourOneToOne,  ///< NN, conflicts go to the lower distance (greedy)
  kGlobalNearestNeighbour,    ///< optimal one-to-one assignment (Hungarian)
  kJcbb,                      ///< joint compatibility branch and bound
};

/// "nn", "nn1", "gnn", "jcbb".
std::string_view method_name(AssociationMethod method);
/// The inverse of method_name; throws std::invalid_argument for an unknown name.
AssociationMethod parse_method(std::string_view name);

/// Runs `method` on an individual-compatibility table. `jcbb` is used by kJcbb only.
Association associate(const EkfSlam& filter, const CompatibilityTable& table,
                      AssociationMethod method, const JcbbOptions& jcbb = {});

}  // namespace ekfslam::association
