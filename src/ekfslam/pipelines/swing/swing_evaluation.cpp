#include "ekfslam/pipelines/swing/swing_evaluation.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace ekfslam::pipelines::swing {

SwingErrorSummary evaluate_swing(const std::vector<int>& frames,
                                 const std::vector<double>& estimated_deg,
                                 const std::vector<io::SwingTruthSample>& truth,
                                 const std::optional<io::SwingAxis>& true_axis,
                                 const std::optional<io::SwingAxis>& estimated_axis) {
  if (frames.size() != estimated_deg.size()) {
    throw std::invalid_argument("evaluate_swing: " + std::to_string(frames.size()) +
                                " frames but " + std::to_string(estimated_deg.size()) +
                                " estimates");
  }
  for (std::size_t i = 0; i < frames.size(); ++i) {
    if (i > 0 && frames[i] <= frames[i - 1]) {
      throw std::invalid_argument("evaluate_swing: estimate frames not strictly increasing at " +
                                  std::to_string(frames[i]));
    }
    if (!std::isfinite(estimated_deg[i])) {
      throw std::invalid_argument("evaluate_swing: non-finite estimate at frame " +
                                  std::to_string(frames[i]));
    }
  }

  SwingErrorSummary summary;
  for (const io::SwingTruthSample& sample : truth) {
    if (std::abs(sample.swing_deg) >= 360.0) {
      summary.first_loop_closure_frame = sample.frame;
      break;
    }
  }

  double sum_squared = 0.0;
  std::size_t cursor = 0;
  for (const io::SwingTruthSample& sample : truth) {
    // Both sequences increase in frame: a merge walk.
    while (cursor < frames.size() && frames[cursor] < sample.frame) ++cursor;
    if (cursor == frames.size() || frames[cursor] != sample.frame) {
      ++summary.missing_frames;
      continue;
    }
    const double error = estimated_deg[cursor] - sample.swing_deg;
    ++summary.frames;
    sum_squared += error * error;
    summary.final_error_deg = error;
    const bool after =
        summary.first_loop_closure_frame >= 0 && sample.frame >= summary.first_loop_closure_frame;
    if (after) {
      ++summary.frames_after;
      summary.max_abs_error_after_deg = std::max(summary.max_abs_error_after_deg, std::abs(error));
    } else {
      ++summary.frames_before;
      summary.max_abs_error_before_deg =
          std::max(summary.max_abs_error_before_deg, std::abs(error));
    }
  }
  if (summary.frames > 0) summary.rms_error_deg = std::sqrt(sum_squared / summary.frames);

  if (true_axis && estimated_axis) {
    const Eigen::Vector3d true_direction = true_axis->direction.normalized();
    const Eigen::Vector3d estimated_direction = estimated_axis->direction.normalized();
    if (!true_direction.allFinite() || !estimated_direction.allFinite()) {
      throw std::invalid_argument("evaluate_swing: zero or non-finite axis direction");
    }
    // atan2 of |cross| and dot is accurate for small angles, unlike acos.
    summary.axis_error_deg = std::atan2(true_direction.cross(estimated_direction).norm(),
                                        true_direction.dot(estimated_direction)) *
                             180.0 / std::numbers::pi;
    const Eigen::Vector3d offset = estimated_axis->point - true_axis->point;
    summary.centre_error_m = (offset - offset.dot(true_direction) * true_direction).norm();
    summary.has_axis = true;
  }
  return summary;
}

}  // namespace ekfslam::pipelines::swing
