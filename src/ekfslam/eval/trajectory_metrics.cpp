#include "ekfslam/eval/trajectory_metrics.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>

#include "ekfslam/core/angles.hpp"

namespace ekfslam {
namespace {

/// The first index in [begin, end) minimising |value(i) - target| (numpy's argmin),
/// for value(i) non-decreasing in i: a binary search, then a walk back over ties, since
/// rounding can give neighbouring values the same distance to the target.
template <typename ValueAt>
std::size_t first_nearest_in_sorted(std::size_t begin, std::size_t end, ValueAt value,
                                    double target) {
  std::size_t low = begin;
  std::size_t high = end;  // first index with value >= target, searched in [low, high)
  while (low < high) {
    const std::size_t mid = low + (high - low) / 2;
    if (value(mid) < target) {
      low = mid + 1;
    } else {
      high = mid;
    }
  }
  std::size_t best = low < end ? low : end - 1;
  if (low > begin && low < end &&
      std::abs(value(low - 1) - target) <= std::abs(value(low) - target)) {
    best = low - 1;
  }
  const double best_distance = std::abs(value(best) - target);
  while (best > begin && std::abs(value(best - 1) - target) == best_distance) --best;
  return best;
}

Eigen::Matrix3Xd positions_of(const Trajectory& trajectory, std::size_t count) {
  Eigen::Matrix3Xd positions(3, static_cast<Eigen::Index>(count));
  for (std::size_t i = 0; i < count; ++i) {
    positions.col(static_cast<Eigen::Index>(i)) = trajectory[i].pose.translation();
  }
  return positions;
}

void require_associated(const Trajectory& reference, const Trajectory& estimate,
                        std::string_view metric) {
  if (reference.size() != estimate.size()) {
    throw std::invalid_argument(fmt::format(
        "{}: trajectories must be associated first (reference has {} poses, estimate {})", metric,
        reference.size(), estimate.size()));
  }
  if (reference.empty()) throw std::invalid_argument(fmt::format("{}: empty trajectories", metric));
}

/// Aligns the estimate onto the reference on the first `align_first_n` poses (0: all).
Alignment align_estimate(const Trajectory& reference, const Trajectory& estimate,
                         AlignmentMode mode, std::size_t align_first_n) {
  if (mode == AlignmentMode::kNone) return Alignment{};
  const std::size_t count =
      align_first_n == 0 ? reference.size() : std::min(align_first_n, reference.size());
  return align_points(positions_of(estimate, count), positions_of(reference, count), mode);
}

Trajectory apply_alignment(const Trajectory& trajectory, const Alignment& alignment) {
  Trajectory moved = trajectory;
  for (StampedPose& stamped : moved) stamped.pose = alignment.apply(stamped.pose);
  return moved;
}

/// Rotation angle in [0, pi] of a rotation matrix; atan2 keeps it accurate near 0 and pi,
/// where acos((trace - 1) / 2) loses half the digits.
double rotation_angle(const Eigen::Matrix3d& rotation) {
  const Eigen::Vector3d axis_times_sine(rotation(2, 1) - rotation(1, 2),
                                        rotation(0, 2) - rotation(2, 0),
                                        rotation(1, 0) - rotation(0, 1));
  return std::atan2(0.5 * axis_times_sine.norm(), 0.5 * (rotation.trace() - 1.0));
}

PosePairs pairs_by_index(std::size_t size, std::size_t delta, bool all_pairs) {
  PosePairs pairs;
  if (all_pairs) {
    for (std::size_t i = 0; i + delta < size; ++i) pairs.emplace_back(i, i + delta);
  } else {
    for (std::size_t i = 0; i + delta < size; i += delta) pairs.emplace_back(i, i + delta);
  }
  return pairs;
}

/// evo.core.filters.filter_pairs_by_path.
PosePairs pairs_by_path(const Trajectory& poses, double delta, double tolerance, bool all_pairs) {
  PosePairs pairs;
  if (all_pairs) {
    // Accumulated path length, then for each i the j > i whose path from i is nearest delta.
    std::vector<double> distance(poses.size(), 0.0);
    for (std::size_t i = 1; i < poses.size(); ++i) {
      distance[i] =
          distance[i - 1] + (poses[i].pose.translation() - poses[i - 1].pose.translation()).norm();
    }
    for (std::size_t i = 0; i + 1 < poses.size(); ++i) {
      const auto path_from_i = [&](std::size_t j) { return distance[j] - distance[i]; };
      const std::size_t j = first_nearest_in_sorted(i + 1, poses.size(), path_from_i, delta);
      if (std::abs(path_from_i(j) - delta) <= tolerance) pairs.emplace_back(i, j);
    }
  } else {
    // A pair boundary each time the path since the last boundary reaches delta; the
    // first boundary is the first pose delta along the path, not pose 0 (as evo).
    std::vector<std::size_t> boundaries;
    double path = 0.0;
    for (std::size_t i = 0; i < poses.size(); ++i) {
      if (i > 0) path += (poses[i].pose.translation() - poses[i - 1].pose.translation()).norm();
      if (path >= delta) {
        boundaries.push_back(i);
        path = 0.0;
      }
    }
    for (std::size_t k = 1; k < boundaries.size(); ++k) {
      pairs.emplace_back(boundaries[k - 1], boundaries[k]);
    }
  }
  return pairs;
}

/// evo.core.filters.filter_pairs_by_angle, all in radians.
PosePairs pairs_by_angle(const Trajectory& poses, double delta, double tolerance, bool all_pairs) {
  PosePairs pairs;
  if (all_pairs) {
    for (std::size_t i = 0; i + 1 < poses.size(); ++i) {
      for (std::size_t j = i + 1; j < poses.size(); ++j) {
        const double angle =
            rotation_angle(poses[i].pose.linear().transpose() * poses[j].pose.linear());
        if (angle >= delta - tolerance && angle <= delta + tolerance) pairs.emplace_back(i, j);
      }
    }
  } else {
    double accumulated = 0.0;
    std::size_t start = 0;
    for (std::size_t end = 1; end < poses.size(); ++end) {
      accumulated +=
          rotation_angle(poses[end - 1].pose.linear().transpose() * poses[end].pose.linear());
      if (accumulated >= delta) {
        pairs.emplace_back(start, end);
        accumulated = 0.0;
        start = end;
      }
    }
  }
  return pairs;
}

LandmarkMapError map_error_from_aligned(const Eigen::MatrixXd& aligned_estimate,
                                        const Eigen::MatrixXd& truth, const Alignment& alignment) {
  LandmarkMapError result;
  result.alignment = alignment;
  result.errors.resize(static_cast<std::size_t>(truth.cols()));
  for (Eigen::Index i = 0; i < truth.cols(); ++i) {
    result.errors[static_cast<std::size_t>(i)] = (aligned_estimate.col(i) - truth.col(i)).norm();
  }
  result.statistics = compute_error_statistics(result.errors);
  return result;
}

void require_same_landmark_count(Eigen::Index estimated, Eigen::Index truth) {
  if (estimated != truth) {
    throw std::invalid_argument(fmt::format(
        "landmark_map_error: {} estimated landmarks but {} true ones", estimated, truth));
  }
  if (truth == 0) throw std::invalid_argument("landmark_map_error: no landmarks");
}

Eigen::Matrix3Xd lift_to_plane(const Eigen::Matrix2Xd& points) {
  Eigen::Matrix3Xd lifted = Eigen::Matrix3Xd::Zero(3, points.cols());
  lifted.topRows<2>() = points;
  return lifted;
}

}  // namespace

ErrorStatistics compute_error_statistics(const std::vector<double>& errors) {
  if (errors.empty()) throw std::invalid_argument("compute_error_statistics: no errors");
  ErrorStatistics stats;
  stats.count = errors.size();
  const double n = static_cast<double>(errors.size());
  double sum = 0.0;
  for (double e : errors) {
    sum += e;
    stats.sse += e * e;
  }
  stats.mean = sum / n;
  stats.rmse = std::sqrt(stats.sse / n);
  double squared_deviation = 0.0;  // two passes: no cancellation as in E[e^2] - E[e]^2
  for (double e : errors) squared_deviation += (e - stats.mean) * (e - stats.mean);
  stats.std = std::sqrt(squared_deviation / n);
  const auto [min_it, max_it] = std::minmax_element(errors.begin(), errors.end());
  stats.min = *min_it;
  stats.max = *max_it;
  std::vector<double> sorted = errors;
  const std::size_t middle = sorted.size() / 2;
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(middle), sorted.end());
  stats.median = sorted[middle];
  if (sorted.size() % 2 == 0) {
    const double lower_middle =
        *std::max_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(middle));
    stats.median = 0.5 * (lower_middle + stats.median);
  }
  return stats;
}

