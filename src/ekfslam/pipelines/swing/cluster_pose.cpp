#include "ekfslam/pipelines/swing/cluster_pose.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/SVD>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "ekfslam/core/chi_square.hpp"
#include "ekfslam/core/so3.hpp"

namespace ekfslam::pipelines::swing {
namespace {

using Matrix6 = Eigen::Matrix<double, 6, 6>;
using Vector6 = Eigen::Matrix<double, 6, 1>;

// Iterations in which a discarded match may come back: the first residuals are those of
// the closed-form start, which the outliers bias; afterwards only discarding, as the
// paper, so the inlier set cannot oscillate.
constexpr int kReadmitIterations = 5;

bool finite_match(const ClusterPointMatch& match) {
  return match.cluster_point.allFinite() && match.camera_point.allFinite() &&
         match.camera_covariance.allFinite();
}

// True when the selected cluster points span at least a plane: the rotation about the
// line through collinear points is not fixed by eq. (6).
bool spans_plane(const std::vector<ClusterPointMatch>& matches, const std::vector<bool>& use) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  int count = 0;
  for (std::size_t k = 0; k < matches.size(); ++k) {
    if (!use[k]) continue;
    mean += matches[k].cluster_point;
    ++count;
  }
  if (count < 3) return false;
  mean /= count;
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (std::size_t k = 0; k < matches.size(); ++k) {
    if (!use[k]) continue;
    const Eigen::Vector3d d = matches[k].cluster_point - mean;
    scatter += d * d.transpose();
  }
  const Eigen::Vector3d eigenvalues =
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(scatter,
                                                     Eigen::EigenvaluesOnly)
          .eigenvalues();  // ascending
  // A spread of 1e-6 of the main extent across the line is numerically a line.
  return eigenvalues(2) > 0.0 && eigenvalues(1) > 1e-12 * eigenvalues(2);
}

}  // namespace

const char* to_string(ClusterPoseFailure failure) {
  switch (failure) {
    case ClusterPoseFailure::kNone:
      return "none";
    case ClusterPoseFailure::kTooFewMatches:
      return "too few (finite) matches";
    case ClusterPoseFailure::kTooFewInliers:
      return "too few inliers after geometric verification";
    case ClusterPoseFailure::kDegenerateGeometry:
      return "cluster points collinear or coincident";
    case ClusterPoseFailure::kNoConvergence:
      return "no convergence";
    case ClusterPoseFailure::kInconsistentResiduals:
      return "residuals far beyond the point covariances";
  }
  return "unknown";
}

