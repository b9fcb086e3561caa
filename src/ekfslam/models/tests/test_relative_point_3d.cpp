#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <stdexcept>

#include "ekfslam/core/numerical_jacobian.hpp"
#include "ekfslam/core/so3.hpp"
#include "ekfslam/models/relative_point_3d.hpp"

namespace ekfslam::models {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr int kTrials = 500;
constexpr double kJacobianTolerance = 1e-7;

struct RandomView {
  Eigen::Vector3d position;
  Eigen::Vector3d rotation;
  Eigen::Vector3d point;
};

RandomView random_view(std::mt19937& rng) {
  std::uniform_real_distribution<double> coordinate(-10.0, 10.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> angle(0.0, kPi);
  RandomView view;
  view.position = Eigen::Vector3d(coordinate(rng), coordinate(rng), coordinate(rng));
  const Eigen::Vector3d axis = Eigen::Vector3d(normal(rng), normal(rng), normal(rng)).normalized();
  // A few exactly zero and tiny rotations among the random ones.
  const double theta = rng() % 10 == 0 ? 1e-9 * angle(rng) : angle(rng);
  view.rotation = theta * axis;
  view.point = Eigen::Vector3d(coordinate(rng), coordinate(rng), coordinate(rng));
  return view;
}

TEST(RelativePoint3d, MatchesEquationFourAsAHomogeneousInverse) {
  std::mt19937 rng(31);
  for (int trial = 0; trial < kTrials; ++trial) {
    const RandomView view = random_view(rng);
    // Eq. (4): [z; 1] = [C_c o_c; 0 1]^-1 [o_l; 1].
    Eigen::Matrix4d camera_to_world = Eigen::Matrix4d::Identity();
    camera_to_world.topLeftCorner<3, 3>() =
        Eigen::AngleAxisd(view.rotation.norm(), view.rotation.norm() > 0
                                                    ? Eigen::Vector3d(view.rotation.normalized())
                                                    : Eigen::Vector3d::UnitX())
            .toRotationMatrix();
    camera_to_world.topRightCorner<3, 1>() = view.position;
    const Eigen::Vector4d expected = camera_to_world.inverse() * view.point.homogeneous();
    const Eigen::Vector3d z = relative_point_observe(view.position, view.rotation, view.point);
    EXPECT_LT((z - expected.head<3>()).norm(), 1e-12) << "trial " << trial;
  }
  // Camera at (1, 0, 0) turned a quarter about z: its x axis points along world +y, so
  // the world point (1, 2, 0) is 2 m along the camera's x axis.
  const Eigen::Vector3d z = relative_point_observe(
      Eigen::Vector3d(1, 0, 0), Eigen::Vector3d(0, 0, kPi / 2), Eigen::Vector3d(1, 2, 0));
  EXPECT_LT((z - Eigen::Vector3d(2, 0, 0)).norm(), 1e-15);
}

TEST(RelativePoint3d, ObserveJacobiansMatchNumerical) {
  std::mt19937 rng(32);
  for (int trial = 0; trial < kTrials; ++trial) {
    const RandomView view = random_view(rng);
    Eigen::Matrix3d J_position, J_rotation, J_point;
    relative_point_observe(view.position, view.rotation, view.point, &J_position, &J_rotation,
                           &J_point);
    const auto of_position = [&](const Eigen::VectorXd& t) -> Eigen::VectorXd {
      return relative_point_observe(t, view.rotation, view.point);
    };
    const auto of_rotation = [&](const Eigen::VectorXd& r) -> Eigen::VectorXd {
      return relative_point_observe(view.position, r, view.point);
    };
    const auto of_point = [&](const Eigen::VectorXd& p) -> Eigen::VectorXd {
      return relative_point_observe(view.position, view.rotation, p);
    };
    EXPECT_LT(jacobian_error(J_position, numerical_jacobian(of_position, view.position)),
              kJacobianTolerance);
    EXPECT_LT(jacobian_error(J_rotation, numerical_jacobian(of_rotation, view.rotation)),
              kJacobianTolerance)
        << "trial " << trial << " r = " << view.rotation.transpose();
    EXPECT_LT(jacobian_error(J_point, numerical_jacobian(of_point, view.point)),
              kJacobianTolerance);
  }
}

TEST(RelativePoint3d, InverseJacobiansMatchNumerical) {
  std::mt19937 rng(33);
  for (int trial = 0; trial < kTrials; ++trial) {
    const RandomView view = random_view(rng);
    const Eigen::Vector3d z = view.point;  // any vector serves as a measurement
    Eigen::Matrix3d J_position, J_rotation, J_z;
    relative_point_inverse(view.position, view.rotation, z, &J_position, &J_rotation, &J_z);
    const auto of_position = [&](const Eigen::VectorXd& t) -> Eigen::VectorXd {
      return relative_point_inverse(t, view.rotation, z);
    };
    const auto of_rotation = [&](const Eigen::VectorXd& r) -> Eigen::VectorXd {
      return relative_point_inverse(view.position, r, z);
    };
    const auto of_z = [&](const Eigen::VectorXd& measurement) -> Eigen::VectorXd {
      return relative_point_inverse(view.position, view.rotation, measurement);
    };
    EXPECT_LT(jacobian_error(J_position, numerical_jacobian(of_position, view.position)),
              kJacobianTolerance);
    EXPECT_LT(jacobian_error(J_rotation, numerical_jacobian(of_rotation, view.rotation)),
              kJacobianTolerance)
        << "trial " << trial;
    EXPECT_LT(jacobian_error(J_z, numerical_jacobian(of_z, z)), kJacobianTolerance);
  }
}

TEST(RelativePoint3d, InverseRoundTripsAndJacobiansAreConsistent) {
  std::mt19937 rng(34);
  for (int trial = 0; trial < kTrials; ++trial) {
    const RandomView view = random_view(rng);
    Eigen::Matrix3d H_position, H_rotation, H_point;
    const Eigen::Vector3d z = relative_point_observe(view.position, view.rotation, view.point,
                                                     &H_position, &H_rotation, &H_point);
    Eigen::Matrix3d G_position, G_rotation, G_z;
    const Eigen::Vector3d point =
        relative_point_inverse(view.position, view.rotation, z, &G_position, &G_rotation, &G_z);
    EXPECT_LT((point - view.point).norm(),
              1e-13 * (1.0 + view.point.norm() + view.position.norm()));
    EXPECT_LT(
        (relative_point_observe(view.position, view.rotation,
                                relative_point_inverse(view.position, view.rotation, view.point)) -
         view.point)
            .norm(),
        1e-13 * (1.0 + view.point.norm() + view.position.norm()));
    // point = g(t, r, h(t, r, point)): G_z H_point = I, G_t + G_z H_t = 0, G_r + G_z H_r = 0.
    EXPECT_LT((G_z * H_point - Eigen::Matrix3d::Identity()).norm(), 1e-14);
    EXPECT_LT((G_position + G_z * H_position).norm(), 1e-14);
    EXPECT_LT((G_rotation + G_z * H_rotation).norm(), 1e-12 * (1.0 + G_rotation.norm()));
  }
}

TEST(RelativePoint3d, RejectsNonFiniteInput) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const Eigen::Vector3d ok(1, 2, 3);
  EXPECT_THROW(relative_point_observe(Eigen::Vector3d(nan, 0, 0), ok, ok), std::invalid_argument);
  EXPECT_THROW(relative_point_observe(ok, Eigen::Vector3d(0, nan, 0), ok), std::invalid_argument);
  EXPECT_THROW(relative_point_inverse(ok, ok, Eigen::Vector3d(0, 0, nan)), std::invalid_argument);
}

}  // namespace
}  // namespace ekfslam::models