AssociatedTrajectories associate_trajectories(const Trajectory& reference,
                                              const Trajectory& estimate,
                                              const AssociationOptions& options) {
  if (reference.empty() || estimate.empty()) {
    throw std::invalid_argument("associate_trajectories: empty trajectory");
  }
  // As evo: the shorter trajectory drives; the offset shifts the estimate's times.
  const bool estimate_longer = estimate.size() > reference.size();
  const Trajectory& shorter = estimate_longer ? reference : estimate;
  const Trajectory& longer = estimate_longer ? estimate : reference;
  const double longer_offset =
      estimate_longer ? options.estimate_time_offset : -options.estimate_time_offset;

  std::vector<double> longer_times(longer.size());
  for (std::size_t i = 0; i < longer.size(); ++i) longer_times[i] = longer[i].time + longer_offset;
  const bool sorted = std::is_sorted(longer_times.begin(), longer_times.end());

  AssociatedTrajectories result;
  Trajectory& shorter_matched = estimate_longer ? result.reference : result.estimate;
  Trajectory& longer_matched = estimate_longer ? result.estimate : result.reference;
  for (const StampedPose& stamped : shorter) {
    std::size_t nearest = 0;
    if (sorted) {
      nearest = first_nearest_in_sorted(
          0, longer_times.size(), [&](std::size_t i) { return longer_times[i]; }, stamped.time);
    } else {
      for (std::size_t i = 1; i < longer_times.size(); ++i) {
        if (std::abs(longer_times[i] - stamped.time) < std::abs(longer_times[nearest] - stamped.time)) {
          nearest = i;
        }
      }
    }
    if (std::abs(longer_times[nearest] - stamped.time) <= options.max_time_difference) {
      shorter_matched.push_back(stamped);
      longer_matched.push_back(longer[nearest]);
    }
  }
  if (result.reference.empty()) {
    throw std::runtime_error(fmt::format(
        "associate_trajectories: no matching timestamps (max time difference {} s, offset {} s; "
        "reference {:.9f}..{:.9f}, estimate {:.9f}..{:.9f})",
        options.max_time_difference, options.estimate_time_offset, reference.front().time,
        reference.back().time, estimate.front().time, estimate.back().time));
  }
  return result;
}

