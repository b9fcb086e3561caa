#pragma once
// The swing-angle sensor's per-frame loop (paper III-A): EKF-SLAM with Feature Cluster
// landmarks on a stereo sequence in the swing_sample (KITTI odometry) layout.
//
// Phases:
//  1. Calibration (III-C). The first good frame defines the world (its left camera) and
//     the first cluster, the 0 deg reference landmark. During the calibration swing the
//     camera pose is tracked against the clusters by eq. (6) alone (no filter: the axis
//     the filter's prediction needs is not known yet): C_c = C_l exp(r)^T,
//     o_c = o_l - C_c z, preferring the oldest well-tracked cluster (the least chained);
//     a new cluster is made when none is well tracked, its pose the tracked camera pose.
//     The calibration ends when the camera returns to rest near its start after a swing
//     spanning >= calibration_min_span_deg (or at calibration_end_frame, or at the end
//     of the sequence); fit_swing_axis then gives centre and axis (down hint: the first
//     cluster's feature centroid minus the camera), and the buffered calibration poses
//     get their swing angles.
//  2. Filtering. The EKF state is models::swing_state (12) plus one 3-vector per
//     cluster; it starts from the last calibration pose, the fit (with its covariance)
//     and the swing rate of the last calibration frames. Per frame: predict
//     (swing_rate_predict, swing_rate_process_noise), detect, active matching of the
//     clusters predicted visible, eq. (6) from the predicted relative pose, one gated
//     update per measured cluster with z = relative position of its origin (eq. 4) and
//     the fit's covariance of z, swing angle with its std, new cluster when none is well
//     tracked, feature management.
//
// "Well tracked": a valid pose whose inliers are at least well_tracked_min_inliers and at
// least well_tracked_fraction (10 %) of the cluster's current features. Far from its
// keyframe a cluster keeps a valid pose (>= 16 matches) but from a shrinking share of its
// features; the inlier floor ends it before the pose gets poor, the fraction ends a cluster
// whose features have mostly failed (a shadow-dominated keyframe).
//
// Bad frames (missing or unreadable image, black, saturated, wrong size) are predicted
// only (during calibration: the previous pose is kept and not used in the fit), with a
// warning; they are listed in the result.

#include <Eigen/Geometry>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "ekfslam/models/swing_rate.hpp"
#include "ekfslam/pipelines/swing/cluster_pose.hpp"
#include "ekfslam/pipelines/swing/feature_cluster.hpp"
#include "ekfslam/pipelines/swing/swing_calibration.hpp"
#include "ekfslam/pipelines/swing/swing_front_end.hpp"
#include "ekfslam/vision/stereo_rig.hpp"

