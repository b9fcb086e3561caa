#pragma once
// Relative pose of a Feature Cluster landmark from its feature matches, the swing-angle
// paper's eq. (6) (section III-F-2):
//
//   ^cP_k = exp(r) ^lP_k + z,   k = 1..M,
//
// solved for [z; r] by Gauss-Newton with geometric verification: in every iteration the
// matches whose residual |^cP_k - exp(r) ^lP_k - z| exceeds outlier_factor times the mean
// residual of the current inliers are discarded ("residuals twice the average", the paper),
// and the iteration stops once an iteration discards nothing and the mean residual has
// settled (relative change below residual_change_tolerance).
//
// Linearisation: the rotation is updated on the left, exp(r') = exp(dr) exp(r), so the
// residual e_k = ^cP_k - exp(r) ^lP_k - z has the Jacobian [-I, hat(exp(r) ^lP_k)] with
// respect to [dz; dr]. Each residual is weighted by W_k = (Sigma_k + s^2 I)^-1, with Sigma_k
// the camera_covariance of the match (stereo: ~1 cm lateral, ~4 cm along the ray at 3 m)
// and s = ClusterPoseOptions::weight_floor_m a small isotropic floor that keeps a zero or
// nearly singular covariance from dominating; with weighted = false every W_k = I (plain
// least squares, the paper's choice).
//
// Covariance of [z; r]: the Gauss-Newton normal matrix inverse (sum J_k^T W_k J_k)^-1 over
// the inliers, mapped from the left-multiplicative increment dr to the rotation vector r by
// J_l(r)^-1 (r = log(exp(dr) exp(r)) ~ r + J_l(r)^-1 dr). When the point covariances are
// trusted (weighted, scale_by_residual = false) this is the covariance as it stands; else
// it is scaled by the residual variance factor chi2 / (3 n - 6) (the a-posteriori variance
// of unit weight), which accounts for covariances that are too small or absent
// (unweighted: it becomes sigma^2 (J^T J)^-1 with sigma^2 the residual variance).
// Weighted, the factor is corrected for the truncation by the verification: inliers kept
// below a Mahalanobis residual c have E[r^2 | r < c] = 3 P(chi2_5 < c^2) / P(chi2_3 < c^2)
// (~0.93 x 3 for c ~ 3.1), so the raw factor would be ~7 % small (Monte-Carlo NEES 6.66
// instead of 6). A factor above max_variance_factor (residuals far beyond the stated point
// noise: a fit to mostly wrong matches) makes the pose invalid.
//
// The result is in the convention of models::relative_point_observe: a cluster whose
// frame coincides with the camera frame that created it has ^lP = ^cP at creation, and
// later [z; r] is the cluster origin and orientation in the current camera frame.

#include <Eigen/Core>
#include <optional>
#include <vector>

