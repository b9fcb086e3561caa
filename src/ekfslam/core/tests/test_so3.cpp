#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include "ekfslam/core/numerical_jacobian.hpp"
#include "ekfslam/core/so3.hpp"

namespace ekfslam::so3 {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr int kRandomTrials = 500;
// Central differences at step 1e-6 of O(1) functions are good to ~1e-9 (the largest
// error seen over these trials is 6e-9).
constexpr double kJacobianTolerance = 1e-7;

Eigen::Vector3d random_unit_vector(std::mt19937& rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::Vector3d v;
  do {
    v = Eigen::Vector3d(normal(rng), normal(rng), normal(rng));
  } while (v.norm() < 1e-3);
  return v.normalized();
}

// Angles that exercise every branch: exactly 0, the series regions and their
// switch points (1e-4, 0.1, 0.25), the bulk, and the approach to pi.
std::vector<double> special_angles() {
  return {0.0,    1e-15,  1e-12, 1e-9, 1e-7, 9.9e-5, 1.01e-4,    1e-3,       0.0999,    0.1001,
          0.2499, 0.2501, 0.5,   1.0,  2.0,  3.0,    kPi - 1e-3, kPi - 1e-6, kPi - 1e-9};
}

Eigen::Vector3d rotation_vector_with_angle(std::mt19937& rng, double angle) {
  return angle * random_unit_vector(rng);
}

Eigen::Vector3d random_rotation_vector(std::mt19937& rng, double max_angle) {
  std::uniform_real_distribution<double> angle(0.0, max_angle);
  return rotation_vector_with_angle(rng, angle(rng));
}

TEST(So3, HatIsTheCrossProductAndVeeInvertsIt) {
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-5.0, 5.0);
  for (int trial = 0; trial < kRandomTrials; ++trial) {
    const Eigen::Vector3d v(u(rng), u(rng), u(rng));
    const Eigen::Vector3d w(u(rng), u(rng), u(rng));
    EXPECT_LT((hat(v) * w - v.cross(w)).norm(), 1e-13);
    EXPECT_EQ((hat(v) + hat(v).transpose()).norm(), 0.0);
    EXPECT_LT((vee(hat(v)) - v).norm(), 1e-15);
  }
}

TEST(So3, ExpMatchesEigenAngleAxisAndIsARotation) {
  std::mt19937 rng(2);
  for (int trial = 0; trial < kRandomTrials; ++trial) {
    const Eigen::Vector3d r = random_rotation_vector(rng, 3.0 * kPi);
    const Eigen::Matrix3d R = exp(r);
    const double angle = r.norm();
    const Eigen::Matrix3d expected =
        Eigen::AngleAxisd(angle, angle > 0 ? Eigen::Vector3d(r / angle) : Eigen::Vector3d::UnitX())
            .toRotationMatrix();
    EXPECT_LT((R - expected).norm(), 1e-14) << "r = " << r.transpose();
    EXPECT_LT((R.transpose() * R - Eigen::Matrix3d::Identity()).norm(), 1e-14);
    EXPECT_NEAR(R.determinant(), 1.0, 1e-14);
  }
  EXPECT_EQ(exp(Eigen::Vector3d::Zero()), Eigen::Matrix3d::Identity());
  // A quarter turn about z sends x to y.
  EXPECT_LT(
      (exp(Eigen::Vector3d(0, 0, kPi / 2)) * Eigen::Vector3d::UnitX() - Eigen::Vector3d::UnitY())
          .norm(),
      1e-15);
}

TEST(So3, LogInvertsExpOnThePrincipalBranchIncludingNearZeroAndPi) {
  std::mt19937 rng(3);
  std::vector<Eigen::Vector3d> rotation_vectors;
  for (double angle : special_angles()) {
    for (int k = 0; k < 20; ++k) rotation_vectors.push_back(rotation_vector_with_angle(rng, angle));
  }
  for (int trial = 0; trial < kRandomTrials; ++trial) {
    rotation_vectors.push_back(random_rotation_vector(rng, kPi));
  }
  for (const Eigen::Vector3d& r : rotation_vectors) {
    const Eigen::Vector3d recovered = log(exp(r));
    // Absolute, since tiny angles must come back tiny and not just "near zero".
    EXPECT_LT((recovered - r).norm(), 2e-15 + 1e-14 * r.norm()) << "r = " << r.transpose();
  }
}

TEST(So3, LogWrapsAnglesBeyondPiToTheShorterRotation) {
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> angle(kPi + 1e-6, 2.0 * kPi - 1e-6);
  for (int trial = 0; trial < kRandomTrials; ++trial) {
    const Eigen::Vector3d axis = random_unit_vector(rng);
    const double theta = angle(rng);
    const Eigen::Vector3d expected = (theta - 2.0 * kPi) * axis;
    EXPECT_LT((log(exp(theta * axis)) - expected).norm(), 1e-13) << "theta = " << theta;
  }
}

TEST(So3, ExpOfLogReproducesTheRotationAlsoAtExactlyPi) {
  std::mt19937 rng(5);
  std::vector<Eigen::Matrix3d> rotations = {
      Eigen::Matrix3d::Identity(),
      Eigen::Vector3d(1, -1, -1).asDiagonal(),  // pi about x: no skew part at all
      Eigen::Vector3d(-1, 1, -1).asDiagonal(),
      Eigen::Vector3d(-1, -1, 1).asDiagonal(),
  };
  for (int trial = 0; trial < kRandomTrials; ++trial) {
    rotations.push_back(Eigen::AngleAxisd(kPi, random_unit_vector(rng)).toRotationMatrix());
    const Eigen::Vector3d axis = random_unit_vector(rng);
    rotations.push_back(exp(std::uniform_real_distribution<double>(0.0, kPi)(rng) * axis));
  }
  for (const Eigen::Matrix3d& R : rotations) {
    const Eigen::Vector3d r = log(R);
    EXPECT_LE(r.norm(), kPi + 1e-12);
    EXPECT_LT((exp(r) - R).norm(), 1e-13) << "R =\n" << R;
  }
}