AteResult absolute_trajectory_error(const Trajectory& reference, const Trajectory& estimate,
                                    const AteOptions& options) {
  require_associated(reference, estimate, "absolute_trajectory_error");
  AteResult result;
  result.alignment = align_estimate(reference, estimate, options.alignment, options.align_first_n);
  result.errors.resize(reference.size());
  for (std::size_t i = 0; i < reference.size(); ++i) {
    const Eigen::Vector3d aligned = result.alignment.apply(Eigen::Vector3d(estimate[i].pose.translation()));
    result.errors[i] = (aligned - reference[i].pose.translation()).norm();
  }
  result.statistics = compute_error_statistics(result.errors);
  return result;
}

DeltaUnit parse_delta_unit(std::string_view name) {
  if (name == "frames" || name == "f") return DeltaUnit::kFrames;
  if (name == "m" || name == "meters") return DeltaUnit::kMeters;
  if (name == "deg" || name == "degrees" || name == "d") return DeltaUnit::kDegrees;
  if (name == "rad" || name == "radians" || name == "r") return DeltaUnit::kRadians;
  throw std::invalid_argument(
      fmt::format("unknown delta unit '{}' (expected frames, m, deg or rad)", name));
}

PosePairs select_pose_pairs(const Trajectory& poses, const RpeOptions& options) {
  if (!(options.delta > 0.0) || !std::isfinite(options.delta)) {
    throw std::invalid_argument(fmt::format("RPE: delta must be positive, got {}", options.delta));
  }
  PosePairs pairs;
  const double tolerance = options.delta * options.relative_delta_tolerance;
  switch (options.delta_unit) {
    case DeltaUnit::kFrames: {
      if (options.delta != std::floor(options.delta)) {
        throw std::invalid_argument(
            fmt::format("RPE: a delta in frames must be a whole number, got {}", options.delta));
      }
      pairs = pairs_by_index(poses.size(), static_cast<std::size_t>(options.delta), options.all_pairs);
      break;
    }
    case DeltaUnit::kMeters:
      pairs = pairs_by_path(poses, options.delta, tolerance, options.all_pairs);
      break;
    case DeltaUnit::kDegrees:
      pairs = pairs_by_angle(poses, deg_to_rad(options.delta), deg_to_rad(tolerance),
                             options.all_pairs);
      break;
    case DeltaUnit::kRadians:
      pairs = pairs_by_angle(poses, options.delta, tolerance, options.all_pairs);
      break;
  }
  if (pairs.empty()) {
    throw std::invalid_argument(fmt::format(
        "RPE: delta {} gives no pose pair among {} poses (try a smaller delta)", options.delta,
        poses.size()));
  }
  return pairs;
}

