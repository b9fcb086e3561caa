#pragma once
// Batch least squares over a whole planar run: every pose (one per scan), every point
// landmark, relative-odometry factors between successive poses and range-bearing
// factors, solved by Levenberg-Marquardt on the sparse normal equations with a Huber
// weight on the range-bearing factors (iteratively reweighted).
//
// Why a smoother beside the EKF: association decisions made online see the map and the
// pose as they were at the time. A smoothed pose is consistent with the final map, so
// re-associating every reading against it (MRCLAM's association refinement,
// mrclam_refinement.hpp) sees the landmarks as separable as the data allow. The EKF
// stays the estimator of record; the smoother only informs the labels.

#include <Eigen/Core>
#include <vector>

#include "ekfslam/models/range_bearing_2d.hpp"

namespace ekfslam::pipelines {

/// Pose `to` measured in the frame of pose `from`: (dx, dy, dtheta).
struct GraphOdometryFactor {
  int from = 0;
  int to = 0;
  Eigen::Vector3d delta = Eigen::Vector3d::Zero();
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Identity();
};

struct GraphRangeBearingFactor {
  int pose = 0;
  int landmark = 0;
  Eigen::Vector2d z = Eigen::Vector2d::Zero();  ///< (range, bearing)
  Eigen::Matrix2d covariance = Eigen::Matrix2d::Identity();
  /// A shared error offset this reading carries (index into LandmarkGraph::offsets), or
  /// -1: z = h(pose, landmark) + offset + noise. Readings whose errors are correlated
  /// (a camera's, over seconds) share one, so a common error is charged once.
  int offset = -1;
};

/// A prior on one pose or one landmark (e.g. to hold the boundary of a window fixed).
struct GraphPosePrior {
  int pose = 0;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Identity();
};
struct GraphLandmarkPrior {
  int landmark = 0;
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  Eigen::Matrix2d covariance = Eigen::Matrix2d::Identity();
};

struct LandmarkGraph {
  std::vector<Eigen::Vector3d> poses;      ///< initial values
  std::vector<Eigen::Vector2d> landmarks;  ///< initial values
  /// A prior on pose 0 fixes the gauge (the frame).
  Eigen::Vector3d prior_pose = Eigen::Vector3d::Zero();
  Eigen::Matrix3d prior_covariance = Eigen::Matrix3d::Identity() * 1e-6;
  std::vector<GraphOdometryFactor> odometry;
  std::vector<GraphRangeBearingFactor> readings;
  std::vector<GraphPosePrior> pose_priors;          ///< besides the one on pose 0
  /// Zero-mean prior covariance of each shared error offset (a variable, estimated).
  std::vector<Eigen::Matrix2d> offsets;
  std::vector<GraphLandmarkPrior> landmark_priors;
  models::RangeBearingSensor sensor;
};

struct LandmarkGraphOptions {
  int max_iterations = 30;
  /// Huber threshold on a reading's whitened residual norm (sigmas); <= 0: plain least
  /// squares. 2.45 is the 95 % point of a 2-dof chi.
  double huber_threshold = 2.45;
  /// The same on an odometry factor's whitened residual; <= 0 (default): plain least
  /// squares. A slip or a collision is a gross odometry error: quadratically charged,
  /// the cheapest explanation can be to relabel the landmarks seen around it.
  double odometry_huber_threshold = 0.0;
  /// Stop when the relative cost decrease falls below this.
  double relative_tolerance = 1e-7;
};

struct LandmarkGraphSolution {
  std::vector<Eigen::Vector3d> poses;
  std::vector<Eigen::Vector2d> landmarks;
  std::vector<Eigen::Vector2d> offsets;
  double initial_cost = 0.0;  ///< robust cost (sum of squared whitened residuals, Huber)
  double final_cost = 0.0;
  /// The final cost's odometry and (robust) reading terms: against their degrees of
  /// freedom they tell whether each noise model is too loose or too tight.
  double odometry_cost = 0.0;
  double reading_cost = 0.0;
  int iterations = 0;
};

/// Solves the graph. Throws std::invalid_argument for an empty graph, a factor naming
/// a pose or landmark that does not exist, a covariance that is not positive definite
/// or a non-finite value.
LandmarkGraphSolution smooth_landmark_graph(const LandmarkGraph& graph, const LandmarkGraphOptions& options = {});

/// Pose b in the frame of pose a, (R(a)^T (b - a)_xy, wrap(b_theta - a_theta)), with
/// optional Jacobians with respect to a and b.
Eigen::Vector3d relative_pose_2d(const Eigen::Vector3d& a, const Eigen::Vector3d& b, Eigen::Matrix3d* J_a = nullptr,
                                 Eigen::Matrix3d* J_b = nullptr);

}  // namespace ekfslam::pipelines
