#include "ekfslam/models/ackermann_car.hpp"

#include <gtest/gtest.h>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <random>
#include <stdexcept>
#include <vector>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/core/numerical_jacobian.hpp"

namespace ekfslam::models {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr int kTrials = 2000;
// Central differences with step 1e-6 on positions up to 50 m: rounding ~1e-16 * 50 / 1e-6
// = 5e-9 and truncation ~1e-12 |f'''|; measured worst case over the trials 3.4e-9.
constexpr double kJacobianTolerance = 5e-8;

const AckermannCarGeometry kCar{};  // Victoria Park

Eigen::VectorXd pose_difference(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  return Eigen::Vector3d(a(0) - b(0), a(1) - b(1), wrap_angle(a(2) - b(2)));
}

Eigen::Vector2d rotate(double angle, const Eigen::Vector2d& v) {
  return Eigen::Vector2d(std::cos(angle) * v.x() - std::sin(angle) * v.y(),
                         std::sin(angle) * v.x() + std::cos(angle) * v.y());
}

TEST(AckermannCar, VictoriaParkGeometry) {
  EXPECT_EQ(kCar.wheelbase, 2.83);
  EXPECT_EQ(kCar.encoder_lateral_offset, 0.76);
  EXPECT_EQ(kCar.laser_ahead_of_front_axle, 0.95);
  EXPECT_EQ(kCar.laser_left_offset, 0.5);
  EXPECT_NEAR(kCar.laser_forward_offset(), 3.78, 1e-15);
  // The rear axle centre is 3.78 m behind and 0.5 m right of the laser.
  const Eigen::Vector2d axle = ackermann_rear_axle_position(Eigen::Vector3d(10.0, 20.0, kPi / 2.0), kCar);
  EXPECT_NEAR(axle.x(), 10.0 + 0.5, 1e-14);
  EXPECT_NEAR(axle.y(), 20.0 - 3.78, 1e-14);
}

TEST(AckermannCar, AxleSpeedFromTheLeftRearEncoder) {
  EXPECT_EQ(ackermann_axle_speed(3.0, 0.0, kCar), 3.0);
  // Turning left the left wheel is on the inside: slower than the axle centre.
  const double left = ackermann_axle_speed(3.0, 0.3, kCar);
  EXPECT_NEAR(left, 3.0 / (1.0 - std::tan(0.3) * 0.76 / 2.83), 1e-15);
  EXPECT_GT(left, 3.0);
  EXPECT_LT(ackermann_axle_speed(3.0, -0.3, kCar), 3.0);
  // Derivatives against central differences.
  std::mt19937 rng(31);
  std::uniform_real_distribution<double> speed(-2.0, 8.0);
  std::uniform_real_distribution<double> steer(-1.1, 1.1);
  for (int trial = 0; trial < kTrials; ++trial) {
    const double v = speed(rng);
    const double s = steer(rng);
    double d_speed = 0.0, d_steer = 0.0;
    ackermann_axle_speed(v, s, kCar, &d_speed, &d_steer);
    const Eigen::Vector2d u(v, s);
    const auto f = [&](const Eigen::VectorXd& x) -> Eigen::VectorXd {
      return Eigen::Matrix<double, 1, 1>(ackermann_axle_speed(x(0), x(1), kCar));
    };
    const Eigen::MatrixXd numerical = numerical_jacobian(f, u);
    EXPECT_LT(jacobian_error(Eigen::RowVector2d(d_speed, d_steer), numerical), kJacobianTolerance)
        << "trial " << trial;
  }
}

TEST(AckermannCar, StraightLineAtZeroSteering) {
  const Eigen::Vector3d pose(1.0, -2.0, 0.3);
  Eigen::Matrix3d J_pose;
  Eigen::Matrix<double, 3, 2> J_control;
  const Eigen::Vector3d next = ackermann_predict(pose, Eigen::Vector2d(4.0, 0.0), 0.5, kCar, &J_pose, &J_control);
  // The laser's lever arm does nothing without yaw rate; the encoder speed is the car's.
  EXPECT_NEAR(next(0), 1.0 + 2.0 * std::cos(0.3), 1e-15);
  EXPECT_NEAR(next(1), -2.0 + 2.0 * std::sin(0.3), 1e-15);
  EXPECT_EQ(next(2), 0.3);
  // Steering at zero speed turns nothing.
  const Eigen::Vector3d parked = ackermann_predict(pose, Eigen::Vector2d(0.0, 0.5), 0.5, kCar);
  EXPECT_EQ(parked, pose);
  // Reversing drives back along the line.
  const Eigen::Vector3d back = ackermann_predict(pose, Eigen::Vector2d(-4.0, 0.0), 0.5, kCar);
  EXPECT_NEAR(back(0), 1.0 - 2.0 * std::cos(0.3), 1e-15);
  EXPECT_NEAR(back(1), -2.0 - 2.0 * std::sin(0.3), 1e-15);
  // d heading / d steer at zero steering: dt v / L.
  EXPECT_NEAR(J_control(2, 1), 0.5 * 4.0 / 2.83, 1e-15);
}

// Constant steering: the car turns about the centre of rotation C, at distance
// R = L / tan(steer) to the left of the rear axle centre. Each Euler step moves the
// laser exactly perpendicular to C -> laser, at speed |w| |C -> laser|, and the
// encoder wheel (R - H from C) runs at the encoder speed.
TEST(AckermannCar, CircleAboutTheCentreOfRotation) {
  std::mt19937 rng(32);
  std::uniform_real_distribution<double> position(-50.0, 50.0);
  std::uniform_real_distribution<double> angle(-kPi, kPi);
  std::uniform_real_distribution<double> speed(0.5, 8.0);
  std::uniform_real_distribution<double> steer(0.05, 0.6);
  for (int trial = 0; trial < 200; ++trial) {
    const Eigen::Vector3d pose(position(rng), position(rng), angle(rng));
    const double steering = (trial % 2 ? 1.0 : -1.0) * steer(rng);
    const double v_e = speed(rng);
    const double dt = 0.025;
    const Eigen::Vector3d next = ackermann_predict(pose, Eigen::Vector2d(v_e, steering), dt, kCar);
    const double R = kCar.wheelbase / std::tan(steering);  // signed: negative = right turn
    const Eigen::Vector2d axle = ackermann_rear_axle_position(pose, kCar);
    const Eigen::Vector2d centre = axle + rotate(pose(2), Eigen::Vector2d(0.0, R));
    const Eigen::Vector2d lever = pose.head<2>() - centre;
    const Eigen::Vector2d step = next.head<2>() - pose.head<2>();
    const double yaw_rate = wrap_angle(next(2) - pose(2)) / dt;
    EXPECT_NEAR(step.dot(lever), 0.0, 1e-12 * lever.norm()) << trial;
    EXPECT_NEAR(step.norm() / dt, std::abs(yaw_rate) * lever.norm(), 1e-10) << trial;
    // Turning towards the centre: the step is the lever rotated by +90 degrees times w.
    EXPECT_LT((step / dt - yaw_rate * Eigen::Vector2d(-lever.y(), lever.x())).norm(), 1e-10) << trial;
    // The encoder wheel, H left of the axle centre, is R - H from the centre.
    EXPECT_NEAR(std::abs(yaw_rate) * std::abs(R - kCar.encoder_lateral_offset), v_e, 1e-10) << trial;
    EXPECT_NEAR(lever.norm(),
                std::hypot(kCar.laser_forward_offset(), R - kCar.laser_left_offset), 1e-9);
  }
  // Many small steps round one full turn come back to the start; the laser stays on its
  // circle (Euler drifts outwards by O(dt)).
  const double steering = 0.2;
  const double v_e = 3.0;
  const double R = kCar.wheelbase / std::tan(steering);
  const double yaw_rate = ackermann_axle_speed(v_e, steering, kCar) / R;
  const int steps = 100000;
  const double dt = 2.0 * kPi / yaw_rate / steps;
  Eigen::Vector3d pose(0.0, 0.0, 0.0);
  const Eigen::Vector2d centre = ackermann_rear_axle_position(pose, kCar) + Eigen::Vector2d(0.0, R);
  const double radius = std::hypot(kCar.laser_forward_offset(), R - kCar.laser_left_offset);
  double worst = 0.0;
  for (int k = 0; k < steps; ++k) {
    pose = ackermann_predict(pose, Eigen::Vector2d(v_e, steering), dt, kCar);
    worst = std::max(worst, std::abs((pose.head<2>() - centre).norm() - radius));
  }
  EXPECT_LT(pose.head<2>().norm(), 1e-2);
  EXPECT_NEAR(wrap_angle(pose(2)), 0.0, 1e-9);
  EXPECT_LT(worst, 1e-2);
}

TEST(AckermannCar, JacobiansMatchNumerical) {
  std::mt19937 rng(33);
  std::uniform_real_distribution<double> position(-50.0, 50.0);
  std::uniform_real_distribution<double> angle(-kPi, kPi);
  std::uniform_real_distribution<double> speed(-2.0, 8.0);
  std::uniform_real_distribution<double> steer(-0.7, 0.7);
  std::uniform_real_distribution<double> duration(0.0, 0.5);
  const std::vector<double> special_steering = {0.0, 1e-12, -1e-9, 1e-6, 0.59, -0.59, 1.1, -1.1};
  std::uniform_real_distribution<double> offset(-2.0, 5.0);
  double worst = 0.0;
  for (int trial = 0; trial < kTrials; ++trial) {
    const Eigen::Vector3d pose(position(rng), position(rng), angle(rng));
    const double steering = trial % 4 == 0
                                ? special_steering[static_cast<std::size_t>(trial / 4) % special_steering.size()]
                                : steer(rng);
    const Eigen::Vector2d control(speed(rng), steering);
    const double dt = trial % 50 == 0 ? 0.0 : duration(rng);
    // Every fifth trial another car, to exercise every geometry term.
    AckermannCarGeometry car = kCar;
    if (trial % 5 == 1) car = {2.0 + offset(rng) / 2.0, offset(rng) / 20.0, offset(rng), offset(rng)};
    Eigen::Matrix3d J_pose;
    Eigen::Matrix<double, 3, 2> J_control;
    ackermann_predict(pose, control, dt, car, &J_pose, &J_control);
    const auto of_pose = [&](const Eigen::VectorXd& x) -> Eigen::VectorXd {
      return ackermann_predict(x, control, dt, car);
    };
    const auto of_control = [&](const Eigen::VectorXd& u) -> Eigen::VectorXd {
      return ackermann_predict(pose, u, dt, car);
    };
    const double pose_error = jacobian_error(J_pose, numerical_jacobian(of_pose, pose, pose_difference));
    const double control_error =
        jacobian_error(J_control, numerical_jacobian(of_control, control, pose_difference));
    worst = std::max({worst, pose_error, control_error});
    EXPECT_LT(pose_error, kJacobianTolerance) << "trial " << trial;
    EXPECT_LT(control_error, kJacobianTolerance) << "trial " << trial << " steer " << steering;
  }
  char text[32];
  std::snprintf(text, sizeof text, "%.3g", worst);
  RecordProperty("worst_jacobian_error", text);
}

TEST(AckermannCar, ZeroDurationChangesNothingButTheWrap) {
  Eigen::Matrix3d J_pose;
  Eigen::Matrix<double, 3, 2> J_control;
  const Eigen::Vector3d pose(1.0, 2.0, 3.0);
  EXPECT_EQ(ackermann_predict(pose, Eigen::Vector2d(5.0, 0.3), 0.0, kCar, &J_pose, &J_control), pose);
  EXPECT_EQ(J_pose, Eigen::Matrix3d::Identity());
  EXPECT_EQ(J_control, (Eigen::Matrix<double, 3, 2>::Zero()));
  EXPECT_NEAR(ackermann_predict(Eigen::Vector3d(0, 0, 3.0 * kPi), Eigen::Vector2d::Zero(), 0.0)(2), kPi, 1e-15);
}

TEST(AckermannCar, ControlNoiseIsTheLinearisedControlCovariance) {
  std::mt19937 rng(34);
  std::uniform_real_distribution<double> angle(-kPi, kPi);
  std::uniform_real_distribution<double> speed(0.0, 8.0);
  std::uniform_real_distribution<double> steer(-0.6, 0.6);
  for (int trial = 0; trial < 200; ++trial) {
    const Eigen::Vector3d pose(1.0, 2.0, angle(rng));
    const Eigen::Vector2d control(speed(rng), steer(rng));
    const double dt = 0.025;
    Eigen::Matrix2d covariance;
    covariance << 0.04, 0.001, 0.001, 0.0009;
    const Eigen::Matrix3d Q = ackermann_control_noise(pose, control, dt, covariance, kCar);
    const auto of_control = [&](const Eigen::VectorXd& u) -> Eigen::VectorXd {
      return ackermann_predict(pose, u, dt, kCar);
    };
    const Eigen::MatrixXd J = numerical_jacobian(of_control, control, pose_difference);
    const Eigen::Matrix3d expected = J * covariance * J.transpose();
    EXPECT_LT((Q - expected).cwiseAbs().maxCoeff(), 1e-10 * std::max(1.0, expected.norm())) << trial;
    EXPECT_EQ(Q, Q.transpose());
    EXPECT_GE(Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(Q).eigenvalues().minCoeff(), -1e-18);
    // The sigma overload is the diagonal covariance.
    const Eigen::Matrix3d diagonal = ackermann_control_noise(pose, control, dt, 0.2, 0.03, kCar);
    const Eigen::Matrix3d from_matrix = ackermann_control_noise(
        pose, control, dt, Eigen::Vector2d(0.04, 0.0009).asDiagonal().toDenseMatrix(), kCar);
    EXPECT_LT((diagonal - from_matrix).cwiseAbs().maxCoeff(), 1e-18);
  }
  // Straight ahead (phi = 0, steer = 0) the control Jacobian is plain: speed noise moves
  // the along-track position only; steering noise moves the heading (dt v / L), the
  // sideways position through the laser's lever arm (dt A v / L) and the along-track
  // position through the encoder-to-axle conversion less the lateral offset
  // (dt v (H - b) / L).
  const double v = 5.0, dt = 0.1, L = kCar.wheelbase;
  const Eigen::Matrix3d speed_only =
      ackermann_control_noise(Eigen::Vector3d::Zero(), Eigen::Vector2d(v, 0.0), dt, 0.2, 0.0, kCar);
  EXPECT_NEAR(speed_only(0, 0), dt * dt * 0.04, 1e-18);
  EXPECT_EQ(speed_only(1, 1), 0.0);
  EXPECT_EQ(speed_only(2, 2), 0.0);
  const Eigen::Matrix3d steer_only =
      ackermann_control_noise(Eigen::Vector3d::Zero(), Eigen::Vector2d(v, 0.0), dt, 0.0, 0.03, kCar);
  const Eigen::Vector3d column(dt * v * (kCar.encoder_lateral_offset - kCar.laser_left_offset) / L,
                               dt * kCar.laser_forward_offset() * v / L, dt * v / L);
  EXPECT_LT((steer_only - 0.03 * 0.03 * column * column.transpose()).cwiseAbs().maxCoeff(), 1e-18);
  // No time, no noise.
  EXPECT_EQ(ackermann_control_noise(Eigen::Vector3d::Zero(), Eigen::Vector2d(5.0, 0.2), 0.0, 0.2, 0.03, kCar),
            Eigen::Matrix3d::Zero());
}

TEST(AckermannCar, RejectsBadInput) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  const Eigen::Vector3d pose = Eigen::Vector3d::Zero();
  const Eigen::Vector2d control(1.0, 0.1);
  EXPECT_THROW(ackermann_predict(pose, control, -0.1), std::invalid_argument);
  EXPECT_THROW(ackermann_predict(pose, control, nan), std::invalid_argument);
  EXPECT_THROW(ackermann_predict(pose, control, inf), std::invalid_argument);
  EXPECT_THROW(ackermann_predict(Eigen::Vector3d(0, nan, 0), control, 0.1), std::invalid_argument);
  EXPECT_THROW(ackermann_predict(pose, Eigen::Vector2d(inf, 0.1), 0.1), std::invalid_argument);
  EXPECT_THROW(ackermann_predict(pose, Eigen::Vector2d(1.0, nan), 0.1), std::invalid_argument);
  EXPECT_THROW(ackermann_predict(pose, Eigen::Vector2d(1.0, kMaxAckermannSteering), 0.1), std::invalid_argument);
  EXPECT_THROW(ackermann_predict(pose, Eigen::Vector2d(1.0, -kPi / 2.0), 0.1), std::invalid_argument);
  EXPECT_NO_THROW(ackermann_predict(pose, Eigen::Vector2d(1.0, std::nextafter(kMaxAckermannSteering, 0.0)), 0.1));
  // A car whose encoder wheel sits beyond the centre of rotation at this steering.
  AckermannCarGeometry wide = kCar;
  wide.encoder_lateral_offset = 2.83;  // tan(0.9) H / L = 1.26 > 0.9
  EXPECT_THROW(ackermann_predict(pose, Eigen::Vector2d(1.0, 0.9), 0.1, wide), std::invalid_argument);
  EXPECT_NO_THROW(ackermann_predict(pose, Eigen::Vector2d(1.0, -0.9), 0.1, wide));
  AckermannCarGeometry no_wheelbase = kCar;
  no_wheelbase.wheelbase = 0.0;
  EXPECT_THROW(ackermann_predict(pose, control, 0.1, no_wheelbase), std::invalid_argument);
  EXPECT_THROW(ackermann_axle_speed(nan, 0.1), std::invalid_argument);
  Eigen::Matrix2d asymmetric;
  asymmetric << 0.04, 0.001, 0.0, 0.0009;
  EXPECT_THROW(ackermann_control_noise(pose, control, 0.1, asymmetric), std::invalid_argument);
  EXPECT_THROW(ackermann_control_noise(pose, control, 0.1, -0.1, 0.01), std::invalid_argument);
  EXPECT_THROW(ackermann_control_noise(pose, control, 0.1, 0.1, nan), std::invalid_argument);
}

}  // namespace
}  // namespace ekfslam::models
