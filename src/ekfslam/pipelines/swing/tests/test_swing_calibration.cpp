#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "ekfslam/core/so3.hpp"
#include "ekfslam/io/swing_truth.hpp"
#include "ekfslam/models/swing_rate.hpp"
#include "ekfslam/pipelines/swing/swing_calibration.hpp"

namespace ekfslam::pipelines::swing {
namespace {

namespace fs = std::filesystem;
constexpr double kPi = std::numbers::pi;
constexpr double kDegree = kPi / 180.0;

fs::path datasets_dir() {
  if (const char* from_environment = std::getenv("EKFSLAM_DATASETS")) return from_environment;
  return EKFSLAM_DATASETS_DIR;
}

struct Poses {
  std::vector<Eigen::Matrix3d> rotations;
  std::vector<Eigen::Vector3d> positions;
};

// KITTI-style poses.txt: 12 numbers a line, the 3x4 camera-to-world [R | t] row-major.
Poses read_poses(const fs::path& path, int first, int last) {
  std::ifstream in(path);
  if (!in) {
    throw std::runtime_error("swing sample not found: " + path.string() +
                             " (set EKFSLAM_DATASETS to the datasets folder)");
  }
  Poses poses;
  std::string line;
  for (int frame = 0; std::getline(in, line) && frame <= last; ++frame) {
    if (frame < first) continue;
    std::istringstream fields(line);
    Eigen::Matrix<double, 3, 4> pose;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 4; ++c) fields >> pose(r, c);
    }
    if (!fields) throw std::runtime_error(path.string() + ": bad line " + std::to_string(frame));
    poses.rotations.push_back(pose.leftCols<3>());
    poses.positions.push_back(pose.col(3));
  }
  return poses;
}

double axis_angle_error_deg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::atan2(a.cross(b).norm(), a.dot(b)) / kDegree;
}

double distance_from_line(const Eigen::Vector3d& p, const io::SwingAxis& line) {
  const Eigen::Vector3d d = p - line.point;
  return (d - d.dot(line.direction) * line.direction).norm();
}

// A synthetic calibration swing of the swing_sample geometry: frame 0 at the origin with
// identity rotation (it defines the world), swing 0 -> +25 -> -25 -> 0 deg.
struct Arc {
  io::SwingAxis axis{Eigen::Vector3d(0.457, 0.635, 5.479),
                     Eigen::Vector3d(0.0075, -0.8916, -0.4529).normalized()};
  Poses truth;
};

Arc make_arc(int count, double amplitude_deg) {
  Arc arc;
  for (int i = 0; i < count; ++i) {
    const double alpha = amplitude_deg * kDegree * std::sin(2.0 * kPi * i / count);
    const Eigen::Matrix3d swing = so3::exp(alpha * arc.axis.direction);
    arc.truth.rotations.push_back(swing);
    arc.truth.positions.push_back(arc.axis.point + swing * (-arc.axis.point));
  }
  return arc;
}

Poses add_noise(const Poses& truth, double position_std, double rotation_std, std::mt19937& rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  Poses noisy = truth;
  for (std::size_t i = 1; i < truth.rotations.size(); ++i) {  // frame 0 is the exact origin
    noisy.positions[i] += position_std * Eigen::Vector3d(normal(rng), normal(rng), normal(rng));
    noisy.rotations[i] =
        so3::exp(rotation_std * Eigen::Vector3d(normal(rng), normal(rng), normal(rng))) *
        truth.rotations[i];
  }
  return noisy;
}

TEST(SwingCalibration, NoiseFreeArcIsExact) {
  const Arc arc = make_arc(200, 25.0);
  const SwingAxisFit fit = fit_swing_axis(arc.truth.rotations, arc.truth.positions);
  EXPECT_LT(axis_angle_error_deg(fit.direction, arc.axis.direction), 1e-7);
  EXPECT_LT(distance_from_line(fit.centre, arc.axis), 1e-9);
  EXPECT_NEAR(fit.span_rad, 50.0 * kDegree, 1e-3);
  EXPECT_NEAR(fit.radius, distance_from_line(Eigen::Vector3d::Zero(), arc.axis), 1e-9);
  const Eigen::Vector2d angles = models::swing_axis_angles(fit.direction);
  EXPECT_DOUBLE_EQ(fit.inclination, angles(0));
  EXPECT_DOUBLE_EQ(fit.azimuth, angles(1));
  EXPECT_LT(fit.rms_residual_m, 1e-9);
  // The centre is the foot in the plane of camera 0's arc.
  EXPECT_NEAR((fit.centre).dot(fit.direction), 0.0, 1e-9);
}

