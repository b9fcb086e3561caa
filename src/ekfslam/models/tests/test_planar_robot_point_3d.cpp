#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <stdexcept>

#include "ekfslam/core/numerical_jacobian.hpp"
#include "ekfslam/models/planar_robot_point_3d.hpp"

namespace ekfslam::models {
namespace {

TEST(PlanarRobotPoint3d, HandComputedCases) {
  // Robot at (1, 2) facing +y: a landmark 0.5 m further along +y is straight ahead.
  const Eigen::Vector3d pose(1.0, 2.0, std::numbers::pi / 2);
  Eigen::Vector3d z = planar_point_observe(pose, Eigen::Vector3d(1.0, 2.5, 0.3));
  EXPECT_NEAR(z(0), 0.5, 1e-15);
  EXPECT_NEAR(z(1), 0.0, 1e-15);
  EXPECT_EQ(z(2), 0.3);
  // A landmark at -x of the world is on the robot's left (+y of the robot).
  z = planar_point_observe(pose, Eigen::Vector3d(0.0, 2.0, 0.0));
  EXPECT_NEAR(z(0), 0.0, 1e-15);
  EXPECT_NEAR(z(1), 1.0, 1e-15);
  EXPECT_THROW(planar_point_observe(pose, Eigen::Vector3d(std::nan(""), 0, 0)),
               std::invalid_argument);
  EXPECT_THROW(planar_point_inverse(Eigen::Vector3d(0, std::numeric_limits<double>::infinity(), 0),
                                    Eigen::Vector3d::Zero()),
               std::invalid_argument);
}

TEST(PlanarRobotPoint3d, InverseUndoesObserveAndJacobiansMatchNumerical) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> coordinate(-3.0, 3.0);
  std::uniform_real_distribution<double> angle(-std::numbers::pi, std::numbers::pi);
  for (int trial = 0; trial < 200; ++trial) {
    const Eigen::Vector3d pose(coordinate(rng), coordinate(rng), angle(rng));
    const Eigen::Vector3d landmark(coordinate(rng), coordinate(rng), coordinate(rng));
    Eigen::Matrix3d J_pose, J_landmark;
    const Eigen::Vector3d z = planar_point_observe(pose, landmark, &J_pose, &J_landmark);
    Eigen::Matrix3d G_pose, G_z;
    const Eigen::Vector3d back = planar_point_inverse(pose, z, &G_pose, &G_z);
    EXPECT_LT((back - landmark).norm(), 1e-12);
    const auto observe_pose = [&](const Eigen::VectorXd& p) -> Eigen::VectorXd {
      return planar_point_observe(p, landmark);
    };
    const auto observe_landmark = [&](const Eigen::VectorXd& l) -> Eigen::VectorXd {
      return planar_point_observe(pose, l);
    };
    const auto inverse_pose = [&](const Eigen::VectorXd& p) -> Eigen::VectorXd {
      return planar_point_inverse(p, z);
    };
    const auto inverse_z = [&](const Eigen::VectorXd& m) -> Eigen::VectorXd {
      return planar_point_inverse(pose, m);
    };
    EXPECT_LT(jacobian_error(J_pose, numerical_jacobian(observe_pose, pose)), 1e-8);
    EXPECT_LT(jacobian_error(J_landmark, numerical_jacobian(observe_landmark, landmark)), 1e-8);
    EXPECT_LT(jacobian_error(G_pose, numerical_jacobian(inverse_pose, pose)), 1e-8);
    EXPECT_LT(jacobian_error(G_z, numerical_jacobian(inverse_z, z)), 1e-8);
    // The inverse's z-Jacobian is the inverse of the observation's landmark Jacobian.
    EXPECT_LT((G_z * J_landmark - Eigen::Matrix3d::Identity()).norm(), 1e-12);
  }
}

}  // namespace
}  // namespace ekfslam::models
