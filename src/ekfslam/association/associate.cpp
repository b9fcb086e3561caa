#include "ekfslam/association/associate.hpp"

#include <fmt/format.h>

#include <stdexcept>
#include <string>

namespace ekfslam::association {

std::string_view method_name(AssociationMethod method) {
  switch (method) {
    case AssociationMethod::kNearestNeighbour:
      return "nn";
    case AssociationMethod::kNearestNeighbourOneToOne:
      return "nn1";
    case AssociationMethod::kGlobalNearestNeighbour:
      return "gnn";
    case AssociationMethod::kJcbb:
      return "jcbb";
  }
  return "?";
}

AssociationMethod parse_method(std::string_view name) {
  for (const auto m :
       {AssociationMethod::kNearestNeighbour, AssociationMethod::kNearestNeighbourOneToOne,
        AssociationMethod::kGlobalNearestNeighbour, AssociationMethod::kJcbb}) {
    if (method_name(m) == name) return m;
  }
  throw std::invalid_argument(
      fmt::format("unknown association method '{}' (nn, nn1, gnn, jcbb)", std::string(name)));
}

Association associate(const EkfSlam& filter, const CompatibilityTable& table,
                      AssociationMethod method, const JcbbOptions& jcbb) {
  switch (method) {
    case AssociationMethod::kNearestNeighbour:
      return nearest_neighbour(table, false);
    case AssociationMethod::kNearestNeighbourOneToOne:
      return nearest_neighbour(table, true);
    case AssociationMethod::kGlobalNearestNeighbour:
      return global_nearest_neighbour(table);
    case AssociationMethod::kJcbb:
      return joint_compatibility_branch_and_bound(filter, table, jcbb);
  }
  throw std::invalid_argument("associate: unknown method");
}

}  // namespace ekfslam::association