// J_r(r) is the derivative of d -> log(exp(r)^T exp(r + d)) at d = 0, J_l(r) that of
// d -> log(exp(r + d) exp(r)^T); both outputs stay near 0, so no branch issue even
// for |r| near or beyond pi.
TEST(So3, RightAndLeftJacobiansMatchNumericalDerivatives) {
  std::mt19937 rng(6);
  std::vector<Eigen::Vector3d> rotation_vectors;
  for (double angle : special_angles())
    rotation_vectors.push_back(rotation_vector_with_angle(rng, angle));
  for (int trial = 0; trial < kRandomTrials; ++trial) {
    rotation_vectors.push_back(random_rotation_vector(rng, 2.0 * kPi - 0.2));
  }
  for (const Eigen::Vector3d& r : rotation_vectors) {
    const Eigen::Matrix3d R = exp(r);
    const auto right = [&](const Eigen::VectorXd& d) -> Eigen::VectorXd {
      return log(R.transpose() * exp(r + d));
    };
    const auto left = [&](const Eigen::VectorXd& d) -> Eigen::VectorXd {
      return log(exp(r + d) * R.transpose());
    };
    const Eigen::VectorXd zero = Eigen::VectorXd::Zero(3);
    EXPECT_LT(jacobian_error(right_jacobian(r), numerical_jacobian(right, zero)),
              kJacobianTolerance)
        << "r = " << r.transpose();
    EXPECT_LT(jacobian_error(left_jacobian(r), numerical_jacobian(left, zero)), kJacobianTolerance)
        << "r = " << r.transpose();
    // J_l = exp(r) J_r.
    EXPECT_LT((left_jacobian(r) - R * right_jacobian(r)).norm(), 1e-13);
  }
}

TEST(So3, JacobianInversesAreInversesAndMatchNumericalDerivatives) {
  std::mt19937 rng(7);
  std::vector<Eigen::Vector3d> rotation_vectors;
  for (double angle : special_angles())
    rotation_vectors.push_back(rotation_vector_with_angle(rng, angle));
  for (int trial = 0; trial < kRandomTrials; ++trial) {
    rotation_vectors.push_back(random_rotation_vector(rng, 2.0 * kPi - 0.2));
  }
  for (const Eigen::Vector3d& r : rotation_vectors) {
    const Eigen::Matrix3d I = Eigen::Matrix3d::Identity();
    // Conditioning grows towards 2 pi, hence the looser bound there.
    const double tolerance = r.norm() < kPi ? 1e-13 : 1e-11;
    EXPECT_LT((right_jacobian(r) * right_jacobian_inverse(r) - I).norm(), tolerance)
        << "r = " << r.transpose();
    EXPECT_LT((left_jacobian(r) * left_jacobian_inverse(r) - I).norm(), tolerance)
        << "r = " << r.transpose();
    // d/dd log(exp(r) exp(d)) = J_r^-1(r) and d/dd log(exp(d) exp(r)) = J_l^-1(r),
    // on the principal branch (|r| below pi with a margin for the step).
    if (r.norm() < kPi - 1e-3) {
      const Eigen::Matrix3d R = exp(r);
      const auto right = [&](const Eigen::VectorXd& d) -> Eigen::VectorXd {
        return log(R * exp(d));
      };
      const auto left = [&](const Eigen::VectorXd& d) -> Eigen::VectorXd {
        return log(exp(d) * R);
      };
      const Eigen::VectorXd zero = Eigen::VectorXd::Zero(3);
      EXPECT_LT(jacobian_error(right_jacobian_inverse(r), numerical_jacobian(right, zero)),
                kJacobianTolerance)
          << "r = " << r.transpose();
      EXPECT_LT(jacobian_error(left_jacobian_inverse(r), numerical_jacobian(left, zero)),
                kJacobianTolerance)
          << "r = " << r.transpose();
    }
  }
  EXPECT_EQ(right_jacobian(Eigen::Vector3d::Zero()), Eigen::Matrix3d::Identity());
  EXPECT_EQ(right_jacobian_inverse(Eigen::Vector3d::Zero()), Eigen::Matrix3d::Identity());
}

TEST(So3, RotatedPointJacobianMatchesNumericalDerivative) {
  std::mt19937 rng(8);
  std::uniform_real_distribution<double> coordinate(-10.0, 10.0);
  std::vector<Eigen::Vector3d> rotation_vectors;
  for (double angle : special_angles())
    rotation_vectors.push_back(rotation_vector_with_angle(rng, angle));
  for (int trial = 0; trial < kRandomTrials; ++trial) {
    rotation_vectors.push_back(random_rotation_vector(rng, 3.0 * kPi));
  }
  for (const Eigen::Vector3d& r : rotation_vectors) {
    const Eigen::Vector3d p(coordinate(rng), coordinate(rng), coordinate(rng));
    const auto rotate = [&](const Eigen::VectorXd& rv) -> Eigen::VectorXd {
      return exp(Eigen::Vector3d(rv)) * p;
    };
    EXPECT_LT(jacobian_error(exp_times_point_jacobian(r, p), numerical_jacobian(rotate, r)),
              kJacobianTolerance)
        << "r = " << r.transpose();
  }
}

}  // namespace
}  // namespace ekfslam::so3
