// Midpoint of closest approach: exact answers on constructed rays, the Jacobians
// against central differences, the near-parallel flag, and the propagated
// covariance against Monte Carlo.

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <limits>
#include <numbers>
#include <random>

#include "ekfslam/core/numerical_jacobian.hpp"
#include "ekfslam/vision/triangulation.hpp"

namespace ekfslam::vision {
namespace {

Ray ray_through(const Eigen::Vector3d& origin, const Eigen::Vector3d& point) {
  return Ray{origin, point - origin};
}

TEST(Triangulation, IntersectingRaysGiveTheirIntersection) {
  const Eigen::Vector3d point(0.3, -0.2, 2.5);
  const Ray left = ray_through(Eigen::Vector3d::Zero(), point);
  const Ray right = ray_through(Eigen::Vector3d(0.12, 0.01, -0.02), point);
  const MidpointTriangulation result = triangulate_midpoint(left, right);
  EXPECT_LT((result.midpoint - point).norm(), 1e-12);
  EXPECT_LT(result.segment_length, 1e-12);
  EXPECT_NEAR(result.s, 1.0, 1e-12);
  EXPECT_NEAR(result.t, 1.0, 1e-12);
  EXPECT_TRUE(result.in_front);
  EXPECT_FALSE(result.near_parallel);
}

TEST(Triangulation, SkewRaysGiveTheMidpointOfTheKnownCommonPerpendicular) {
  // Ray 1 along x through the origin, ray 2 along y through (1, -3, 0.4): the common
  // perpendicular joins (1, 0, 0) and (1, 0, 0.4).
  const Ray first{Eigen::Vector3d::Zero(), Eigen::Vector3d(2.0, 0.0, 0.0)};
  const Ray second{Eigen::Vector3d(1.0, -3.0, 0.4), Eigen::Vector3d(0.0, 0.5, 0.0)};
  const MidpointTriangulation result = triangulate_midpoint(first, second);
  EXPECT_LT((result.midpoint - Eigen::Vector3d(1.0, 0.0, 0.2)).norm(), 1e-12);
  EXPECT_NEAR(result.segment_length, 0.4, 1e-12);
  EXPECT_NEAR(result.s, 0.5, 1e-12);  // direction length 2
  EXPECT_NEAR(result.t, 6.0, 1e-12);  // direction length 0.5
  EXPECT_NEAR(result.ray_angle, std::numbers::pi / 2.0, 1e-12);
}

TEST(Triangulation, ClosestPointsAreJoinedPerpendicularlyOnRandomRays) {
  std::mt19937 random(7);
  std::normal_distribution<double> normal;
  for (int trial = 0; trial < 200; ++trial) {
    const Ray a{Eigen::Vector3d(normal(random), normal(random), normal(random)),
                Eigen::Vector3d(normal(random), normal(random), normal(random))};
    const Ray b{Eigen::Vector3d(normal(random), normal(random), normal(random)),
                Eigen::Vector3d(normal(random), normal(random), normal(random))};
    const MidpointTriangulation r = triangulate_midpoint(a, b);
    const Eigen::Vector3d gap = (a.origin + r.s * a.direction) - (b.origin + r.t * b.direction);
    EXPECT_LT(std::abs(gap.dot(a.direction)), 1e-9 * (1.0 + a.direction.norm()));
    EXPECT_LT(std::abs(gap.dot(b.direction)), 1e-9 * (1.0 + b.direction.norm()));
    EXPECT_NEAR(gap.norm(), r.segment_length, 1e-12);
  }
}

Eigen::Matrix3d rotation(double yaw, double pitch, double roll) {
  return (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitX()) *
          Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitZ()))
      .toRotationMatrix();
}

/// A KOALA-like head: two webcams 0.2 m apart, verged inwards, panned and tilted.
struct Head {
  Eigen::Matrix3d K;
  Eigen::Matrix3d R_left = rotation(0.12, -0.05, 0.01);
  Eigen::Matrix3d R_right = rotation(-0.09, -0.05, -0.02);
  Eigen::Vector3d c_left = Eigen::Vector3d(-0.1, 0.02, 0.0);
  Eigen::Vector3d c_right = Eigen::Vector3d(0.1, 0.0, 0.01);
  Head() { K << 420.0, 0.0, 160.0, 0.0, 415.0, 120.0, 0.0, 0.0, 1.0; }

