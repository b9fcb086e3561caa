#include "ekfslam/pipelines/koala/koala_evaluation.hpp"

#include <algorithm>
#include <cmath>

#include "ekfslam/core/angles.hpp"

namespace ekfslam::pipelines {

KoalaEvaluation evaluate_koala(const KoalaResult& result) {
  KoalaEvaluation e;
  e.has_truth = !result.true_poses.empty() && result.true_poses.size() == result.poses.size();
  if (e.has_truth) {
    double sum = 0.0, heading = 0.0, sigma = 0.0;
    for (std::size_t k = 0; k < result.poses.size(); ++k) {
      const double error = (result.poses[k].head<2>() - result.true_poses[k].head<2>()).norm();
      sum += error * error;
      e.ate_max = std::max(e.ate_max, error);
      heading += std::pow(wrap_angle(result.poses[k](2) - result.true_poses[k](2)), 2);
      sigma += result.pose_covariances[k].topLeftCorner<2, 2>().trace();
    }
    const auto n = static_cast<double>(result.poses.size());
    e.ate_rmse = std::sqrt(sum / n);
    e.heading_error_rms = std::sqrt(heading / n);
    e.position_sigma_rms = std::sqrt(sigma / n);
  }
  e.landmarks = result.landmarks.size();
  double sum = 0.0, sum_xy = 0.0, variance = 0.0, nees = 0.0;
  for (const KoalaLandmarkEstimate& l : result.landmarks) {
    if (!l.truth) continue;
    ++e.landmarks_with_truth;
    const Eigen::Vector3d error = l.mean - *l.truth;
    sum += error.squaredNorm();
    sum_xy += error.head<2>().squaredNorm();
    e.landmark_max_error = std::max(e.landmark_max_error, error.norm());
    variance += l.covariance.trace();
    nees += error.dot(l.covariance.ldlt().solve(error));
  }
  if (e.landmarks_with_truth > 0) {
    const auto n = static_cast<double>(e.landmarks_with_truth);
    e.landmark_rmse = std::sqrt(sum / n);
    e.landmark_rmse_xy = std::sqrt(sum_xy / n);
    e.landmark_sigma_rms = std::sqrt(variance / n);
    e.landmark_nees_mean = nees / n;
  }
  for (const KoalaStepStats& s : result.steps) {
    e.reobserved += s.reobserved;
    e.gated_out += s.gated_out;
    e.predicted_visible += s.predicted_visible;
    e.tracked += s.tracked;
    e.candidates += s.candidates;
    e.cross_check_passed += s.cross_check_passed;
    e.stereo_dissimilar += s.stereo_dissimilar;
    e.stereo_round_trip += s.stereo_round_trip;
    e.stereo_other += s.stereo_other;
    e.stereo_ambiguous += s.stereo_ambiguous;
    e.centre_check_failed += s.centre_check_failed;
    e.epipolar_texture_low += s.epipolar_texture_low;
    e.bad_triangulation += s.bad_triangulation;
    e.max_seconds_per_step = std::max(e.max_seconds_per_step, s.seconds);
    e.max_cpu_seconds_per_step = std::max(e.max_cpu_seconds_per_step, s.cpu_seconds);
  }
  e.cross_check_share = e.candidates > 0 ? static_cast<double>(e.cross_check_passed) /
                                               static_cast<double>(e.candidates)
                                         : 0.0;
  if (!result.steps.empty()) {
    const auto n = static_cast<double>(result.steps.size());
    e.seconds_per_step = result.pipeline_seconds / n;
    e.cpu_seconds_per_step = result.pipeline_cpu_seconds / n;
    e.motion_seconds_per_step = result.motion_seconds / n;
  }
  e.real_time_factor =
      result.pipeline_cpu_seconds > 0.0 ? result.motion_seconds / result.pipeline_cpu_seconds : 0.0;
  e.wall_real_time_factor =
      result.pipeline_seconds > 0.0 ? result.motion_seconds / result.pipeline_seconds : 0.0;
  return e;
}

nlohmann::json koala_summary_json(const KoalaResult& result, const KoalaEvaluation& e) {
  nlohmann::json j = {
      {"steps", result.steps.size()},
      {"views_per_step", result.steps.empty() ? 0 : 3},
      {"landmarks", e.landmarks},
      {"landmarks_with_truth", e.landmarks_with_truth},
      {"reobservation_updates", e.reobserved},
      {"gated_out", e.gated_out},
      {"predicted_visible", e.predicted_visible},
      {"tracked_left", e.tracked},
      {"new_windows", e.candidates},
      {"windows_low_epipolar_texture", e.epipolar_texture_low},
      {"cross_check_passed", e.cross_check_passed},
      {"cross_check_share", e.cross_check_share},
      {"stereo_failures",
       {{"dissimilar", e.stereo_dissimilar},
        {"round_trip", e.stereo_round_trip},
        {"out_of_image_low_texture_diverged", e.stereo_other},
        {"ambiguous", e.stereo_ambiguous},
        {"centre_check", e.centre_check_failed},
        {"bad_triangulation", e.bad_triangulation}}},
      {"seconds_per_step", e.seconds_per_step},
      {"max_seconds_per_step", e.max_seconds_per_step},
      {"cpu_seconds_per_step", e.cpu_seconds_per_step},
      {"max_cpu_seconds_per_step", e.max_cpu_seconds_per_step},
      {"pipeline_cpu_seconds", result.pipeline_cpu_seconds},
      {"wall_real_time_factor", e.wall_real_time_factor},
      {"motion_seconds_per_step", e.motion_seconds_per_step},
      {"pipeline_seconds", result.pipeline_seconds},
      {"motion_seconds", result.motion_seconds},
      {"real_time_factor", e.real_time_factor},
  };
  if (e.landmarks_with_truth > 0) {
    j["landmark_rmse_m"] = e.landmark_rmse;
    j["landmark_rmse_xy_m"] = e.landmark_rmse_xy;
    j["landmark_max_error_m"] = e.landmark_max_error;
    j["landmark_sigma_rms_m"] = e.landmark_sigma_rms;
    j["landmark_nees_mean"] = e.landmark_nees_mean;
  }
  if (e.has_truth) {
    j["ate_rmse_m"] = e.ate_rmse;
    j["ate_max_m"] = e.ate_max;
    j["position_sigma_rms_m"] = e.position_sigma_rms;
    j["heading_error_rms_rad"] = e.heading_error_rms;
  }
  return j;
}

}  // namespace ekfslam::pipelines
