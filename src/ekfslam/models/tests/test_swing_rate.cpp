#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <stdexcept>

#include "ekfslam/core/numerical_jacobian.hpp"
#include "ekfslam/core/so3.hpp"
#include "ekfslam/models/relative_point_3d.hpp"
#include "ekfslam/models/swing_rate.hpp"

namespace ekfslam::models {
namespace {

using namespace swing_state;

constexpr double kPi = std::numbers::pi;
constexpr int kTrials = 500;
constexpr double kJacobianTolerance = 1e-7;

Eigen::Vector3d camera_position(const SwingState& x) { return x.segment<3>(kCameraPosition); }
Eigen::Vector3d camera_rotation(const SwingState& x) { return x.segment<3>(kCameraRotation); }
Eigen::Vector3d centre(const SwingState& x) { return x.segment<3>(kRotationCentre); }

// A shovel-like random state: centre a few metres away, camera 2-6 m from it, any
// camera orientation, an axis away from the azimuth singularity, rate up to 1 rad/s.
SwingState random_state(std::mt19937& rng) {
  std::uniform_real_distribution<double> coordinate(-5.0, 5.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> rotation_angle(0.0, kPi - 0.3);
  std::uniform_real_distribution<double> inclination(0.2, kPi - 0.2);
  std::uniform_real_distribution<double> azimuth(-kPi, kPi);
  std::uniform_real_distribution<double> rate(-1.0, 1.0);
  SwingState x;
  x.segment<3>(kRotationCentre) =
      Eigen::Vector3d(coordinate(rng), coordinate(rng), coordinate(rng));
  x.segment<3>(kCameraPosition) =
      centre(x) + Eigen::Vector3d(coordinate(rng), coordinate(rng), coordinate(rng));
  x.segment<3>(kCameraRotation) =
      rotation_angle(rng) * Eigen::Vector3d(normal(rng), normal(rng), normal(rng)).normalized();
  x(kAxisInclination) = inclination(rng);
  x(kAxisAzimuth) = azimuth(rng);
  x(kSwingRate) = rate(rng);
  return x;
}

TEST(SwingRate, AxisDirectionConventionAndRoundTrip) {
  EXPECT_LT((swing_axis_direction(0.0, 1.234) - Eigen::Vector3d::UnitZ()).norm(), 1e-15);
  EXPECT_LT((swing_axis_direction(kPi / 2, 0.0) - Eigen::Vector3d::UnitX()).norm(), 1e-15);
  EXPECT_LT((swing_axis_direction(kPi / 2, kPi / 2) - Eigen::Vector3d::UnitY()).norm(), 1e-15);
  std::mt19937 rng(40);
  std::uniform_real_distribution<double> inclination(1e-3, kPi - 1e-3);
  std::uniform_real_distribution<double> azimuth(-kPi + 1e-9, kPi);
  for (int trial = 0; trial < kTrials; ++trial) {
    const double inc = inclination(rng);
    const double az = azimuth(rng);
    Eigen::Matrix<double, 3, 2> J;
    const Eigen::Vector3d a = swing_axis_direction(inc, az, &J);
    EXPECT_NEAR(a.norm(), 1.0, 1e-15);
    const Eigen::Vector2d angles = swing_axis_angles(3.7 * a);  // scale does not matter
    EXPECT_NEAR(angles(0), inc, 1e-12);
    EXPECT_NEAR(angles(1), az, 1e-12);
    const auto direction = [](const Eigen::VectorXd& ia) -> Eigen::VectorXd {
      return swing_axis_direction(ia(0), ia(1));
    };
    EXPECT_LT(jacobian_error(J, numerical_jacobian(direction, Eigen::Vector2d(inc, az))),
              kJacobianTolerance);
  }
  // The rendered sample's axis (axis.txt): inclination ~117 degrees, azimuth ~ -89.5.
  const Eigen::Vector2d sample =
      swing_axis_angles(Eigen::Vector3d(0.007482161, -0.891554566, -0.452851492));
  EXPECT_NEAR(sample(0), std::acos(-0.452851492), 1e-9);
  EXPECT_NEAR(sample(1), std::atan2(-0.891554566, 0.007482161), 1e-12);
  EXPECT_THROW(swing_axis_angles(Eigen::Vector3d::Zero()), std::invalid_argument);
}

TEST(SwingRate, QuarterTurnAboutVerticalAxis) {
  SwingState x = SwingState::Zero();
  x.segment<3>(kCameraPosition) = Eigen::Vector3d(1.0, 0.0, 0.5);
  x(kAxisInclination) = 0.0;  // axis +z through the origin
  x(kSwingRate) = kPi / 4;    // rad/s, so 2 s make a quarter turn
  const SwingState next = swing_rate_predict(x, 2.0);
  EXPECT_LT((camera_position(next) - Eigen::Vector3d(0.0, 1.0, 0.5)).norm(), 1e-15);
  EXPECT_LT((camera_rotation(next) - Eigen::Vector3d(0.0, 0.0, kPi / 2)).norm(), 1e-15);
  EXPECT_EQ(next.tail<6>(), x.tail<6>());
}

TEST(SwingRate, FullTurnReturnsToTheStartInOneOrManySteps) {
  std::mt19937 rng(41);
  for (int trial = 0; trial < 100; ++trial) {
    SwingState x = random_state(rng);
    if (std::abs(x(kSwingRate)) < 0.1) x(kSwingRate) = 0.5;
    const double period = 2.0 * kPi / std::abs(x(kSwingRate));
    const SwingState one_step = swing_rate_predict(x, period);
    SwingState stepped = x;
    const int steps = 73;
    for (int k = 0; k < steps; ++k) stepped = swing_rate_predict(stepped, period / steps);
    for (const SwingState& after : {one_step, stepped}) {
      EXPECT_LT((camera_position(after) - camera_position(x)).norm(), 1e-12) << "trial " << trial;
      EXPECT_LT((so3::exp(camera_rotation(after)) - so3::exp(camera_rotation(x))).norm(), 1e-12);
      EXPECT_EQ(after.tail<6>(), x.tail<6>());
    }
  }
}

TEST(SwingRate, RigidMotionAboutTheAxis) {
  std::mt19937 rng(42);
  std::uniform_real_distribution<double> duration(0.0, 5.0);
  for (int trial = 0; trial < kTrials; ++trial) {
    const SwingState x = random_state(rng);
    const double dt = duration(rng);
    const SwingState next = swing_rate_predict(x, dt);
    const Eigen::Vector3d axis = swing_axis_direction(x(kAxisInclination), x(kAxisAzimuth));
    const Eigen::Vector3d arm = camera_position(x) - centre(x);
    const Eigen::Vector3d new_arm = camera_position(next) - centre(x);
    // Distance to the centre, height along the axis and hence distance to the axis kept.
    EXPECT_NEAR(new_arm.norm(), arm.norm(), 1e-12);
    EXPECT_NEAR(new_arm.dot(axis), arm.dot(axis), 1e-12);
    // The swept angle about the axis is omega dt.
    const Eigen::Vector3d before = arm - arm.dot(axis) * axis;
    const Eigen::Vector3d after = new_arm - new_arm.dot(axis) * axis;
    const double swept = std::atan2(axis.dot(before.cross(after)), before.dot(after));
    EXPECT_NEAR(std::remainder(swept - x(kSwingRate) * dt, 2.0 * kPi), 0.0, 1e-11);
    // The camera turns with the house: anything fixed to the house (the centre and
    // a point up the axis) looks the same from the camera before and after.
    for (const Eigen::Vector3d& fixed :
         {Eigen::Vector3d(centre(x)), Eigen::Vector3d(centre(x) + 2.0 * axis)}) {
      const Eigen::Vector3d seen_before =
          relative_point_observe(camera_position(x), camera_rotation(x), fixed);
      const Eigen::Vector3d seen_after =
          relative_point_observe(camera_position(next), camera_rotation(next), fixed);
      EXPECT_LT((seen_after - seen_before).norm(), 1e-12) << "trial " << trial;
    }
    EXPECT_LE(camera_rotation(next).norm(), kPi + 1e-12);
  }
}

TEST(SwingRate, ZeroRateOrZeroDurationLeavesTheStateUnchanged) {
  std::mt19937 rng(43);
  for (int trial = 0; trial < 50; ++trial) {
    SwingState x = random_state(rng);
    SwingMatrix J;
    const SwingState after_zero_dt = swing_rate_predict(x, 0.0, &J);
    EXPECT_LT((after_zero_dt - x).norm(), 1e-15);
    EXPECT_LT((J - SwingMatrix::Identity()).norm(), 1e-15);
    x(kSwingRate) = 0.0;
    EXPECT_LT((swing_rate_predict(x, 3.0) - x).norm(), 1e-15);
    EXPECT_EQ(swing_rate_process_noise(x, 0.0, {1.0, 1.0, 1.0, 1.0, 1.0}), SwingMatrix::Zero());
  }
}

// Constant rate: predicting dt1 then dt2 is predicting dt1 + dt2.
TEST(SwingRate, ComposesOverTime) {
  std::mt19937 rng(44);
  std::uniform_real_distribution<double> duration(0.0, 2.0);
  for (int trial = 0; trial < kTrials; ++trial) {
    const SwingState x = random_state(rng);
    const double dt1 = duration(rng);
    const double dt2 = duration(rng);
    const SwingState two = swing_rate_predict(swing_rate_predict(x, dt1), dt2);
    const SwingState one = swing_rate_predict(x, dt1 + dt2);
    EXPECT_LT((camera_position(two) - camera_position(one)).norm(), 1e-12);
    EXPECT_LT((so3::exp(camera_rotation(two)) - so3::exp(camera_rotation(one))).norm(), 1e-12);
  }
}

TEST(SwingRate, JacobianMatchesNumerical) {
  std::mt19937 rng(45);
  std::uniform_real_distribution<double> duration(0.01, 0.5);
  int tested = 0;
  while (tested < kTrials) {
    SwingState x = random_state(rng);
    const double dt = duration(rng);
    if (tested % 25 == 0) x(kSwingRate) = 0.0;  // the derivative at rest is not trivial
    const SwingState next = swing_rate_predict(x, dt);
    // Keep the predicted rotation vector off the branch cut at pi so that the central
    // difference does not straddle it.
    if (camera_rotation(next).norm() > kPi - 0.05) continue;
    SwingMatrix J;
    swing_rate_predict(x, dt, &J);
    const auto f = [&](const Eigen::VectorXd& state) -> Eigen::VectorXd {
      return swing_rate_predict(SwingState(state), dt);
    };
    EXPECT_LT(jacobian_error(J, numerical_jacobian(f, x)), kJacobianTolerance)
        << "trial " << tested;
    ++tested;
  }
}

TEST(SwingRate, ProcessNoiseHasTheIntegratedRandomWalkForm) {
  // Axis +z through the origin, camera 3 m out on +x looking along its own axes,
  // at rest: the swing angle noise moves the camera along +y and turns it about z.
  SwingState x = SwingState::Zero();
  x.segment<3>(kCameraPosition) = Eigen::Vector3d(3.0, 0.0, 0.0);
  x(kAxisInclination) = 0.0;
  const double radius = 3.0;
  const double dt = 0.05;
  const double q = 0.2;
  SwingProcessNoise noise;
  noise.swing_rate_psd = q;
  const SwingMatrix Q = swing_rate_process_noise(x, dt, noise);
  const double angle_variance = q * dt * dt * dt / 3.0;
  const double cross = q * dt * dt / 2.0;
  SwingMatrix expected = SwingMatrix::Zero();
  const Eigen::Index y = kCameraPosition + 1;
  const Eigen::Index rz = kCameraRotation + 2;
  expected(y, y) = radius * radius * angle_variance;
  expected(y, rz) = expected(rz, y) = radius * angle_variance;
  expected(rz, rz) = angle_variance;
  expected(y, kSwingRate) = expected(kSwingRate, y) = radius * cross;
  expected(rz, kSwingRate) = expected(kSwingRate, rz) = cross;
  expected(kSwingRate, kSwingRate) = q * dt;
  EXPECT_LT((Q - expected).norm(), 1e-16);

  // The random walks land on their own blocks; camera rotation noise through J_l^-1,
  // which is the identity at r' = 0.
  SwingProcessNoise walks{0.0, 0.3, 0.4, 0.5, 0.6};
  x(kSwingRate) = 0.0;
  const SwingMatrix W = swing_rate_process_noise(x, dt, walks);
  SwingMatrix expected_walks = SwingMatrix::Zero();
  expected_walks.diagonal().segment<3>(kCameraPosition).setConstant(0.5 * dt);
  expected_walks.diagonal().segment<3>(kCameraRotation).setConstant(0.6 * dt);
  expected_walks.diagonal().segment<3>(kRotationCentre).setConstant(0.3 * dt);
  expected_walks.diagonal().segment<2>(kAxisInclination).setConstant(0.4 * dt);
  EXPECT_LT((W - expected_walks).norm(), 1e-16);
}

TEST(SwingRate, ProcessNoiseMatchesTheJacobianOfTheSweptAngle) {
  // In general Q's angle part is (df/d alpha) var(alpha) (df/d alpha)^T with
  // df/d alpha = (df/d omega) / dt for the prediction's own Jacobian.
  std::mt19937 rng(46);
  std::uniform_real_distribution<double> duration(0.01, 0.5);
  for (int trial = 0; trial < kTrials; ++trial) {
    const SwingState x = random_state(rng);
    const double dt = duration(rng);
    SwingProcessNoise noise;
    noise.swing_rate_psd = 0.7;
    const SwingMatrix Q = swing_rate_process_noise(x, dt, noise);
    SwingMatrix J;
    swing_rate_predict(x, dt, &J);
    Eigen::Matrix<double, 12, 2> G = Eigen::Matrix<double, 12, 2>::Zero();
    G.col(0) = J.col(kSwingRate) / dt;
    G.col(0)(kSwingRate) = 0.0;  // omega itself does not move with the swept angle
    G(kSwingRate, 1) = 1.0;
    Eigen::Matrix2d covariance;
    covariance << dt * dt * dt / 3.0, dt * dt / 2.0, dt * dt / 2.0, dt;
    const SwingMatrix expected = G * (0.7 * covariance) * G.transpose();
    EXPECT_LT((Q - expected).norm(), 1e-14 * (1.0 + Q.norm())) << "trial " << trial;
    EXPECT_LT((Q - Q.transpose()).norm(), 1e-15);
    EXPECT_GE(Eigen::SelfAdjointEigenSolver<SwingMatrix>(Q).eigenvalues().minCoeff(), -1e-15);
  }
}

TEST(SwingRate, RejectsBadInput) {
  SwingState x = SwingState::Zero();
  EXPECT_THROW(swing_rate_predict(x, -1.0), std::invalid_argument);
  EXPECT_THROW(swing_rate_predict(x, std::numeric_limits<double>::infinity()),
               std::invalid_argument);
  x(kSwingRate) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(swing_rate_predict(x, 0.1), std::invalid_argument);
  x(kSwingRate) = 0.0;
  SwingProcessNoise negative;
  negative.axis_angle_psd = -1.0;
  EXPECT_THROW(swing_rate_process_noise(x, 0.1, negative), std::invalid_argument);
}

}  // namespace
}  // namespace ekfslam::models
