#pragma once
// The KOALA robot's vision-based EKF-SLAM, Algorithm 8.1 of the KOALA paper (chapter 8):
//   Step 1  waypoints and the initial pose (the source provides both);
//   Step 2  move, predict with the differential-drive arc model (eqs. 8.1-8.7) and
//           motion-proportional noise;
//   Steps 3-5  at pan 0, +theta, -theta: grab a stereo pair; re-observe known landmarks
//           (predict the left pixel from the EKF, track the landmark's stored window into
//           the current left image with the affine KLT starting at the prediction,
//           correspond left -> right with the KLT, triangulate by the midpoint of closest
//           approach, gate in the EKF); select new windows by the minimum-eigenvalue rule
//           with minimum spacing (eqs. 8.8-8.9) away from the known ones, track them left
//           -> right with the affine KLT (initial guess from the head geometry at a
//           nominal depth) and cross-check by tracking back right -> left;
//   Step 6  initialise the new landmarks (inverse model with Jacobians);
//   Step 7  update with the re-observed ones;
//   Step 8  repeat to the last waypoint;  Step 9  the final map.
// Per pan position the known landmarks are updated first (one stacked update), then the
// new ones are initialised from the corrected pose: the paper's Steps 6 and 7 run per view
// rather than after all three, which only changes the order of independent operations
// and lets the second and third view start from a corrected pose.
//
// The measurement is the triangulated landmark in the robot frame,
// z = [R(phi)^T ([X, Y] - [x, y]); Z] (models/planar_robot_point_3d.hpp), its noise the
// midpoint's covariance from isotropic pixel noise in both images.

#include <Eigen/Core>
#include <cstddef>
#include <functional>
#include <memory>
#include <opencv2/core.hpp>
#include <optional>
#include <vector>

#include "ekfslam/core/ekf_slam.hpp"
#include "ekfslam/models/diff_drive_arc.hpp"
#include "ekfslam/vision/active_head.hpp"
#include "ekfslam/vision/corners.hpp"
#include "ekfslam/vision/klt.hpp"

namespace ekfslam::pipelines {

/// One stereo pair at one head position.
struct KoalaView {
  vision::HeadAngles angles;
  cv::Mat left;  ///< 8-bit grey, undistorted
  cv::Mat right;
};

/// One iteration of Algorithm 8.1: the move (from the encoders) and the views after it.
struct KoalaStepInput {
  Eigen::Vector2d odometry_arc = Eigen::Vector2d::Zero();  ///< (s, theta), eqs. 8.2, 8.3
  double duration = 0.0;  ///< s the robot took for the move (defines real time)
  std::vector<KoalaView> views;
};

/// Where the steps come from: the simulator or a recorded sequence.
class KoalaSource {
 public:
  virtual ~KoalaSource() = default;
  virtual std::size_t step_count() const = 0;
  /// Step 1: the initial pose (x, y, phi), taken as known.
  virtual Eigen::Vector3d initial_pose() const = 0;
  virtual std::vector<Eigen::Vector2d> waypoints() const { return {}; }
  /// The k-th move and its views (k < step_count()).
  virtual KoalaStepInput step(std::size_t k) = 0;
  /// Ground truth where known: the pose after step k.
  virtual std::optional<Eigen::Vector3d> true_pose(std::size_t /*k*/) const { return std::nullopt; }
  /// The true surface point under a left-image pixel of view `view` after step k.
  virtual std::optional<Eigen::Vector3d> surface_point(
      std::size_t /*k*/, std::size_t /*view*/, const Eigen::Vector2d& /*left_pixel*/) const {
    return std::nullopt;
  }
};

struct KoalaSlamConfig {
  models::DiffDriveArcModel motion_model{};
  /// Section 8.2's Q: sigma per unit displacement and per unit rotation.
  models::DiffDriveNoise odometry_noise{0.02, 0.02};
  /// Heading noise per metre driven straight (the paper's Q has none; real robots drift).
  double heading_std_per_metre = 0.005;
  Eigen::Vector3d initial_sigma = Eigen::Vector3d(1e-4, 1e-4, 1e-4);

  /// Feature windows (eqs. 8.8, 8.9): 7x7 G, lambda, minimum spacing.
  vision::ShiTomasiParams corners{7, 150.0, 20.0, 0, 34};
  int max_new_per_view = 10;
  /// New windows only while a view re-observes fewer landmarks than this: a view that
  /// already localises well gets no new ones (and skips the corner measure, the front
  /// end's largest cost).
  int target_landmarks_per_view = 20;
  std::size_t max_landmarks = 400;

  /// Left -> right correspondence: pyramidal affine KLT with the right -> left cross-check.
  vision::KltOptions stereo_klt = default_stereo_klt();
  /// Frame-to-frame re-observation from the stored window, started at the EKF prediction.
  vision::KltOptions track_klt = default_track_klt();
  /// Occlusion check of a new window's match: small windows (translation only) at the
  /// centre and 5 px beside it, started at the match shifted alike, must stay within
  /// centre_check_radius px. A window astride an occluding edge matches one side's
  /// disparity; a small window on the other side then slides to its own.
  vision::KltOptions centre_klt = default_centre_klt();
  double centre_check_radius = 1.0;
  /// Texture along the epipolar line: mean (grad I . e)^2 over the stereo window,
  /// (grey levels / px)^2, e the epipolar direction. A window on a grid line or edge that
  /// runs along the epipolar line passes eq. 8.9 on the floor's faint texture across it
  /// but leaves the disparity free: the KLT then slides along the line.
  double min_epipolar_texture = 60.0;
  int template_radius = 32;  ///< stored windows are (2r+1)^2 crops
  /// Initial right-image guesses for new windows: the left pixel's ray at these depths
  /// (m) seen by the right camera, all tried; the matches that converge must agree (the
  /// first is the nominal depth, the vergence's fixation distance).
  std::vector<double> guess_depths{1.0, 0.6, 1.7, 0.45, 2.6};