namespace ekfslam::pipelines::swing {

struct ClusterPointMatch {
  Eigen::Vector3d cluster_point = Eigen::Vector3d::Zero();  ///< ^lP: feature in cluster coords
  Eigen::Vector3d camera_point = Eigen::Vector3d::Zero();   ///< ^cP: its match now, camera coords
  /// Covariance of camera_point (vision::stereo_point). Used as the weight (see above);
  /// the zero default means "unknown": the residual floor then sets the weight.
  Eigen::Matrix3d camera_covariance = Eigen::Matrix3d::Zero();
};

struct ClusterPoseOptions {
  int min_matches = 16;         ///< paper: pose only with >= 16 matches (before and after)
  double outlier_factor = 2.0;  ///< discard residual > factor * mean inlier residual
  int max_iterations = 50;
  double residual_change_tolerance = 0.01;  ///< relative change of the mean residual: settled
  bool weighted = true;                     ///< weight by (camera_covariance + floor^2 I)^-1
  double weight_floor_m = 0.002;            ///< isotropic floor s added to each covariance (metres)
  /// Scale the covariance by the residual variance factor chi2 / (3 n - 6). Default true:
  /// real stereo covariances are approximate; false when they are exact (Monte-Carlo).
  bool scale_by_residual = true;
  /// Residual (metres) under which no match is discarded whatever the mean: guards a
  /// noise-free fit (mean ~ 0) from rejecting inliers on rounding noise.
  double min_rejection_residual_m = 1e-9;
  /// Weighted only: invalid (kInconsistentResiduals) when chi2 / (3 n - 6) exceeds this,
  /// i.e. the rms Mahalanobis residual is > sqrt(factor) x the stated noise. 0 disables.
  double max_variance_factor = 100.0;
};

/// Why a pose is invalid (kNone when valid).
enum class ClusterPoseFailure {
  kNone,
  kTooFewMatches,          ///< fewer than min_matches finite matches in the input
  kTooFewInliers,          ///< geometric verification left fewer than min_matches
  kDegenerateGeometry,     ///< cluster points (nearly) collinear or coincident: rotation unfixed
  kNoConvergence,          ///< max_iterations reached without settling
  kInconsistentResiduals,  ///< residuals far beyond the point covariances (max_variance_factor)
};

/// Human-readable name of a failure, e.g. for logs.
const char* to_string(ClusterPoseFailure failure);

struct ClusterPose {
  bool valid = false;  ///< false: see failure
  ClusterPoseFailure failure = ClusterPoseFailure::kTooFewMatches;
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();  ///< z: cluster origin, camera coords
  Eigen::Vector3d rotation = Eigen::Vector3d::Zero();     ///< r: ^cP = exp(r) ^lP + z, |r| <= pi
  /// Covariance of [z; r] (6x6), see the header comment. Zero when not valid.
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();
  std::vector<bool> inlier;  ///< per input match (false for non-finite matches)
  int inlier_count = 0;
  double mean_residual = 0.0;  ///< metres, mean Euclidean residual over the inliers
  double chi2 = 0.0;           ///< sum of weighted squared residuals over the inliers
  int iterations = 0;          ///< Gauss-Newton iterations run
};

/// Solves eq. (6) for [z; r] with geometric verification. initial_translation/rotation:
/// a prediction (from the filter; both or neither); if absent, the closed-form Kabsch/Horn
/// solution from all finite matches is the start. Matches with non-finite coordinates are
/// never inliers (they count as missing). Does not throw for bad data (result invalid with
/// the failure); throws std::invalid_argument for invalid options (min_matches < 3,
/// outlier_factor <= 1, max_iterations < 1) or a non-finite prediction.
ClusterPose estimate_cluster_pose(
    const std::vector<ClusterPointMatch>& matches, const ClusterPoseOptions& options = {},
    const std::optional<Eigen::Vector3d>& initial_translation = std::nullopt,
    const std::optional<Eigen::Vector3d>& initial_rotation = std::nullopt);

/// Closed-form least-squares rigid fit (Kabsch/Horn via SVD, reflection-corrected):
/// rotation R and translation t minimising sum |camera_k - R cluster_k - t|^2 over the
/// selected matches (all if `use` is empty). Returns false (outputs untouched) with fewer
/// than 3 usable matches or (nearly) collinear cluster points.
bool kabsch_fit(const std::vector<ClusterPointMatch>& matches, const std::vector<bool>& use,
                Eigen::Matrix3d* rotation, Eigen::Vector3d* translation);

/// Residual ^cP - exp(r) ^lP - z of one match and its optional 3x6 Jacobian with respect
/// to the left-multiplicative increment [dz; dr]: exp(r) -> exp(dr) exp(r), z -> z + dz.
Eigen::Vector3d cluster_pose_residual(const ClusterPointMatch& match,
                                      const Eigen::Vector3d& translation,
                                      const Eigen::Matrix3d& rotation,
                                      Eigen::Matrix<double, 3, 6>* jacobian = nullptr);

}  // namespace ekfslam::pipelines::swing
