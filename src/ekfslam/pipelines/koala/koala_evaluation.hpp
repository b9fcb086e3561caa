#pragma once
// Figures of a KOALA run against the ground truth where known: landmark position RMSE
// (each landmark against the scene point under its window when first selected), path ATE
// (no alignment: the map is anchored at the known start pose), the filter's own sigmas
// beside them, the front end's counts, and the pipeline's time per step against the
// robot's motion time (real time = the duration of the moves at the robot's speeds).

#include <nlohmann/json.hpp>

#include "ekfslam/pipelines/koala/koala_slam.hpp"

namespace ekfslam::pipelines {

struct KoalaEvaluation {
  bool has_truth = false;
  double ate_rmse = 0.0;  ///< m, positions after every step (and the start)
  double ate_max = 0.0;
  double position_sigma_rms = 0.0;  ///< m, sqrt(mean trace of the x-y covariance)
  double heading_error_rms = 0.0;   ///< rad
  std::size_t landmarks = 0;
  std::size_t landmarks_with_truth = 0;
  double landmark_rmse = 0.0;     ///< m, 3D
  double landmark_rmse_xy = 0.0;  ///< m, in the floor plane (the paper's Table 8.1)
  double landmark_max_error = 0.0;
  double landmark_sigma_rms = 0.0;  ///< m, sqrt(mean trace of the 3x3 covariance)
  double landmark_nees_mean = 0.0;  ///< 3 expected for a consistent filter
  long reobserved = 0;
  long gated_out = 0;
  long predicted_visible = 0;
  long tracked = 0;
  long candidates = 0;
  long cross_check_passed = 0;
  long stereo_dissimilar = 0;
  long stereo_round_trip = 0;
  long stereo_other = 0;
  long stereo_ambiguous = 0;
  long centre_check_failed = 0;
  long epipolar_texture_low = 0;
  long bad_triangulation = 0;
  double cross_check_share = 0.0;
  double seconds_per_step = 0.0;      ///< wall
  double cpu_seconds_per_step = 0.0;  ///< thread CPU time (one core)
  double max_seconds_per_step = 0.0;  ///< wall
  double max_cpu_seconds_per_step = 0.0;
  double motion_seconds_per_step = 0.0;
  double real_time_factor = 0.0;       ///< motion time / pipeline CPU time
  double wall_real_time_factor = 0.0;  ///< motion time / pipeline wall time
};

KoalaEvaluation evaluate_koala(const KoalaResult& result);

nlohmann::json koala_summary_json(const KoalaResult& result, const KoalaEvaluation& evaluation);

}  // namespace ekfslam::pipelines
