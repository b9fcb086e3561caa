#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <stdexcept>
#include <vector>

#include "ekfslam/core/chi_square.hpp"
#include "ekfslam/core/numerical_jacobian.hpp"
#include "ekfslam/core/so3.hpp"
#include "ekfslam/pipelines/swing/cluster_pose.hpp"

namespace ekfslam::pipelines::swing {
namespace {

using Matrix6 = Eigen::Matrix<double, 6, 6>;
using Vector6 = Eigen::Matrix<double, 6, 1>;

// Stereo-like noise at 2-3 m (12 cm baseline, ~0.1 px disparity): ~1 cm lateral,
// ~4 cm along the viewing ray.
constexpr double kLateralStd = 0.01;
constexpr double kDepthStd = 0.04;

Eigen::Matrix3d stereo_covariance(const Eigen::Vector3d& point) {
  const Eigen::Vector3d ray = point.normalized();
  return kLateralStd * kLateralStd * Eigen::Matrix3d::Identity() +
         (kDepthStd * kDepthStd - kLateralStd * kLateralStd) * ray * ray.transpose();
}

struct Scenario {
  std::vector<ClusterPointMatch> matches;
  std::vector<bool> is_outlier;
  Eigen::Vector3d translation;
  Eigen::Matrix3d rotation;
};

// A cluster created at a keyframe (cluster frame = that camera frame: features 2-3 m in
// front), seen now from a camera turned by up to ~20 deg and shifted by up to 0.5 m.
// Outliers: half are matches to another feature of the cluster (gross), half a
// neighbouring wrong corner 15-50 cm off.
Scenario make_scenario(std::mt19937& rng, int count, double outlier_fraction,
                       double noise_scale = 1.0) {
  std::uniform_real_distribution<double> lateral(-1.2, 1.2);
  std::uniform_real_distribution<double> depth(2.0, 3.0);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::uniform_real_distribution<double> uniform01(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  Scenario s;
  const Eigen::Vector3d rotation_vector =
      Eigen::Vector3d(unit(rng), unit(rng), unit(rng)).normalized() * 0.35 * uniform01(rng);
  s.rotation = so3::exp(rotation_vector);
  s.translation = 0.5 * Eigen::Vector3d(unit(rng), unit(rng), unit(rng));
  std::vector<Eigen::Vector3d> truth_points;
  for (int k = 0; k < count; ++k) {
    ClusterPointMatch match;
    match.cluster_point = Eigen::Vector3d(lateral(rng), 0.6 * lateral(rng), depth(rng));
    const Eigen::Vector3d seen = s.rotation * match.cluster_point + s.translation;
    match.camera_covariance = noise_scale * noise_scale * stereo_covariance(seen);
    const Eigen::LLT<Eigen::Matrix3d> llt(match.camera_covariance);
    match.camera_point =
        seen + llt.matrixL() * Eigen::Vector3d(normal(rng), normal(rng), normal(rng));
    truth_points.push_back(seen);
    s.matches.push_back(match);
  }
  s.is_outlier.assign(static_cast<std::size_t>(count), false);
  const int outliers = static_cast<int>(std::lround(outlier_fraction * count));
  std::uniform_int_distribution<int> pick(0, count - 1);
  for (int k = 0; k < outliers; ++k) {
    const auto index = static_cast<std::size_t>(k);  // matches are in random order already
    if (k % 2 == 0) {
      s.matches[index].camera_point = truth_points[static_cast<std::size_t>(pick(rng))];
    } else {
      const Eigen::Vector3d direction =
          Eigen::Vector3d(normal(rng), normal(rng), normal(rng)).normalized();
      s.matches[index].camera_point += (0.15 + 0.35 * uniform01(rng)) * direction;
    }
    s.is_outlier[index] = (s.matches[index].camera_point - truth_points[index]).norm() > 0.1;
  }
  return s;
}

// The covariance of [z; r] the inliers predict at the true pose (weights as the estimator
// with a zero floor), mapped to the rotation vector.
Matrix6 predicted_covariance(const Scenario& s, const std::vector<bool>& use) {
  Matrix6 hessian = Matrix6::Zero();
  Eigen::Matrix<double, 3, 6> jacobian;
  for (std::size_t k = 0; k < s.matches.size(); ++k) {
    if (!use[k]) continue;
    cluster_pose_residual(s.matches[k], s.translation, s.rotation, &jacobian);
    hessian += jacobian.transpose() * s.matches[k].camera_covariance.inverse() * jacobian;
  }
  Matrix6 map = Matrix6::Identity();
  map.bottomRightCorner<3, 3>() = so3::left_jacobian_inverse(so3::log(s.rotation));
  return map * hessian.inverse() * map.transpose();
}

Vector6 pose_error(const ClusterPose& pose, const Scenario& s) {
  Vector6 error;
  error.head<3>() = pose.translation - s.translation;
  error.tail<3>() = pose.rotation - so3::log(s.rotation);
  return error;
}

TEST(ClusterPose, ResidualJacobianMatchesNumerical) {
  std::mt19937 rng(1);
  const Scenario s = make_scenario(rng, 20, 0.0);
  for (const ClusterPointMatch& match : s.matches) {
    Eigen::Matrix<double, 3, 6> analytic;
    cluster_pose_residual(match, s.translation, s.rotation, &analytic);
    const VectorFunction f = [&](const Eigen::VectorXd& d) -> Eigen::VectorXd {
      return cluster_pose_residual(match, s.translation + d.head<3>(),
                                   so3::exp(d.tail<3>()) * s.rotation);
    };
    EXPECT_LT(jacobian_error(analytic, numerical_jacobian(f, Eigen::VectorXd::Zero(6))), 1e-8);
  }
}

TEST(ClusterPose, NoiseFreeExactWithoutRejections) {
  std::mt19937 rng(2);
  Scenario s = make_scenario(rng, 100, 0.0, 0.0);
  for (ClusterPointMatch& m : s.matches) m.camera_covariance = stereo_covariance(m.camera_point);
  const ClusterPose pose = estimate_cluster_pose(s.matches);
  ASSERT_TRUE(pose.valid) << to_string(pose.failure);
  EXPECT_EQ(pose.inlier_count, 100);
  EXPECT_LT(pose_error(pose, s).norm(), 1e-9);
  EXPECT_LT(pose.mean_residual, 1e-9);
}

// Pose within the chi-square bound of its predicted covariance, outliers flagged, few
// inliers lost, for cluster sizes of the paper (100-350 features) and 20-30 % outliers.
TEST(ClusterPose, RecoversPoseAndFlagsOutliers) {
  std::mt19937 rng(3);
  const double nees_bound = chi_square_quantile(0.999, 6.0);
  int trials = 0;
  for (const int count : {100, 200, 350}) {
    for (const double outlier_fraction : {0.2, 0.3}) {
      for (int repeat = 0; repeat < 3; ++repeat, ++trials) {
        const Scenario s = make_scenario(rng, count, outlier_fraction);
        const ClusterPose pose = estimate_cluster_pose(s.matches);
        ASSERT_TRUE(pose.valid) << to_string(pose.failure) << " count " << count;
        int flagged_outliers = 0, outliers = 0, kept_inliers = 0, inliers = 0;
        for (std::size_t k = 0; k < s.matches.size(); ++k) {
          if (s.is_outlier[k]) {
            ++outliers;
            flagged_outliers += pose.inlier[k] ? 0 : 1;
          } else {
            ++inliers;
            kept_inliers += pose.inlier[k] ? 1 : 0;
          }
        }
        // Every outlier is >= 10 cm off, i.e. >= 2.5 sigma even along the ray and ~10+
        // sigma laterally; allow a few along-ray ones to pass.
        EXPECT_GE(flagged_outliers, outliers * 95 / 100) << count << " " << outlier_fraction;
        // "Twice the mean" Mahalanobis residual (~3.0-3.2 for chi_3) cuts ~2-3 % of inliers.
        EXPECT_GE(kept_inliers, inliers * 90 / 100) << count << " " << outlier_fraction;
        std::vector<bool> true_inliers(s.is_outlier.size());
        for (std::size_t k = 0; k < true_inliers.size(); ++k) true_inliers[k] = !s.is_outlier[k];
        const Vector6 error = pose_error(pose, s);
        const Matrix6 truth_covariance = predicted_covariance(s, true_inliers);
        EXPECT_LT(error.dot(truth_covariance.ldlt().solve(error)), nees_bound)
            << "count " << count << " translation error " << error.head<3>().transpose();
        // The estimator's own covariance agrees with the prediction (trace within 30 %).
        EXPECT_NEAR(pose.covariance.trace() / truth_covariance.trace(), 1.0, 0.3);
        EXPECT_LT(pose.iterations, 30);
      }
    }
  }
  EXPECT_EQ(trials, 18);
}

// Monte-Carlo consistency: with exact point covariances (no floor, no residual scaling)
// the mean NEES of [z; r] over N runs lies in the two-sided 99 % band of chi2(6N)/N.
TEST(ClusterPose, MonteCarloNeesWithinChiSquareBand) {
  std::mt19937 rng(4);
  ClusterPoseOptions options;
  options.weight_floor_m = 0.0;
  options.scale_by_residual = false;
  constexpr int kRuns = 200;
  double nees_sum = 0.0;
  double scaled_nees_sum = 0.0;
  ClusterPoseOptions scaled = options;
  scaled.scale_by_residual = true;
  for (int run = 0; run < kRuns; ++run) {
    const Scenario s = make_scenario(rng, 150, 0.25);
    const ClusterPose pose = estimate_cluster_pose(s.matches, options);
    ASSERT_TRUE(pose.valid) << to_string(pose.failure);
    const Vector6 error = pose_error(pose, s);
    nees_sum += error.dot(pose.covariance.ldlt().solve(error));
    const ClusterPose scaled_pose = estimate_cluster_pose(s.matches, scaled);
    ASSERT_TRUE(scaled_pose.valid);
    scaled_nees_sum += error.dot(scaled_pose.covariance.ldlt().solve(error));
  }
  const double dof = 6.0 * kRuns;
  const double lower = chi_square_quantile(0.005, dof) / kRuns;
  const double upper = chi_square_quantile(0.995, dof) / kRuns;
  const double mean_nees = nees_sum / kRuns;
  const double scaled_mean_nees = scaled_nees_sum / kRuns;
  RecordProperty("mean_nees", std::to_string(mean_nees));
  EXPECT_GT(mean_nees, lower);
  EXPECT_LT(mean_nees, upper);
  EXPECT_GT(scaled_mean_nees, lower);
  EXPECT_LT(scaled_mean_nees, upper);
  std::printf("cluster pose Monte-Carlo mean NEES %.3f (scaled %.3f), 99%% band [%.3f, %.3f]\n",
              mean_nees, scaled_mean_nees, lower, upper);
}

TEST(ClusterPose, PredictionStartAndUnweighted) {
  std::mt19937 rng(5);
  const Scenario s = make_scenario(rng, 200, 0.25);
  const Eigen::Vector3d predicted_translation = s.translation + Eigen::Vector3d(0.05, -0.03, 0.1);
  const Eigen::Vector3d predicted_rotation =
      so3::log(so3::exp(Eigen::Vector3d(0.03, -0.02, 0.04)) * s.rotation);
  const ClusterPose predicted =
      estimate_cluster_pose(s.matches, {}, predicted_translation, predicted_rotation);
  const ClusterPose closed_form = estimate_cluster_pose(s.matches);
  ASSERT_TRUE(predicted.valid);
  ASSERT_TRUE(closed_form.valid);
  EXPECT_LT((predicted.translation - closed_form.translation).norm(), 1e-6);
  EXPECT_LT((predicted.rotation - closed_form.rotation).norm(), 1e-6);

  // The paper's plain least squares (Euclidean residuals): the pose is still found, with
  // the larger error of ignoring the depth anisotropy (bounded by its own covariance).
  ClusterPoseOptions plain;
  plain.weighted = false;
  const ClusterPose unweighted = estimate_cluster_pose(s.matches, plain);
  ASSERT_TRUE(unweighted.valid) << to_string(unweighted.failure);
  const Vector6 error = pose_error(unweighted, s);
  EXPECT_LT(error.dot(unweighted.covariance.ldlt().solve(error)), chi_square_quantile(0.999, 6.0));
  EXPECT_LT(error.head<3>().norm(), 0.03);
}

TEST(ClusterPose, DegenerateInput) {
  std::mt19937 rng(6);
  Scenario s = make_scenario(rng, 40, 0.0);
  // Fewer than 16 matches.
  const std::vector<ClusterPointMatch> few(s.matches.begin(), s.matches.begin() + 15);
  ClusterPose pose = estimate_cluster_pose(few);
  EXPECT_FALSE(pose.valid);
  EXPECT_EQ(pose.failure, ClusterPoseFailure::kTooFewMatches);
  // Exactly 16 clean ones are enough.
  const std::vector<ClusterPointMatch> sixteen(s.matches.begin(), s.matches.begin() + 16);
  EXPECT_TRUE(estimate_cluster_pose(sixteen).valid);

  // NaN matches are never inliers and do not count.
  std::vector<ClusterPointMatch> with_nan = s.matches;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  with_nan[3].camera_point.x() = nan;
  with_nan[7].cluster_point.z() = nan;
  with_nan[9].camera_covariance(0, 0) = nan;
  pose = estimate_cluster_pose(with_nan);
  ASSERT_TRUE(pose.valid);
  EXPECT_FALSE(pose.inlier[3]);
  EXPECT_FALSE(pose.inlier[7]);
  EXPECT_FALSE(pose.inlier[9]);
  EXPECT_TRUE(pose.translation.allFinite());
  std::vector<ClusterPointMatch> mostly_nan = s.matches;
  for (std::size_t k = 0; k < 30; ++k) mostly_nan[k].camera_point.y() = nan;
  EXPECT_EQ(estimate_cluster_pose(mostly_nan).failure, ClusterPoseFailure::kTooFewMatches);

  // Collinear cluster points: the rotation about the line is not fixed.
  std::vector<ClusterPointMatch> collinear = s.matches;
  for (std::size_t k = 0; k < collinear.size(); ++k) {
    const double t = static_cast<double>(k) / 40.0;
    collinear[k].cluster_point = Eigen::Vector3d(-1.0 + 2.0 * t, 0.5 * t, 2.5);
    collinear[k].camera_point = s.rotation * collinear[k].cluster_point + s.translation;
  }
  pose = estimate_cluster_pose(collinear);
  EXPECT_FALSE(pose.valid);
  EXPECT_EQ(pose.failure, ClusterPoseFailure::kDegenerateGeometry);

  // Mostly garbage: verification leaves fewer than 16.
  std::vector<ClusterPointMatch> garbage = s.matches;
  std::uniform_real_distribution<double> wide(-3.0, 3.0);
  for (std::size_t k = 0; k < 30; ++k) {
    garbage[k].camera_point = Eigen::Vector3d(wide(rng), wide(rng), 3.0 + wide(rng));
  }
  pose = estimate_cluster_pose(garbage);
  EXPECT_FALSE(pose.valid);
  EXPECT_NE(pose.failure, ClusterPoseFailure::kNone);

  // Bad options and half a prediction throw.
  ClusterPoseOptions bad;
  bad.outlier_factor = 1.0;
  EXPECT_THROW(estimate_cluster_pose(s.matches, bad), std::invalid_argument);
  EXPECT_THROW(estimate_cluster_pose(s.matches, {}, Eigen::Vector3d::Zero(), std::nullopt),
               std::invalid_argument);
  EXPECT_THROW(
      estimate_cluster_pose(s.matches, {}, Eigen::Vector3d::Constant(nan), Eigen::Vector3d::Zero()),
      std::invalid_argument);
}

}  // namespace
}  // namespace ekfslam::pipelines::swing