bool kabsch_fit(const std::vector<ClusterPointMatch>& matches, const std::vector<bool>& use,
                Eigen::Matrix3d* rotation, Eigen::Vector3d* translation) {
  std::vector<bool> selected(matches.size());
  for (std::size_t k = 0; k < matches.size(); ++k) {
    selected[k] = (use.empty() || (k < use.size() && use[k])) && finite_match(matches[k]);
  }
  if (!spans_plane(matches, selected)) return false;
  Eigen::Vector3d cluster_mean = Eigen::Vector3d::Zero();
  Eigen::Vector3d camera_mean = Eigen::Vector3d::Zero();
  int count = 0;
  for (std::size_t k = 0; k < matches.size(); ++k) {
    if (!selected[k]) continue;
    cluster_mean += matches[k].cluster_point;
    camera_mean += matches[k].camera_point;
    ++count;
  }
  cluster_mean /= count;
  camera_mean /= count;
  Eigen::Matrix3d cross_covariance = Eigen::Matrix3d::Zero();
  for (std::size_t k = 0; k < matches.size(); ++k) {
    if (!selected[k]) continue;
    cross_covariance += (matches[k].cluster_point - cluster_mean) *
                        (matches[k].camera_point - camera_mean).transpose();
  }
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(cross_covariance,
                                              Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d correction = Eigen::Matrix3d::Identity();
  correction(2, 2) = (svd.matrixV() * svd.matrixU().transpose()).determinant() < 0.0 ? -1.0 : 1.0;
  *rotation = svd.matrixV() * correction * svd.matrixU().transpose();
  *translation = camera_mean - *rotation * cluster_mean;
  return true;
}

Eigen::Vector3d cluster_pose_residual(const ClusterPointMatch& match,
                                      const Eigen::Vector3d& translation,
                                      const Eigen::Matrix3d& rotation,
                                      Eigen::Matrix<double, 3, 6>* jacobian) {
  const Eigen::Vector3d rotated = rotation * match.cluster_point;
  if (jacobian != nullptr) {
    // e = cP - exp(dr) R lP - (z + dz):  de/ddz = -I,  de/ddr = hat(R lP).
    jacobian->leftCols<3>() = -Eigen::Matrix3d::Identity();
    jacobian->rightCols<3>() = so3::hat(rotated);
  }
  return match.camera_point - rotated - translation;
}

ClusterPose estimate_cluster_pose(const std::vector<ClusterPointMatch>& matches,
                                  const ClusterPoseOptions& options,
                                  const std::optional<Eigen::Vector3d>& initial_translation,
                                  const std::optional<Eigen::Vector3d>& initial_rotation) {
  if (options.min_matches < 3 || !(options.outlier_factor > 1.0) || options.max_iterations < 1 ||
      !(options.residual_change_tolerance >= 0.0) || !(options.weight_floor_m >= 0.0)) {
    throw std::invalid_argument(
        "estimate_cluster_pose: invalid options (need min_matches >= 3, outlier_factor > 1, "
        "max_iterations >= 1, non-negative tolerance and weight floor)");
  }
  if (initial_translation.has_value() != initial_rotation.has_value()) {
    throw std::invalid_argument(
        "estimate_cluster_pose: give both initial translation and rotation, or neither");
  }
  if (initial_translation &&
      (!initial_translation->allFinite() || !initial_rotation->allFinite())) {
    throw std::invalid_argument("estimate_cluster_pose: non-finite prediction");
  }

  const std::size_t n = matches.size();
  ClusterPose result;
  result.inlier.assign(n, false);

  // Usable matches and their weights W_k = (Sigma_k + s^2 I)^-1 (identity if unweighted).
  std::vector<bool> usable(n, false);
  std::vector<Eigen::Matrix3d> weight(n, Eigen::Matrix3d::Identity());
  int usable_count = 0;
  const double floor_variance = options.weight_floor_m * options.weight_floor_m;
  for (std::size_t k = 0; k < n; ++k) {
    if (!finite_match(matches[k])) continue;
    if (options.weighted) {
      const Eigen::Matrix3d covariance =
          0.5 * (matches[k].camera_covariance + matches[k].camera_covariance.transpose()) +
          floor_variance * Eigen::Matrix3d::Identity();
      const Eigen::LLT<Eigen::Matrix3d> llt(covariance);
      if (llt.info() != Eigen::Success) continue;  // not positive definite: unusable weight
      weight[k] = llt.solve(Eigen::Matrix3d::Identity());
    }
    usable[k] = true;
    ++usable_count;
  }
  if (usable_count < options.min_matches) {
    result.failure = ClusterPoseFailure::kTooFewMatches;
    return result;
  }
  if (!spans_plane(matches, usable)) {
    result.failure = ClusterPoseFailure::kDegenerateGeometry;
    return result;
  }

  Eigen::Matrix3d rotation;
  Eigen::Vector3d translation;
  if (initial_translation) {
    rotation = so3::exp(*initial_rotation);
    translation = *initial_translation;
  } else if (!kabsch_fit(matches, usable, &rotation, &translation)) {
    result.failure = ClusterPoseFailure::kDegenerateGeometry;
    return result;
  }

  // The rejection test uses the weighted (Mahalanobis) residual sqrt(e^T W e) when
  // weighted: for inliers it is chi-distributed with 3 dof whatever the anisotropy of the
  // stereo noise, so "twice the mean" (3.19) cuts ~2 % of inliers. The paper's Euclidean
  // residual (unweighted) cuts far more of the depth-dominated stereo inliers.
  std::vector<double> euclidean(n, 0.0);
  std::vector<double> test(n, 0.0);
  auto compute_residuals = [&]() {
    for (std::size_t k = 0; k < n; ++k) {
      if (!usable[k]) continue;
      const Eigen::Vector3d e = cluster_pose_residual(matches[k], translation, rotation);
      euclidean[k] = e.norm();
      test[k] = options.weighted ? std::sqrt(std::max(0.0, e.dot(weight[k] * e))) : euclidean[k];
    }
  };
  auto normal_equations = [&](const std::vector<bool>& set, Matrix6* hessian, Vector6* gradient,
                              double* chi2) {
    hessian->setZero();
    gradient->setZero();
    *chi2 = 0.0;
    Eigen::Matrix<double, 3, 6> jacobian;
    for (std::size_t k = 0; k < n; ++k) {
      if (!set[k]) continue;
      const Eigen::Vector3d e = cluster_pose_residual(matches[k], translation, rotation, &jacobian);
      const Eigen::Matrix<double, 6, 3> jt_w = jacobian.transpose() * weight[k];
      *hessian += jt_w * jacobian;
      *gradient += jt_w * e;
      *chi2 += e.dot(weight[k] * e);
    }
  };

  std::vector<bool> inlier = usable;
  compute_residuals();
  double previous_mean = 0.0;
  {
    int count = 0;
    for (std::size_t k = 0; k < n; ++k) {
      if (inlier[k]) {
        previous_mean += euclidean[k];
        ++count;
      }
    }
    previous_mean /= count;
  }

  bool converged = false;
  double last_threshold = std::numeric_limits<double>::infinity();  // in test units
  Matrix6 hessian;
  Vector6 gradient;
  double chi2 = 0.0;
  int iteration = 0;
  while (iteration < options.max_iterations) {
    ++iteration;
    normal_equations(inlier, &hessian, &gradient, &chi2);
    const Eigen::LDLT<Matrix6> ldlt(hessian);
    if (ldlt.info() != Eigen::Success || !spans_plane(matches, inlier)) {
      result.failure = ClusterPoseFailure::kDegenerateGeometry;
      result.iterations = iteration;
      return result;
    }
    const Vector6 step = -ldlt.solve(gradient);
    if (!step.allFinite()) {
      result.failure = ClusterPoseFailure::kDegenerateGeometry;
      result.iterations = iteration;
      return result;
    }
    translation += step.head<3>();
    rotation = so3::exp(step.tail<3>()) * rotation;

    // Geometric verification against the mean residual of the current inliers.
    compute_residuals();
    double mean_test = 0.0;
    int count = 0;
    for (std::size_t k = 0; k < n; ++k) {
      if (inlier[k]) {
        mean_test += test[k];
        ++count;
      }
    }
    mean_test /= count;
    const double threshold = options.outlier_factor * mean_test;
    last_threshold = threshold;
    bool changed = false;
    for (std::size_t k = 0; k < n; ++k) {
      if (!usable[k]) continue;
      const bool exceeds = test[k] > threshold && euclidean[k] > options.min_rejection_residual_m;
      if (inlier[k] && exceeds) {
        inlier[k] = false;
        changed = true;
      } else if (!inlier[k] && !exceeds && iteration <= kReadmitIterations) {
        inlier[k] = true;
        changed = true;
      }
    }
    double mean = 0.0;
    count = 0;
    for (std::size_t k = 0; k < n; ++k) {
      if (inlier[k]) {
        mean += euclidean[k];
        ++count;
      }
    }
    if (count < options.min_matches) {
      result.failure = ClusterPoseFailure::kTooFewInliers;
      result.inlier = inlier;
      result.inlier_count = count;
      result.iterations = iteration;
      return result;
    }
    mean /= count;
    const double change = std::abs(mean - previous_mean);
    const bool settled = change <= options.residual_change_tolerance * previous_mean ||
                         change <= options.min_rejection_residual_m;
    previous_mean = mean;
    if (!changed && settled) {
      converged = true;
      break;
    }
  }

  result.iterations = iteration;
  result.inlier = inlier;
  result.translation = translation;
  result.rotation = so3::log(rotation);
  result.inlier_count = 0;
  result.mean_residual = 0.0;
  for (std::size_t k = 0; k < n; ++k) {
    if (!inlier[k]) continue;
    ++result.inlier_count;
    result.mean_residual += euclidean[k];
  }
  result.mean_residual /= result.inlier_count;
  if (!converged) {
    result.failure = ClusterPoseFailure::kNoConvergence;
    return result;
  }

  // Covariance at the solution: (J^T W J)^-1 in [dz; dr], then dr -> r through J_l(r)^-1.
  normal_equations(inlier, &hessian, &gradient, &chi2);
  result.chi2 = chi2;
  const Eigen::LDLT<Matrix6> ldlt(hessian);
  Matrix6 covariance = ldlt.solve(Matrix6::Identity());
  if (ldlt.info() != Eigen::Success || !covariance.allFinite()) {
    result.failure = ClusterPoseFailure::kDegenerateGeometry;
    return result;
  }
  const double variance_factor = chi2 / (3 * result.inlier_count - 6);
  if (options.weighted && options.max_variance_factor > 0.0 &&
      variance_factor > options.max_variance_factor) {
    result.failure = ClusterPoseFailure::kInconsistentResiduals;
    return result;
  }
  if (!options.weighted) {
    covariance *= variance_factor;
  } else if (options.scale_by_residual) {
    // Undo the truncation bias (header): solve s = factor / g(c / sqrt(s)) by fixed point,
    // g(c) = P(chi2_5 < c^2) / P(chi2_3 < c^2), c the last threshold in stated-noise units.
    double scale = variance_factor;
    for (int i = 0; i < 5 && std::isfinite(last_threshold) && scale > 0.0; ++i) {
      const double c2 = last_threshold * last_threshold / scale;
      const double kept = chi_square_cdf(c2, 3.0);
      if (!(kept > 1e-6)) break;
      scale = variance_factor / (chi_square_cdf(c2, 5.0) / kept);
    }
    covariance *= scale;
  }
  Matrix6 to_rotation_vector = Matrix6::Identity();
  to_rotation_vector.bottomRightCorner<3, 3>() = so3::left_jacobian_inverse(result.rotation);
  covariance = to_rotation_vector * covariance * to_rotation_vector.transpose();
  result.covariance = 0.5 * (covariance + covariance.transpose());
  result.valid = true;
  result.failure = ClusterPoseFailure::kNone;
  return result;
}

}  // namespace ekfslam::pipelines::swing