  double pixel_sigma = 0.25;                ///< px, stereo pair of a new window
  double reobservation_pixel_sigma = 0.35;  ///< px, both images of a re-observation
  double min_depth = 0.2;
  double max_depth = 3.2;
  double max_ray_miss = 0.004;   ///< m, the rays' closest approach (midpoint segment length)
  double max_view_angle = 0.45;  ///< rad between the first and the current line of sight
  double max_scale_change = 1.4;
  int image_border = 24;  ///< predicted pixels this far inside the image are tracked
  double gate_probability = 0.999;

  static vision::KltOptions default_stereo_klt();
  static vision::KltOptions default_track_klt();
  static vision::KltOptions default_centre_klt();
};

struct KoalaStepStats {
  int predicted_visible = 0;  ///< landmarks predicted in a view with a usable geometry
  int tracked = 0;            ///< of these, tracked in the left image
  int reobserved = 0;         ///< passed stereo, triangulation and the gate: updated
  int gated_out = 0;
  int candidates = 0;            ///< new windows selected
  int cross_check_passed = 0;    ///< of these, left -> right -> left within the bound
  int stereo_dissimilar = 0;     ///< new windows whose left -> right residual was too large
  int stereo_round_trip = 0;     ///< new windows that failed the right -> left check
  int stereo_other = 0;          ///< out of image, low texture or diverged
  int stereo_ambiguous = 0;      ///< starts at different depths converged to different matches
  int centre_check_failed = 0;   ///< the small window at the centre moved off the match
  int epipolar_texture_low = 0;  ///< too little texture along the epipolar line
  int bad_triangulation = 0;     ///< rays missing each other, behind, or out of depth range
  int initialised = 0;
  double seconds = 0.0;      ///< pipeline wall time for the step (no image source)
  double cpu_seconds = 0.0;  ///< the same in CPU time of the calling thread
};

struct KoalaLandmarkEstimate {
  LandmarkId id = 0;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  std::optional<Eigen::Vector3d> truth;
  int observations = 0;  ///< updates after the initialisation
  std::size_t first_step = 0;
};

struct KoalaResult {
  std::vector<double> times;           ///< cumulative motion time (s), index 0 = start
  std::vector<Eigen::Vector3d> poses;  ///< estimate after each step, index 0 = start
  std::vector<Eigen::Matrix3d> pose_covariances;
  std::vector<Eigen::Vector3d> true_poses;  ///< same indices, empty if unknown
  std::vector<KoalaLandmarkEstimate> landmarks;
  std::vector<Eigen::Vector2d> waypoints;
  std::vector<KoalaStepStats> steps;
  double pipeline_seconds = 0.0;      ///< sum of the step times (wall)
  double pipeline_cpu_seconds = 0.0;  ///< sum of the step times (thread CPU time)
  double motion_seconds = 0.0;        ///< sum of the move durations
};

/// The filter and the landmarks' stored windows; one call per step.
class KoalaSlam {
 public:
  KoalaSlam(const vision::ActiveHead& head, const KoalaSlamConfig& config,
            const Eigen::Vector3d& initial_pose);
  ~KoalaSlam();
  KoalaSlam(const KoalaSlam&) = delete;
  KoalaSlam& operator=(const KoalaSlam&) = delete;

  /// Steps 2-7 for one move and its views. `truth` (optional) gives the true surface
  /// point under a new window's left pixel in view v: stored as the landmark's truth.
  using TruthFunction =
      std::function<std::optional<Eigen::Vector3d>(std::size_t view, const Eigen::Vector2d&)>;
  KoalaStepStats process(const KoalaStepInput& input, const TruthFunction& truth = {});

  const EkfSlam& filter() const { return filter_; }
  Eigen::Vector3d pose() const { return filter_.platform_mean(); }
  std::vector<KoalaLandmarkEstimate> landmarks() const;

 private:
  struct Landmark;
  void predict(const Eigen::Vector2d& arc);
  void process_view(std::size_t view_index, const KoalaView& view, const TruthFunction& truth,
                    KoalaStepStats& stats);

  vision::ActiveHead head_;
  KoalaSlamConfig config_;
  EkfSlam filter_;
  vision::KltTracker stereo_tracker_;
  vision::KltTracker track_tracker_;
  vision::KltTracker centre_tracker_;
  std::vector<std::unique_ptr<Landmark>> landmarks_;
  LandmarkId next_id_ = 1;
  std::size_t step_ = 0;
};

/// Steps 1-9 over a whole source, timing the pipeline only (not the image source).
/// `progress(k, count, stats)` after each step when given.
KoalaResult run_koala_slam(
    KoalaSource& source, const vision::ActiveHead& head, const KoalaSlamConfig& config,
    const std::function<void(std::size_t, std::size_t, const KoalaStepStats&)>& progress = {});

}  // namespace ekfslam::pipelines