namespace ekfslam::pipelines::swing {

struct SwingSequenceFrame {
  int index = 0;
  double time = 0.0;
  std::filesystem::path left_image, right_image;  ///< may not exist (a missing frame)
};

/// A sequence in the swing_sample layout (calib.txt, times.txt, image_0/, image_1/).
struct SwingSequence {
  std::filesystem::path directory;
  vision::RectifiedStereo rig;
  std::vector<SwingSequenceFrame> frames;  ///< one per line of times.txt
  std::vector<std::string> warnings;       ///< e.g. image counts that differ
};

/// Reads the layout. Throws std::runtime_error naming the file (and line) for a missing
/// directory, a missing or malformed calib.txt or times.txt, or no readable left image.
/// Image files missing for some frames (or image_0 / image_1 holding different counts) are
/// not an error: a warning is recorded and those frames are predicted only.
SwingSequence read_swing_sequence(const std::filesystem::path& directory);

/// Eq. (6) options of the pipeline: the paper's verification (discard residuals above twice
/// the mean), but never below 2 cm. Without that floor the relative test keeps eroding a
/// correct inlier set (on swing_sample at rest 183 matches fell to 70 inliers with a 7 mm
/// mean residual; with it 158 stay): depth noise at 2-3 m with 0.2 px disparity error is
/// 1.6-3.8 cm (paper III-D-2: +/-4 cm), so a 2 cm residual is no evidence of a bad match.
inline ClusterPoseOptions swing_cluster_pose_options() {
  ClusterPoseOptions options;
  options.min_rejection_residual_m = 0.02;
  return options;
}

/// Active-matching options of the pipeline (see SwingSlamOptions for the windows).
inline FeatureClusterOptions swing_feature_cluster_options() {
  FeatureClusterOptions options;
  options.window_radius_px = 6.0;
  return options;
}

struct SwingSlamOptions {
  SwingFrontEndOptions front_end;
  /// window_radius_px: the filter phase's search window, 6 px. The swing-rate prediction is
  /// good to about a pixel (rate noise 0.05 rad^2/s^3: 0.08 deg per 20 Hz frame); a small
  /// window is what keeps the shadows that move with the camera out (see the calibration
  /// window).
  FeatureClusterOptions clusters = swing_feature_cluster_options();
  ClusterPoseOptions pose = swing_cluster_pose_options();
  /// false (ablation, paper IV-B): eq. (6) without geometric verification, one least-squares
  /// fit of all matches (no residual test, no variance-factor test).
  bool geometric_verification = true;
  SwingAxisFitOptions axis_fit;
  /// Fuse the inliers of every valid cluster pose into the cluster's points when the view
  /// differs by at least this from the last fused one (deg; 0: keep the keyframe's points,
  /// as the paper). See refine_cluster_structure.
  double structure_refinement_deg = 2.0;
  /// Weight the calibration poses in the axis fit by their rotation variance (the cluster
  /// fit's, plus the chained cluster's orientation variance).
  bool weight_calibration_poses = true;
  /// Calibration end: a swing spanning at least this, then back within
  /// calibration_return_deg of the start and at rest (turning less than rest_rate_deg per
  /// frame) for rest_frames frames.
  double calibration_min_span_deg = 30.0;
  double calibration_return_deg = 5.0;
  double rest_rate_deg = 0.15;
  int rest_frames = 3;
  int calibration_end_frame = -1;  ///< >= 0: end the calibration at this frame instead
  /// Search window while calibrating, around the constant-velocity prediction. Small on
  /// purpose: the shadows of the house's walkway and rails move WITH the camera, so their
  /// corners stand still in the image; on swing_sample's sunlit side (frames 130-190) they
  /// are most of a cluster, and a wide window lets them pull the pose towards "no motion"
  /// (well tracked at 30 %: 24 px: 7.2 deg max error, 51 clusters; 10 px: 2.4 deg; 6 px:
  /// 1.05 deg, 30 clusters).
  /// At 1.6 deg per frame the static shadows sit ~11 px from the prediction.
  double calibration_window_radius_px = 6.0;
  int well_tracked_min_inliers = 40;
  /// 0.1 measured best of 0.1-0.3: swing_sample 8 clusters, 0.47 deg max error, axis 0.2 deg
  /// (0.3: 30 clusters, 1.05 deg, 5.6 deg); rendered revolutions seed 1: 17 clusters in the
  /// first revolution (paper: 19), 1.19 deg before / 0.60 deg after the first loop closure
  /// (0.3: 70 per revolution, 0.33 / 0.93 deg, new clusters still made after the closure).
  double well_tracked_fraction = 0.1;
  /// Clusters whose predicted relative rotation exceeds this are not tried.
  double max_cluster_angle_deg = 40.0;
  models::SwingProcessNoise process_noise{0.05, 0.0, 0.0, 1e-6, 1e-6};
  double initial_rate_std = 0.02;       ///< rad/s, of the rate taken from the calibration
  double initial_rotation_std = 0.003;  ///< rad, of the camera rotation at the hand-over
  double measurement_floor_m = 0.002;   ///< std added to the fit's covariance of z
  double gate_probability = 0.9999;
  int max_frames = 0;  ///< 0: all
  /// Called after every frame with (frames done, total).
  std::function<void(int, int)> progress;
  /// Called with every warning (also collected in the result).
  std::function<void(const std::string&)> warn;
};

struct SwingFrameResult {
  int frame = 0;
  double time = 0.0;
  bool calibration = false;  ///< tracked in the calibration phase
  FrameQuality quality = FrameQuality::kGood;
  bool measured = false;   ///< a cluster pose was used (tracked / EKF updated)
  double swing_rad = 0.0;  ///< cumulative
  double swing_std_rad = 0.0;
  int landmarks = 0;  ///< clusters in the map after the frame
  int matches = 0;    ///< inlier feature matches of the clusters used
  int clusters_measured = 0;
  int features = 0;                                        ///< 3D features detected
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();  ///< left camera in the world
};

struct SwingLandmarkResult {
  LandmarkId id = 0;
  int created_frame = 0;
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();  ///< world
  Eigen::Matrix3d origin_covariance = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d orientation = Eigen::Matrix3d::Identity();
  std::vector<Eigen::Vector3d> world_features;
  int features_at_creation = 0;
  int features_dropped = 0;
  int measurements = 0;  ///< frames with a valid pose (calibration) or an accepted update
  /// How far it stays tracked: max |swing at a measurement - swing at creation|, the
  /// difference wrapped to [-pi, pi] (a re-measurement after a full revolution is near 0).
  double tracked_span_rad = 0.0;
};

struct SwingSlamResult {
  std::vector<SwingFrameResult> frames;
  std::vector<SwingLandmarkResult> landmarks;
  bool calibrated = false;
  std::string failure;  ///< why the run stopped early (e.g. the axis fit's message)
  int calibration_end_frame = -1;
  SwingAxisFit fit;  ///< the calibration fit
  /// Axis at the end of the run (the filter's estimate after calibration).
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();
  double inclination = 0.0, azimuth = 0.0, swing_rate = 0.0;
  /// The filter's covariance of (centre x, y, z, inclination, azimuth) at the end.
  Eigen::Matrix<double, 5, 5> axis_covariance = Eigen::Matrix<double, 5, 5>::Zero();
  std::vector<std::string> warnings;
  int updates = 0, rejected_updates = 0, clusters_created = 0, features_dropped = 0;
  double seconds = 0.0, cpu_seconds = 0.0;  ///< of the frame loop
};

/// Runs the whole sequence. Does not throw for bad frames or a calibration that cannot
/// fix the axis (result.failure says why; the frames up to there are in the result).
SwingSlamResult run_swing_slam(const SwingSequence& sequence, const SwingSlamOptions& options = {});

}  // namespace ekfslam::pipelines::swing