  Eigen::Vector2d project(const Eigen::Matrix3d& R, const Eigen::Vector3d& c,
                          const Eigen::Vector3d& point) const {
    const Eigen::Vector3d p = K * (R.transpose() * (point - c));
    return p.head<2>() / p.z();
  }
};

TEST(Triangulation, JacobiansMatchCentralDifferences) {
  const Ray first{Eigen::Vector3d(0.1, -0.2, 0.05), Eigen::Vector3d(0.3, 0.1, 1.0)};
  const Ray second{Eigen::Vector3d(0.25, -0.1, 0.0), Eigen::Vector3d(-0.2, 0.15, 1.1)};
  const MidpointTriangulation r = triangulate_midpoint(first, second);
  ASSERT_FALSE(r.near_parallel);
  Eigen::VectorXd x(12);
  x << first.origin, first.direction, second.origin, second.direction;
  const auto midpoint_of = [](const Eigen::VectorXd& v) -> Eigen::VectorXd {
    return triangulate_midpoint(Ray{v.segment<3>(0), v.segment<3>(3)},
                                Ray{v.segment<3>(6), v.segment<3>(9)})
        .midpoint;
  };
  const Eigen::MatrixXd numerical = numerical_jacobian(midpoint_of, x);
  Eigen::MatrixXd analytic(3, 12);
  analytic << r.J_origin1, r.J_direction1, r.J_origin2, r.J_direction2;
  EXPECT_LT(jacobian_error(analytic, numerical), 1e-7);
}

TEST(Triangulation, PixelJacobianThroughRayJacobiansMatchesCentralDifferences) {
  const Head head;
  const Eigen::Vector3d point(0.15, -0.1, 1.8);
  Eigen::Vector4d pixels;
  pixels << head.project(head.R_left, head.c_left, point),
      head.project(head.R_right, head.c_right, point);
  // Add a small mismatch so the rays are skew, as measured rays are.
  pixels += Eigen::Vector4d(0.3, -0.2, -0.1, 0.4);
  const auto midpoint_of = [&head](const Eigen::VectorXd& uv) -> Eigen::VectorXd {
    const Ray left = pinhole_ray(head.K, head.R_left, head.c_left, uv.head<2>());
    const Ray right = pinhole_ray(head.K, head.R_right, head.c_right, uv.tail<2>());
    return triangulate_midpoint(left, right).midpoint;
  };
  Eigen::Matrix<double, 3, 2> J_left;
  Eigen::Matrix<double, 3, 2> J_right;
  const Ray left = pinhole_ray(head.K, head.R_left, head.c_left, pixels.head<2>(), &J_left);
  const Ray right = pinhole_ray(head.K, head.R_right, head.c_right, pixels.tail<2>(), &J_right);
  const MidpointTriangulation r = triangulate_midpoint(left, right);
  const Eigen::Matrix<double, 3, 4> analytic = midpoint_pixel_jacobian(r, J_left, J_right);
  const Eigen::MatrixXd numerical = numerical_jacobian(midpoint_of, pixels, 1e-4);
  EXPECT_LT(jacobian_error(analytic, numerical), 1e-7);
  // Well triangulated from noise-free projections: within the mismatch's effect.
  const Eigen::Vector4d exact_pixels(pixels - Eigen::Vector4d(0.3, -0.2, -0.1, 0.4));
  EXPECT_LT((midpoint_of(exact_pixels) - point).norm(), 1e-9);
}

