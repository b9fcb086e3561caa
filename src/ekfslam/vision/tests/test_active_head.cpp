#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <cmath>
#include <numbers>
#include <random>
#include <stdexcept>

#include "ekfslam/core/numerical_jacobian.hpp"
#include "ekfslam/vision/active_head.hpp"

namespace ekfslam::vision {
namespace {

constexpr double kHalfPi = std::numbers::pi / 2;

ActiveHead make_head() {
  const PinholeCamera camera(500.0, 500.0, 319.5, 239.5, 640, 480);
  return ActiveHead(HeadGeometry{0.30, 0.12, 0.03}, camera, camera);
}

TEST(ActiveHead, ZeroAnglesLookForwardFromBesideTheHeadCentre) {
  const ActiveHead head = make_head();
  const CameraPose left = head.camera_pose(HeadCamera::kLeft, {});
  const CameraPose right = head.camera_pose(HeadCamera::kRight, {});
  // Left camera at +I/2 (y is left), both at H + c.
  EXPECT_LT((left.centre - Eigen::Vector3d(0.0, 0.06, 0.33)).norm(), 1e-15);
  EXPECT_LT((right.centre - Eigen::Vector3d(0.0, -0.06, 0.33)).norm(), 1e-15);
  // Optic axis (camera z) = robot x, image x (right) = robot -y, image y (down) = robot -z.
  EXPECT_LT((left.rotation.col(2) - Eigen::Vector3d::UnitX()).norm(), 1e-15);
  EXPECT_LT((left.rotation.col(0) + Eigen::Vector3d::UnitY()).norm(), 1e-15);
  EXPECT_LT((left.rotation.col(1) + Eigen::Vector3d::UnitZ()).norm(), 1e-15);
  EXPECT_NEAR(left.rotation.determinant(), 1.0, 1e-15);
}

TEST(ActiveHead, PanAndTiltMoveTheCamerasAsTheChainSays) {
  const ActiveHead head = make_head();
  // Pan 90 degrees left: the cameras look along +y, the left one now at -x.
  HeadAngles angles;
  angles.pan = kHalfPi;
  CameraPose left = head.camera_pose(HeadCamera::kLeft, angles);
  EXPECT_LT((left.centre - Eigen::Vector3d(-0.06, 0.0, 0.33)).norm(), 1e-15);
  EXPECT_LT((left.rotation.col(2) - Eigen::Vector3d::UnitY()).norm(), 1e-15);
  // Tilt 90 degrees up: looking up; the offset c, perpendicular to the optic axis, now
  // points backwards, so the optic centre sits c behind the elevation axis at height H.
  angles = {};
  angles.tilt = kHalfPi;
  left = head.camera_pose(HeadCamera::kLeft, angles);
  EXPECT_LT((left.centre - Eigen::Vector3d(-0.03, 0.06, 0.30)).norm(), 1e-15);
  EXPECT_LT((left.rotation.col(2) - Eigen::Vector3d::UnitZ()).norm(), 1e-15);
  // Vergence turns the left camera right (towards -y) and the right one left.
  angles = {};
  angles.left_vergence = 0.1;
  angles.right_vergence = 0.1;
  EXPECT_LT(head.camera_pose(HeadCamera::kLeft, angles).rotation.col(2).y(), 0.0);
  EXPECT_GT(head.camera_pose(HeadCamera::kRight, angles).rotation.col(2).y(), 0.0);
  EXPECT_THROW(ActiveHead(HeadGeometry{0.3, 0.0, 0.0}, head.camera(HeadCamera::kLeft),
                          head.camera(HeadCamera::kLeft)),
               std::invalid_argument);
}

TEST(ActiveHead, VergedCamerasFixateWhereTheOpticAxesMeet) {
  const ActiveHead head = make_head();
  for (const double tilt : {0.0, -0.3}) {
    for (const double pan : {0.0, 0.7}) {
      HeadAngles angles;
      angles.pan = pan;
      angles.tilt = tilt;
      angles.left_vergence = angles.right_vergence = head.vergence_for_fixation(0.8);
      const Eigen::Vector2d centre(319.5, 239.5);
      const HeadTriangulation t = head.triangulate(angles, centre, centre, 0.3);
      EXPECT_LT(t.midpoint.segment_length, 1e-12);
      // The fixation point is 0.8 m along the head's forward axis from the point midway
      // between the optic centres.
      const Eigen::Vector3d mid = (head.camera_pose(HeadCamera::kLeft, angles).centre +
                                   head.camera_pose(HeadCamera::kRight, angles).centre) /
                                  2.0;
      const Eigen::Vector3d forward(std::cos(pan) * std::cos(tilt), std::sin(pan) * std::cos(tilt),
                                    std::sin(tilt));
      EXPECT_LT((t.point - (mid + 0.8 * forward)).norm(), 1e-12) << pan << " " << tilt;
      // Depth is the uncertain direction: the covariance's largest axis is along it.
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(t.covariance);
      EXPECT_GT(std::abs(eigen.eigenvectors().col(2).dot(forward)), 0.99);
      // sigma_depth ~ Z^2 sigma_px sqrt(2) / (f b): 0.64 * 0.3 * 1.41 / (500 * 0.12) = 4.5 mm
      EXPECT_NEAR(std::sqrt(eigen.eigenvalues()(2)), 0.64 * 0.3 * std::sqrt(2.0) / 60.0, 5e-4);
    }
  }
}

TEST(ActiveHead, ProjectionInvertsThePixelRayAndJacobiansMatchNumerical) {
  const ActiveHead head = make_head();
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> angle(-0.5, 0.5);
  std::uniform_real_distribution<double> u(20.0, 620.0), v(20.0, 460.0), depth(0.3, 3.0);
  for (int trial = 0; trial < 50; ++trial) {
    const HeadAngles angles{angle(rng), angle(rng), 0.2 * angle(rng), 0.2 * angle(rng)};
    for (const HeadCamera which : {HeadCamera::kLeft, HeadCamera::kRight}) {
      const CameraPose pose = head.camera_pose(which, angles);
      const Eigen::Vector2d pixel(u(rng), v(rng));
      Eigen::Matrix<double, 3, 2> J_ray;
      const Ray ray = head.pixel_ray(which, pose, pixel, &J_ray);
      const Eigen::Vector3d point = ray.origin + depth(rng) * ray.direction.normalized();
      Eigen::Matrix<double, 2, 3> J_point;
      EXPECT_LT((head.project(which, pose, point, &J_point) - pixel).norm(), 1e-9);
      const auto direction = [&](const Eigen::VectorXd& p) -> Eigen::VectorXd {
        return head.pixel_ray(which, pose, p).direction;
      };
      const auto projection = [&](const Eigen::VectorXd& p) -> Eigen::VectorXd {
        return head.project(which, pose, p);
      };
      EXPECT_LT(jacobian_error(J_ray, numerical_jacobian(direction, pixel)), 1e-8);
      EXPECT_LT(jacobian_error(J_point, numerical_jacobian(projection, point)), 1e-6);
    }
  }
}

}  // namespace
}  // namespace ekfslam::vision
