#include "ekfslam/pipelines/victoria/victoria_evaluation.hpp"

#include <stdexcept>

namespace ekfslam::pipelines {
namespace {

Eigen::Matrix3Xd lift(const std::vector<Eigen::Vector2d>& points, const std::vector<char>& skip) {
  Eigen::Index count = 0;
  for (std::size_t k = 0; k < points.size(); ++k) count += skip[k] ? 0 : 1;
  Eigen::Matrix3Xd lifted(3, count);
  Eigen::Index c = 0;
  for (std::size_t k = 0; k < points.size(); ++k) {
    if (!skip[k]) lifted.col(c++) << points[k], 0.0;
  }
  return lifted;
}

}  // namespace

std::vector<char> flag_gps_jumps(const std::vector<double>& times,
                                 const std::vector<Eigen::Vector2d>& positions,
                                 const GpsJumpOptions& options) {
  const std::size_t n = positions.size();
  std::vector<char> jump(n, 0);
  const auto away = [&](std::size_t k, std::size_t j) {
    const double reach =
        options.slack + options.speed_factor * options.top_speed * std::abs(times[k] - times[j]);
    return (positions[k] - positions[j]).norm() > reach;
  };
  for (std::size_t k = 1; k + 1 < n; ++k) jump[k] = away(k, k - 1) && away(k, k + 1) ? 1 : 0;
  return jump;
}

GpsEvaluation evaluate_against_gps(const std::vector<double>& times,
                                   const std::vector<Eigen::Vector2d>& gps,
                                   const std::vector<Eigen::Vector2d>& estimate,
                                   const GpsJumpOptions& options) {
  if (times.size() != gps.size() || gps.size() != estimate.size() || gps.size() < 3) {
    throw std::invalid_argument(
        "evaluate_against_gps: needs as many times, fixes and estimates, at least 3");
  }
  GpsEvaluation result;
  result.jump = flag_gps_jumps(times, gps, options);
  for (const char j : result.jump) result.jumps += j ? 1 : 0;
  const std::vector<char> none(gps.size(), 0);
  result.alignment =
      align_points(lift(estimate, result.jump), lift(gps, result.jump), AlignmentMode::kSE2);
  const Alignment all = align_points(lift(estimate, none), lift(gps, none), AlignmentMode::kSE2);
  std::vector<double> kept, every;
  for (std::size_t k = 0; k < gps.size(); ++k) {
    const Eigen::Vector3d e(estimate[k].x(), estimate[k].y(), 0.0);
    const Eigen::Vector3d g(gps[k].x(), gps[k].y(), 0.0);
    result.errors.push_back((result.alignment.apply(e) - g).norm());
    if (!result.jump[k]) kept.push_back(result.errors.back());
    every.push_back((all.apply(e) - g).norm());
  }
  result.kept = compute_error_statistics(kept);
  result.all = compute_error_statistics(every);
  return result;
}

}  // namespace ekfslam::pipelines
