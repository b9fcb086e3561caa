#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <stdexcept>
#include <vector>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/core/numerical_jacobian.hpp"
#include "ekfslam/models/unicycle.hpp"

namespace ekfslam::models {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr int kTrials = 500;
constexpr double kJacobianTolerance = 1e-7;

Eigen::VectorXd pose_difference(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  return Eigen::Vector3d(a(0) - b(0), a(1) - b(1), wrap_angle(a(2) - b(2)));
}

// The textbook closed form, valid away from omega = 0.
Eigen::Vector3d textbook_arc(const Eigen::Vector3d& pose, double v, double omega, double dt) {
  const double theta = pose(2);
  const double radius = v / omega;
  return Eigen::Vector3d(pose(0) + radius * (std::sin(theta + omega * dt) - std::sin(theta)),
                         pose(1) + radius * (std::cos(theta) - std::cos(theta + omega * dt)),
                         wrap_angle(theta + omega * dt));
}

// Turn rates that probe the straight-line limit and the series switch at |omega dt| = 0.5.
std::vector<double> special_turn_angles() {
  return {0.0,          1e-300, -1e-300,      1e-15,         -1e-12,        1e-8, -1e-6, 1e-4, 0.01,
          0.4999999999, 0.5,    0.5000000001, -0.4999999999, -0.5000000001, 1.0,  3.0,   -6.0};
}

TEST(Unicycle, StraightLineWhenNotTurning) {
  const Eigen::Vector3d pose(1.0, -2.0, 0.3);
  const Eigen::Vector3d next = unicycle_predict(pose, Eigen::Vector2d(1.5, 0.0), 2.0);
  EXPECT_NEAR(next(0), 1.0 + 3.0 * std::cos(0.3), 1e-15);
  EXPECT_NEAR(next(1), -2.0 + 3.0 * std::sin(0.3), 1e-15);
  EXPECT_EQ(next(2), 0.3);
  // Reversing drives backwards along the same line.
  const Eigen::Vector3d back = unicycle_predict(pose, Eigen::Vector2d(-1.5, 0.0), 2.0);
  EXPECT_NEAR(back(0), 1.0 - 3.0 * std::cos(0.3), 1e-15);
  EXPECT_NEAR(back(1), -2.0 - 3.0 * std::sin(0.3), 1e-15);
}

TEST(Unicycle, ArcGeometry) {
  // Half a circle of radius v/omega = 2 turning left from the origin facing +x:
  // ends at (0, 4) facing -x.
  const Eigen::Vector3d half =
      unicycle_predict(Eigen::Vector3d::Zero(), Eigen::Vector2d(1.0, 0.5), 2.0 * kPi);
  EXPECT_NEAR(half(0), 0.0, 1e-14);
  EXPECT_NEAR(half(1), 4.0, 1e-14);
  EXPECT_NEAR(std::abs(half(2)), kPi, 1e-14);
  // A full circle returns to the start.
  const Eigen::Vector3d start(3.0, 4.0, -1.0);
  const Eigen::Vector3d full = unicycle_predict(start, Eigen::Vector2d(2.0, -0.25), 8.0 * kPi);
  EXPECT_LT(pose_difference(full, start).norm(), 1e-13);
  // Turning on the spot: position fixed, heading wrapped.
  const Eigen::Vector3d spin = unicycle_predict(start, Eigen::Vector2d(0.0, 2.0), 2.0);
  EXPECT_EQ(spin.head<2>(), start.head<2>());
  EXPECT_NEAR(spin(2), wrap_angle(-1.0 + 4.0), 1e-15);
  EXPECT_GT(spin(2), -kPi);
  EXPECT_LE(spin(2), kPi);
}

TEST(Unicycle, MatchesTextbookFormAwayFromZeroTurnRate) {
  std::mt19937 rng(21);
  std::uniform_real_distribution<double> position(-20.0, 20.0);
  std::uniform_real_distribution<double> angle(-kPi, kPi);
  std::uniform_real_distribution<double> speed(-3.0, 3.0);
  std::uniform_real_distribution<double> rate(0.2, 3.0);
  std::uniform_real_distribution<double> duration(0.01, 2.0);
  for (int trial = 0; trial < kTrials; ++trial) {
    const Eigen::Vector3d pose(position(rng), position(rng), angle(rng));
    const double v = speed(rng);
    const double omega = (trial % 2 ? 1.0 : -1.0) * rate(rng);
    const double dt = duration(rng);
    EXPECT_LT(pose_difference(unicycle_predict(pose, Eigen::Vector2d(v, omega), dt),
                              textbook_arc(pose, v, omega, dt))
                  .norm(),
              1e-12)
        << "trial " << trial;
  }
}

// Exact integration: driving dt1 then dt2 with the same control is driving dt1 + dt2.
TEST(Unicycle, ComposesExactlyOverTime) {
  std::mt19937 rng(22);
  std::uniform_real_distribution<double> angle(-kPi, kPi);
  std::uniform_real_distribution<double> speed(-3.0, 3.0);
  std::uniform_real_distribution<double> rate(-3.0, 3.0);
  std::uniform_real_distribution<double> duration(0.0, 1.0);
  for (int trial = 0; trial < kTrials; ++trial) {
    const Eigen::Vector3d pose(0.0, 0.0, angle(rng));
    const Eigen::Vector2d control(speed(rng), trial % 5 == 0 ? 1e-9 * rate(rng) : rate(rng));
    const double dt1 = duration(rng);
    const double dt2 = duration(rng);
    const Eigen::Vector3d two_steps =
        unicycle_predict(unicycle_predict(pose, control, dt1), control, dt2);
    const Eigen::Vector3d one_step = unicycle_predict(pose, control, dt1 + dt2);
    EXPECT_LT(pose_difference(two_steps, one_step).norm(), 1e-13) << "trial " << trial;
  }
}

TEST(Unicycle, ContinuousAcrossZeroTurnRateAndTheSeriesSwitch) {
  const Eigen::Vector3d pose(0.5, 0.25, 2.0);
  const double v = 1.7;
  const double dt = 1.0;
  // Across omega = 0 the model is smooth: f(omega) = f(0) + J_omega(0) omega + O(omega^2).
  Eigen::Matrix<double, 3, 2> J_control_at_zero;
  const Eigen::Vector3d at_zero =
      unicycle_predict(pose, Eigen::Vector2d(v, 0.0), dt, nullptr, &J_control_at_zero);
  for (double omega : {1e-12, -1e-12, 1e-9, -1e-9, 1e-6, -1e-6}) {
    const Eigen::Vector3d near_zero = unicycle_predict(pose, Eigen::Vector2d(v, omega), dt);
    const Eigen::Vector3d linearized = at_zero + J_control_at_zero.col(1) * omega;
    EXPECT_LT(pose_difference(near_zero, linearized).norm(), 1e-15 + v * omega * omega) << omega;
  }
  // At the switch |omega dt| = 0.5 the series and closed forms agree: no jump in the
  // pose or in either Jacobian.
  for (double side : {1.0, -1.0}) {
    Eigen::Matrix3d J_pose_below, J_pose_above;
    Eigen::Matrix<double, 3, 2> J_control_below, J_control_above;
    const double below = side * std::nextafter(0.5, 0.0);
    const double above = side * 0.5;
    const Eigen::Vector3d f_below =
        unicycle_predict(pose, Eigen::Vector2d(v, below), dt, &J_pose_below, &J_control_below);
    const Eigen::Vector3d f_above =
        unicycle_predict(pose, Eigen::Vector2d(v, above), dt, &J_pose_above, &J_control_above);
    EXPECT_LT(pose_difference(f_below, f_above).norm(), 1e-15);
    EXPECT_LT((J_pose_below - J_pose_above).norm(), 1e-15);
    EXPECT_LT((J_control_below - J_control_above).norm(), 1e-15);
  }
}

TEST(Unicycle, JacobiansMatchNumerical) {
  std::mt19937 rng(23);
  std::uniform_real_distribution<double> position(-20.0, 20.0);
  std::uniform_real_distribution<double> angle(-kPi, kPi);
  std::uniform_real_distribution<double> speed(-3.0, 3.0);
  std::uniform_real_distribution<double> duration(0.001, 2.0);
  const std::vector<double> turn_angles = special_turn_angles();
  std::uniform_real_distribution<double> rate(-4.0, 4.0);
  for (int trial = 0; trial < kTrials; ++trial) {
    const Eigen::Vector3d pose(position(rng), position(rng), angle(rng));
    const double dt = duration(rng);
    // Every third trial at a special turn angle omega dt, the rest random.
    const double omega =
        trial % 3 == 0 ? turn_angles[static_cast<std::size_t>(trial / 3) % turn_angles.size()] / dt
                       : rate(rng);
    const Eigen::Vector2d control(speed(rng), omega);
    Eigen::Matrix3d J_pose;
    Eigen::Matrix<double, 3, 2> J_control;
    unicycle_predict(pose, control, dt, &J_pose, &J_control);
    const auto of_pose = [&](const Eigen::VectorXd& x) -> Eigen::VectorXd {
      return unicycle_predict(x, control, dt);
    };
    const auto of_control = [&](const Eigen::VectorXd& u) -> Eigen::VectorXd {
      return unicycle_predict(pose, u, dt);
    };
    EXPECT_LT(jacobian_error(J_pose, numerical_jacobian(of_pose, pose, pose_difference)),
              kJacobianTolerance)
        << "trial " << trial << " omega " << omega;
    EXPECT_LT(jacobian_error(J_control, numerical_jacobian(of_control, control, pose_difference)),
              kJacobianTolerance)
        << "trial " << trial << " omega " << omega;
  }
}

TEST(Unicycle, ZeroDurationChangesNothingButTheWrap) {
  Eigen::Matrix3d J_pose;
  Eigen::Matrix<double, 3, 2> J_control;
  const Eigen::Vector3d pose(1.0, 2.0, 3.0);
  const Eigen::Vector3d next =
      unicycle_predict(pose, Eigen::Vector2d(5.0, 1.0), 0.0, &J_pose, &J_control);
  EXPECT_EQ(next, pose);
  EXPECT_EQ(J_pose, Eigen::Matrix3d::Identity());
  EXPECT_EQ(J_control, (Eigen::Matrix<double, 3, 2>::Zero()));
  EXPECT_NEAR(unicycle_predict(Eigen::Vector3d(0, 0, 3.0 * kPi), Eigen::Vector2d::Zero(), 0.0)(2),
              kPi, 1e-15);
}

TEST(Unicycle, RejectsBadInput) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  EXPECT_THROW(unicycle_predict(Eigen::Vector3d::Zero(), Eigen::Vector2d(1, 0), -0.1),
               std::invalid_argument);
  EXPECT_THROW(unicycle_predict(Eigen::Vector3d::Zero(), Eigen::Vector2d(1, 0), nan),
               std::invalid_argument);
  EXPECT_THROW(unicycle_predict(Eigen::Vector3d::Zero(), Eigen::Vector2d(1, 0), inf),
               std::invalid_argument);
  EXPECT_THROW(unicycle_predict(Eigen::Vector3d(0, nan, 0), Eigen::Vector2d(1, 0), 0.1),
               std::invalid_argument);
  EXPECT_THROW(unicycle_predict(Eigen::Vector3d::Zero(), Eigen::Vector2d(inf, 0), 0.1),
               std::invalid_argument);
}

}  // namespace
}  // namespace ekfslam::models