TEST(SwingCalibration, OrientationRules) {
  const Arc arc = make_arc(100, 25.0);
  // The first swing (positive about the true axis) makes the fitted axis the true one.
  EXPECT_GT(
      fit_swing_axis(arc.truth.rotations, arc.truth.positions).direction.dot(arc.axis.direction),
      0.99);
  // A down hint towards the carbody (in front of and below the camera, ~ +z, +y) gives
  // the axis pointing away from it, here also the true one ...
  const Eigen::Vector3d carbody(0.0, 0.5, 3.0);
  SwingAxisFit fit = fit_swing_axis(arc.truth.rotations, arc.truth.positions, {}, carbody);
  EXPECT_GT(fit.direction.dot(arc.axis.direction), 0.99);
  EXPECT_LT(carbody.dot(fit.direction), 0.0);
  // ... and a hint on the other side flips it and the angles with it.
  fit = fit_swing_axis(arc.truth.rotations, arc.truth.positions, {}, -carbody);
  EXPECT_LT(fit.direction.dot(arc.axis.direction), -0.99);
  EXPECT_LT(fit.swing_angles_rad[arc.truth.rotations.size() / 4], 0.0);
}

TEST(SwingCalibration, RefusesTooSmallSwing) {
  const Arc arc = make_arc(50, 4.0);  // span 8 deg
  try {
    fit_swing_axis(arc.truth.rotations, arc.truth.positions);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& error) {
    const std::string message = error.what();
    EXPECT_NE(message.find("too small"), std::string::npos) << message;
    EXPECT_NE(message.find("span 7.98 deg < min 10.00 deg"), std::string::npos) << message;
  }
  SwingAxisFitOptions options;
  options.min_span_deg = 5.0;
  EXPECT_NO_THROW(fit_swing_axis(arc.truth.rotations, arc.truth.positions, options));
  const std::vector<Eigen::Matrix3d> two(arc.truth.rotations.begin(),
                                         arc.truth.rotations.begin() + 2);
  const std::vector<Eigen::Vector3d> two_positions(arc.truth.positions.begin(),
                                                   arc.truth.positions.begin() + 2);
  EXPECT_THROW(fit_swing_axis(two, two_positions), std::invalid_argument);
  EXPECT_THROW(fit_swing_axis(arc.truth.rotations, two_positions), std::invalid_argument);
}

// Poses of unequal quality (every third 10x noisier, as when a cluster is tracked from
// few matches far from its keyframe): weighting by the rotation variances beats the equal
// weights over the seeds and keeps the axis NEES near its 2 dof.
TEST(SwingCalibration, RotationVariancesWeightThePoses) {
  const Arc arc = make_arc(200, 25.0);
  std::mt19937 rng(5);
  std::normal_distribution<double> normal(0.0, 1.0);
  constexpr int kSeeds = 30;
  const Eigen::Vector2d true_angles = models::swing_axis_angles(arc.axis.direction);
  double weighted2 = 0.0, equal2 = 0.0, nees = 0.0;
  for (int seed = 0; seed < kSeeds; ++seed) {
    Poses noisy = arc.truth;
    std::vector<double> variances(noisy.rotations.size(), 0.0);
    for (std::size_t i = 1; i < noisy.rotations.size(); ++i) {
      const double sigma = (i % 3 == 0 ? 1.0 : 0.1) * kDegree;
      variances[i] = sigma * sigma;
      noisy.rotations[i] =
          so3::exp(sigma * Eigen::Vector3d(normal(rng), normal(rng), normal(rng))) *
          noisy.rotations[i];
    }
    const SwingAxisFit weighted =
        fit_swing_axis(noisy.rotations, noisy.positions, {}, std::nullopt, variances);
    const SwingAxisFit equal = fit_swing_axis(noisy.rotations, noisy.positions);
    weighted2 += std::pow(axis_angle_error_deg(weighted.direction, arc.axis.direction), 2);
    equal2 += std::pow(axis_angle_error_deg(equal.direction, arc.axis.direction), 2);
    const Eigen::Vector2d e(weighted.inclination - true_angles(0),
                            weighted.azimuth - true_angles(1));
    nees += e.dot(weighted.covariance.bottomRightCorner<2, 2>().inverse() * e);
  }
  const double weighted_rms = std::sqrt(weighted2 / kSeeds);
  const double equal_rms = std::sqrt(equal2 / kSeeds);
  nees /= kSeeds;
  std::printf("axis rms error weighted %.4f deg, equal %.4f deg, weighted NEES %.2f (2)\n",
              weighted_rms, equal_rms, nees);
  // Inverse-variance weights: the noisy third carries 1/100 of the information, so the
  // error is about that of the 133 good poses alone; equal weights are dominated by the
  // 67 noisy ones (variance ~ (67 * 100 + 133) / 200^2 against 1 / 133): ~ 3x.
  EXPECT_LT(weighted_rms, 0.6 * equal_rms);
  EXPECT_GT(nees, 0.8);
  EXPECT_LT(nees, 3.5);
  std::vector<double> wrong_size(3, 1e-6);
  EXPECT_THROW(fit_swing_axis(arc.truth.rotations, arc.truth.positions, {}, std::nullopt,
                              wrong_size),
               std::invalid_argument);
}