TEST(Triangulation, PropagatedCovarianceMatchesMonteCarlo) {
  const Head head;
  const Eigen::Vector3d point(-0.2, 0.05, 2.2);
  const Eigen::Vector2d left_pixel = head.project(head.R_left, head.c_left, point);
  const Eigen::Vector2d right_pixel = head.project(head.R_right, head.c_right, point);
  Eigen::Matrix<double, 3, 2> J_left;
  Eigen::Matrix<double, 3, 2> J_right;
  const MidpointTriangulation r =
      triangulate_midpoint(pinhole_ray(head.K, head.R_left, head.c_left, left_pixel, &J_left),
                           pinhole_ray(head.K, head.R_right, head.c_right, right_pixel, &J_right));
  const double sigma = 0.1;  // px: small enough for the linearisation to hold
  const Eigen::Matrix2d pixel_covariance = sigma * sigma * Eigen::Matrix2d::Identity();
  const Eigen::Matrix3d predicted = midpoint_covariance(midpoint_pixel_jacobian(r, J_left, J_right),
                                                        pixel_covariance, pixel_covariance);

  std::mt19937 random(3);
  std::normal_distribution<double> noise(0.0, sigma);
  constexpr int kSamples = 4000;
  Eigen::Matrix3d sampled = Eigen::Matrix3d::Zero();
  for (int k = 0; k < kSamples; ++k) {
    const Eigen::Vector2d l = left_pixel + Eigen::Vector2d(noise(random), noise(random));
    const Eigen::Vector2d q = right_pixel + Eigen::Vector2d(noise(random), noise(random));
    const Eigen::Vector3d m =
        triangulate_midpoint(pinhole_ray(head.K, head.R_left, head.c_left, l),
                             pinhole_ray(head.K, head.R_right, head.c_right, q))
            .midpoint;
    sampled += (m - point) * (m - point).transpose();
  }
  sampled /= kSamples;
  // A sample variance from 4000 draws has a relative standard error of
  // sqrt(2/4000) = 2.2 %: 10 % is over four of them.
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(sampled(i, i) / predicted(i, i), 1.0, 0.10) << "axis " << i;
  }
}

TEST(Triangulation, FlagsNearParallelRays) {
  const Ray first{Eigen::Vector3d::Zero(), Eigen::Vector3d(0.0, 0.0, 1.0)};
  // 0.1 mrad apart: below the default 1 mrad.
  const Ray nearly{Eigen::Vector3d(0.12, 0.0, 0.0), Eigen::Vector3d(-1e-4, 0.0, 1.0)};
  const MidpointTriangulation r1 = triangulate_midpoint(first, nearly);
  EXPECT_TRUE(r1.near_parallel);
  EXPECT_NEAR(r1.midpoint.z(), 1200.0, 1e-3);  // the 12 cm baseline over 0.1 mrad
  // 10 mrad: flagged only with a stricter threshold.
  const Ray verged{Eigen::Vector3d(0.12, 0.0, 0.0), Eigen::Vector3d(-1e-2, 0.0, 1.0)};
  EXPECT_FALSE(triangulate_midpoint(first, verged).near_parallel);
  EXPECT_TRUE(triangulate_midpoint(first, verged, MidpointOptions{0.02}).near_parallel);
  // Exactly parallel (and anti-parallel): finite, flagged, s = 0.
  const Ray parallel{Eigen::Vector3d(0.12, 0.0, 0.0), Eigen::Vector3d(0.0, 0.0, 2.0)};
  const MidpointTriangulation r2 = triangulate_midpoint(first, parallel);
  EXPECT_TRUE(r2.near_parallel);
  EXPECT_TRUE(r2.midpoint.allFinite());
  EXPECT_EQ(r2.s, 0.0);
  EXPECT_NEAR(r2.segment_length, 0.12, 1e-12);
  const Ray anti{Eigen::Vector3d(0.12, 0.0, 0.0), Eigen::Vector3d(0.0, 0.0, -1.0)};
  EXPECT_TRUE(triangulate_midpoint(first, anti).near_parallel);
}

TEST(Triangulation, RejectsBadRays) {
  const Ray good{Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitZ()};
  EXPECT_THROW(triangulate_midpoint(good, Ray{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()}),
               std::invalid_argument);
  EXPECT_THROW(triangulate_midpoint(
                   good, Ray{Eigen::Vector3d(std::numeric_limits<double>::quiet_NaN(), 0.0, 0.0),
                             Eigen::Vector3d::UnitZ()}),
               std::invalid_argument);
}

TEST(Triangulation, PointsBehindACameraAreNotInFront) {
  const Ray first{Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitZ()};
  const Ray second = ray_through(Eigen::Vector3d(0.12, 0.0, 0.0), Eigen::Vector3d(0.0, 0.0, -2.0));
  const MidpointTriangulation r = triangulate_midpoint(first, second);
  EXPECT_FALSE(r.in_front);
  EXPECT_LT(r.s, 0.0);
}

}  // namespace
}  // namespace ekfslam::vision
