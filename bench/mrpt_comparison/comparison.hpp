#pragma once
// compare_mrpt: the same input through MRPT's EKF-SLAM (mrpt::slam::CRangeBearingKFSLAM2D)
// and through ekfslam, side by side.
//
// Every mode reduces its data set to one sequence of `Step`s -- an odometry increment
// with its Gaussian, then one range-bearing scan -- which is exactly what MRPT's
// processActionObservation() eats (one CActionCollection with a
// CActionRobotMovement2D, one CSensoryFrame with a CObservationBearingRange). MRPT
// gets the steps as MRPT objects (built once, before the timed loop; the demo mode
// hands it the objects read from the rawlog untouched), ekfslam gets the same numbers
// through RangeBearingSlam::predict(new_pose, F, Q) and observe_known/observe_unknown.

#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <mrpt/config/CConfigFileBase.h>
#include <mrpt/obs/CActionCollection.h>
#include <mrpt/obs/CSensoryFrame.h>

#include "ekfslam/association/associate.hpp"
#include "ekfslam/eval/trajectory_metrics.hpp"

namespace ekfslam::mrpt_comparison {

// ---- SE(2) pose composition -------------------------------------------------------

/// p (+) u for planar poses (x, y, theta): the pose reached by applying the increment
/// u, expressed in p's frame, to p; heading wrapped to (-pi, pi].
///   x' = x + cos(theta) ux - sin(theta) uy
///   y' = y + sin(theta) ux + cos(theta) uy
///   theta' = theta + utheta
/// J_pose = d(p (+) u)/dp, J_increment = d(p (+) u)/du.
Eigen::Vector3d compose_se2(const Eigen::Vector3d& pose, const Eigen::Vector3d& increment,
                            Eigen::Matrix3d* J_pose = nullptr, Eigen::Matrix3d* J_increment = nullptr);

/// The increment u with from (+) u = to (MRPT's `to - from`).
Eigen::Vector3d between_se2(const Eigen::Vector3d& from, const Eigen::Vector3d& to);

// ---- The common input ---------------------------------------------------------------

struct Reading {
  double range = 0.0;    ///< m
  double bearing = 0.0;  ///< rad, in the sensor frame (MRPT's "yaw")
  std::int64_t id = -1;  ///< known landmark id, or -1 (unknown association)
};

struct Step {
  double time = 0.0;
  /// Odometry increment since the previous step, in the frame of the previous pose,
  /// and its covariance. Without odometry MRPT falls back on its stds_Q_no_odo.
  bool has_odometry = true;
  Eigen::Vector3d increment = Eigen::Vector3d::Zero();
  Eigen::Matrix3d increment_covariance = Eigen::Matrix3d::Zero();
  std::vector<Reading> readings;
  /// Sensor pose on the robot (x, y, yaw): CObservationBearingRange::sensorLocationOnRobot.
  Eigen::Vector3d sensor_mount = Eigen::Vector3d::Zero();
  /// The sensor footprint MRPT uses to choose which landmarks to predict
  /// (CObservationBearingRange::maxSensorDistance, fieldOfView_yaw).
  double max_range = 1e3;
  double field_of_view = 2.0 * 3.14159265358979323846;
};

/// Converts one MRPT action/observation pair (as read from a rawlog) to a Step: the
/// mean and covariance of the action's best CActionRobotMovement2D, the first
/// CObservationBearingRange's readings (range, yaw, landmarkID) and sensor pose.
/// Throws std::runtime_error for a 3D action, a reading with pitch, or per-reading
/// covariances (validCovariances), which CRangeBearingKFSLAM2D ignores.
Step step_from_mrpt(const mrpt::obs::CActionCollection& action, const mrpt::obs::CSensoryFrame& frame);

struct MrptPair {
  mrpt::obs::CActionCollection::Ptr action;
  mrpt::obs::CSensoryFrame::Ptr frame;
};

/// The MRPT objects for a Step: a CActionRobotMovement2D holding a CPosePDFGaussian
/// (the increment and its covariance) and a CObservationBearingRange.
MrptPair step_to_mrpt(const Step& step);

/// MRPT's OnTransitionModel does not predict while the map is empty, so the motion
/// before the first scan would be lost (MRCLAM robot 1: 0.15 m and -39 deg before its
/// first sighting). This applies the first step's increment to the start pose and
/// covariance instead (p (+) u, J_p P J_p^T + J_u Sigma_u J_u^T) and leaves that step
/// with a zero increment: both filters then start from the dead-reckoned pose at the
/// first scan.
void fold_first_increment(std::vector<Step>& steps, Eigen::Vector3d& pose, Eigen::Matrix3d& covariance);

// ---- The two filters -----------------------------------------------------------------

/// What both filters report.
struct FilterRun {
  std::string name;
  std::vector<Eigen::Vector3d> poses;        ///< after each step
  std::map<std::int64_t, Eigen::Vector2d> landmarks;  ///< final map, by landmark id
  std::vector<double> step_seconds;          ///< wall time of each step
  double total_seconds = 0.0;
  std::size_t max_state_size = 0;
  std::vector<std::size_t> landmark_counts;  ///< map size after each step
  long rejected = 0;  ///< readings the ekfslam gate refused (MRPT never refuses)
};

struct MrptFilterOptions {
  /// Holds [RangeBearingKFSLAM] and [RangeBearingKFSLAM_KalmanFilter].
  const mrpt::config::CConfigFileBase* ini = nullptr;
  /// Overrides of the ini's sensor noise (m, rad), e.g. for MRCLAM.
  std::optional<double> std_sensor_range, std_sensor_yaw;
  std::optional<std::string> data_assoc_method;  ///< "assocNN" | "assocJCBB"
  std::optional<double> data_assoc_IC_chi2_thres;  ///< individual-compatibility chi-square probability
  std::optional<std::string> kf_method;  ///< "kfEKFNaive" | "kfEKFAlaDavison" | "kfIKFFull"
  Eigen::Vector3d initial_pose = Eigen::Vector3d::Zero();
  Eigen::Matrix3d initial_covariance = Eigen::Matrix3d::Zero();  ///< MRPT starts certain
  /// Called every ~5 % of the steps with the fraction done.
  bool progress = false;
};

/// The noise MRPT ends up with once its options are loaded (float values, as it keeps them).
struct MrptNoise {
  double std_sensor_range = 0.0;
  double std_sensor_yaw = 0.0;
  Eigen::Vector3d stds_no_odometry = Eigen::Vector3d::Zero();
  std::string kf_method;
  std::string data_assoc_method;
  double data_assoc_IC_chi2_thres = 0.99;
};
MrptNoise mrpt_noise(const MrptFilterOptions& options);

/// Runs CRangeBearingKFSLAM2D over the pairs; only processActionObservation() is timed.
FilterRun run_mrpt(const std::vector<MrptPair>& pairs, const MrptFilterOptions& options);

struct EkfslamFilterOptions {
  double sigma_range = 0.1;    ///< m, as MRPT's std_sensor_range
  double sigma_bearing = 0.01; ///< rad, as MRPT's std_sensor_yaw
  Eigen::Vector3d stds_no_odometry = Eigen::Vector3d(0.1, 0.1, 0.07);
  Eigen::Vector3d initial_pose = Eigen::Vector3d::Zero();
  Eigen::Matrix3d initial_covariance = Eigen::Matrix3d::Zero();
  /// Known association: MRPT's semantics (below). Unknown: observe_unknown with
  /// ekfslam's own confirmation stage and this association method.
  bool unknown_association = false;
  /// Unknown association with MRPT's map management: every unpaired reading starts a
  /// landmark at once and nothing is ever removed (no confirmation, probation or
  /// seldom-seen removal), so the map grows as MRPT's does.
  bool mrpt_map_management = false;
  /// Known association: fuse every reading of a mapped landmark, however far off
  /// (MRPT has no gate), through linearize() and the filter's batched update instead
  /// of observe_known, whose gate cannot be opened wider than chi2(2) ~69.
  bool fuse_everything = false;
  association::AssociationMethod association = association::AssociationMethod::kJcbb;
  double gate_probability = 0.99;  ///< unknown association only (MRPT's data_assoc_IC_chi2_thres)
  double max_range = 1e3;          ///< unknown association: the sensor footprint
  double field_of_view = 2.0 * 3.14159265358979323846;
  bool progress = false;
};

/// ekfslam's RangeBearingSlam fed the same steps. With known association it is set
/// up to do what CRangeBearingKFSLAM2D does:
///  - no prediction while the map is empty (MRPT's OnTransitionModel skips it, so the
///    first scan's landmarks are placed from the initial pose, certain);
///  - prediction p (+) u with F = J_pose and Q = J_u Sigma_u J_u^T (MRPT rotates the
///    increment covariance by the heading: the same matrix);
///  - no gate, no confirmation stage, no landmark removal: every reading of a mapped
///    landmark is fused, every first reading initialises;
///  - all readings of mapped landmarks in one batched update (kfEKFNaive), then the
///    new landmarks from the updated pose (MRPT adds them after the update).
FilterRun run_ekfslam(const std::vector<Step>& steps, const EkfslamFilterOptions& options);

// ---- Accuracy (ekfslam's evaluation for both filters) --------------------------------

/// ATE on the positions, estimate[i] against truth[i] (same length), via
/// ekfslam::absolute_trajectory_error.
AteResult planar_ate(const std::vector<Eigen::Vector3d>& truth, const std::vector<Eigen::Vector3d>& estimate,
                     AlignmentMode alignment = AlignmentMode::kNone);

/// Landmark position errors, landmarks matched by id (ekfslam::landmark_map_error, no
/// alignment). `statistics.mean` is the figure MRPT's kf-slam app prints ("Mean Error").
struct MapErrors {
  ErrorStatistics statistics;
  std::size_t matched = 0;
  std::size_t without_truth = 0;  ///< mapped landmarks whose id has no ground truth
};
MapErrors landmark_errors(const std::map<std::int64_t, Eigen::Vector2d>& estimate,
                          const std::map<std::int64_t, Eigen::Vector2d>& truth);

/// Largest |a - b| over the poses (position, metres) and over the common landmarks.
double max_pose_difference(const std::vector<Eigen::Vector3d>& a, const std::vector<Eigen::Vector3d>& b);
double max_heading_difference(const std::vector<Eigen::Vector3d>& a, const std::vector<Eigen::Vector3d>& b);
double max_landmark_difference(const std::map<std::int64_t, Eigen::Vector2d>& a,
                               const std::map<std::int64_t, Eigen::Vector2d>& b);

// ---- Reporting ----------------------------------------------------------------------

/// Mean of the step times, in microseconds.
double mean_microseconds(const std::vector<double>& seconds);
double median_microseconds(std::vector<double> seconds);

/// One line of a side-by-side table: a label and one value per column.
struct TableRow {
  std::string label;
  std::vector<std::string> cells;
};

/// Prints a markdown table with a header row; columns are sized to fit. The first
/// `left_columns` columns (the label included) are left-aligned, and the last one
/// too if `last_left`; the others right-aligned.
void print_table(const std::vector<std::string>& header, const std::vector<TableRow>& rows,
                 std::size_t left_columns = 1, bool last_left = false);

/// "1.234 ms" / "56.7 us" style.
std::string format_duration(double seconds);

// ---- Modes --------------------------------------------------------------------------

struct CommonOptions {
  std::filesystem::path datasets;  ///< the folder holding mrpt/, mrclam/, victoria_park/
  std::string mrpt_config;         ///< .ini override; empty = the mode's default
  int robot = 0;                   ///< MRCLAM robot, 0 = all five
  long max_steps = 0;              ///< 0 = all
  std::string association = "jcbb";  ///< victoria: jcbb | nn
  int repeat = 1;                  ///< run each filter this many times, keep the fastest timing
  std::string kf_method;           ///< override of the ini's KF method (empty = the ini's)
  long mrpt_max_steps = 0;         ///< victoria: MRPT runs on the first N steps only (0 = all)
};

int run_mrpt_demo_mode(const CommonOptions& options);
int run_mrclam_mode(const CommonOptions& options);
int run_victoria_mode(const CommonOptions& options);

}  // namespace ekfslam::mrpt_comparison