RpeResult relative_pose_error(const Trajectory& reference, const Trajectory& estimate,
                              const RpeOptions& options) {
  require_associated(reference, estimate, "relative_pose_error");
  RpeResult result;
  result.alignment = align_estimate(reference, estimate, options.alignment, options.align_first_n);
  const Trajectory aligned_estimate = apply_alignment(estimate, result.alignment);
  result.pairs = select_pose_pairs(options.pairs_from_reference ? reference : aligned_estimate, options);

  result.translation_errors.reserve(result.pairs.size());
  result.rotation_errors_deg.reserve(result.pairs.size());
  for (const auto& [i, j] : result.pairs) {
    const Eigen::Isometry3d reference_motion = reference[i].pose.inverse() * reference[j].pose;
    const Eigen::Isometry3d estimated_motion =
        aligned_estimate[i].pose.inverse() * aligned_estimate[j].pose;
    const Eigen::Isometry3d error = reference_motion.inverse() * estimated_motion;
    result.translation_errors.push_back(error.translation().norm());
    result.rotation_errors_deg.push_back(rad_to_deg(rotation_angle(error.linear())));
  }
  result.translation = compute_error_statistics(result.translation_errors);
  result.rotation_deg = compute_error_statistics(result.rotation_errors_deg);
  return result;
}

LandmarkMapError landmark_map_error(const Eigen::Matrix3Xd& estimated, const Eigen::Matrix3Xd& truth,
                                    AlignmentMode alignment) {
  require_same_landmark_count(estimated.cols(), truth.cols());
  return landmark_map_error(estimated, truth, align_points(estimated, truth, alignment));
}

LandmarkMapError landmark_map_error(const Eigen::Matrix2Xd& estimated, const Eigen::Matrix2Xd& truth,
                                    AlignmentMode alignment) {
  if (alignment != AlignmentMode::kNone && alignment != AlignmentMode::kSE2) {
    throw std::invalid_argument(fmt::format(
        "landmark_map_error: a planar map takes alignment none or se2, not {}", to_string(alignment)));
  }
  require_same_landmark_count(estimated.cols(), truth.cols());
  return landmark_map_error(
      estimated, truth, align_points(lift_to_plane(estimated), lift_to_plane(truth), alignment));
}

LandmarkMapError landmark_map_error(const Eigen::Matrix3Xd& estimated, const Eigen::Matrix3Xd& truth,
                                    const Alignment& alignment) {
  require_same_landmark_count(estimated.cols(), truth.cols());
  const Eigen::Matrix3Xd aligned =
      (alignment.scale * alignment.rotation * estimated).colwise() + alignment.translation;
  return map_error_from_aligned(aligned, truth, alignment);
}

LandmarkMapError landmark_map_error(const Eigen::Matrix2Xd& estimated, const Eigen::Matrix2Xd& truth,
                                    const Alignment& alignment) {
  require_same_landmark_count(estimated.cols(), truth.cols());
  const Eigen::Matrix3Xd aligned =
      (alignment.scale * alignment.rotation * lift_to_plane(estimated)).colwise() +
      alignment.translation;
  return map_error_from_aligned(aligned.topRows<2>(), truth, alignment);
}

}  // namespace ekfslam