// Tracker-like pose noise (5 mm, 0.1 deg per pose, 200 poses over +-25 deg): errors within
// 4 sigma of the fit's own covariance, and its normalised errors consistent over seeds.
TEST(SwingCalibration, NoisyArcWithinItsCovariance) {
  const Arc arc = make_arc(200, 25.0);
  std::mt19937 rng(11);
  constexpr int kSeeds = 30;
  double max_axis_error_deg = 0.0, max_centre_error_m = 0.0;
  double centre_nees = 0.0, axis_nees = 0.0;
  const Eigen::Vector2d true_angles = models::swing_axis_angles(arc.axis.direction);
  for (int seed = 0; seed < kSeeds; ++seed) {
    const Poses noisy = add_noise(arc.truth, 0.005, 0.1 * kDegree, rng);
    const SwingAxisFit fit = fit_swing_axis(noisy.rotations, noisy.positions);
    max_axis_error_deg =
        std::max(max_axis_error_deg, axis_angle_error_deg(fit.direction, arc.axis.direction));
    const double centre_error = distance_from_line(fit.centre, arc.axis);
    max_centre_error_m = std::max(max_centre_error_m, centre_error);
    const Eigen::Vector2d angle_error(fit.inclination - true_angles(0),
                                      fit.azimuth - true_angles(1));
    axis_nees += angle_error.dot(fit.covariance.bottomRightCorner<2, 2>().inverse() * angle_error);
    // The centre error normal to the axis against the in-plane covariance (rank 2 + floor):
    // |e|^2 / (e^T Sigma e / |e|^2) is chi2 with 2 dof for an isotropic in-plane Sigma.
    const Eigen::Vector3d foot =
        arc.axis.point + (fit.centre - arc.axis.point).dot(arc.axis.direction) * arc.axis.direction;
    const Eigen::Vector3d centre_offset = fit.centre - foot;
    const double centre_variance = centre_offset.normalized().dot(
        fit.covariance.topLeftCorner<3, 3>() * centre_offset.normalized());
    centre_nees += centre_offset.squaredNorm() / centre_variance;
    EXPECT_LT(centre_error, 4.0 * std::sqrt(fit.covariance.topLeftCorner<3, 3>().trace()));
  }
  axis_nees /= kSeeds;    // E = 2
  centre_nees /= kSeeds;  // E = 2
  std::printf(
      "calibration 5 mm / 0.1 deg: max axis error %.4f deg, max centre error %.2f mm, mean "
      "NEES axis %.2f (2), centre %.2f (2)\n",
      max_axis_error_deg, 1e3 * max_centre_error_m, axis_nees, centre_nees);
  // Noise bound: axis noise sigma_rot / sqrt(sum alpha^2) ~ 1.7e-3 / 3.5 rad = 0.03 deg.
  EXPECT_LT(max_axis_error_deg, 0.15);
  // Centre: 5 mm / sqrt(200) per coordinate through the arc's leverage, a few mm.
  EXPECT_LT(max_centre_error_m, 0.02);
  EXPECT_GT(axis_nees, 0.8);
  EXPECT_LT(axis_nees, 3.5);
  EXPECT_GT(centre_nees, 0.8);
  EXPECT_LT(centre_nees, 3.5);
}

// The swing_sample ground truth of the calibration swing (frames 15-215, +-25 deg).
TEST(SwingCalibration, SwingSampleTruthGivesTheAxis) {
  const fs::path dir = datasets_dir() / "swing_sample";
  const Poses poses = read_poses(dir / "poses.txt", 15, 215);
  ASSERT_EQ(poses.rotations.size(), 201u);
  const io::SwingAxis truth = io::read_swing_axis(dir / "axis.txt");
  const SwingAxisFit fit =
      fit_swing_axis(poses.rotations, poses.positions, {}, Eigen::Vector3d(0.0, 0.5, 3.0));
  const double axis_error = axis_angle_error_deg(fit.direction, truth.direction);
  const double centre_error = distance_from_line(fit.centre, truth);
  std::printf(
      "swing_sample truth: axis error %.5f deg, centre %.3f mm off the axis, span %.2f "
      "deg, radius %.3f m\n",
      axis_error, 1e3 * centre_error, fit.span_rad / kDegree, fit.radius);
  EXPECT_LT(axis_error, 0.05);
  EXPECT_LT(centre_error, 0.001);
  EXPECT_NEAR(fit.span_rad / kDegree, 50.0, 0.5);

  std::mt19937 rng(12);
  double max_axis_error = 0.0, max_centre_error = 0.0;
  for (int seed = 0; seed < 10; ++seed) {
    const Poses noisy = add_noise(poses, 0.005, 0.1 * kDegree, rng);
    const SwingAxisFit noisy_fit =
        fit_swing_axis(noisy.rotations, noisy.positions, {}, Eigen::Vector3d(0.0, 0.5, 3.0));
    max_axis_error =
        std::max(max_axis_error, axis_angle_error_deg(noisy_fit.direction, truth.direction));
    max_centre_error = std::max(max_centre_error, distance_from_line(noisy_fit.centre, truth));
  }
  std::printf(
      "swing_sample + 5 mm / 0.1 deg noise (10 seeds): max axis error %.4f deg, max "
      "centre error %.2f mm\n",
      max_axis_error, 1e3 * max_centre_error);
  EXPECT_LT(max_axis_error, 0.15);
  EXPECT_LT(max_centre_error, 0.02);
}

}  // namespace
}  // namespace ekfslam::pipelines::swing
