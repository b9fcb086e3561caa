// Umeyama alignment on synthetic point sets with known transforms.
//
// With exact correspondences the least-squares solution is the transform itself, so
// R, t and s must come back to rounding: coordinates are O(10), so 1e-9 absolute is
// ~1e5 ulps of slack for the SVD, and anything wrong in the method (a transposed
// rotation, a missing reflection fix, the scale from the wrong variance) misses by O(1).

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <stdexcept>

#include "ekfslam/eval/alignment.hpp"

namespace ekfslam {
namespace {

constexpr double kRecoveryTolerance = 1e-9;

Eigen::Matrix3Xd random_points(std::mt19937& rng, Eigen::Index count, double extent) {
  std::uniform_real_distribution<double> coordinate(-extent, extent);
  Eigen::Matrix3Xd points(3, count);
  for (Eigen::Index i = 0; i < count; ++i) {
    points.col(i) = Eigen::Vector3d(coordinate(rng), coordinate(rng), coordinate(rng));
  }
  return points;
}

Eigen::Matrix3d random_rotation(std::mt19937& rng) {
  std::normal_distribution<double> normal;
  Eigen::Quaterniond q(normal(rng), normal(rng), normal(rng), normal(rng));
  return q.normalized().toRotationMatrix();
}

Eigen::Matrix3Xd similarity(const Eigen::Matrix3Xd& points, const Eigen::Matrix3d& rotation,
                            const Eigen::Vector3d& translation, double scale) {
  return (scale * rotation * points).colwise() + translation;
}

TEST(Umeyama, RecoversRandomRigidTransforms) {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 50; ++trial) {
    const Eigen::Matrix3Xd source = random_points(rng, 3 + trial, 10.0);
    const Eigen::Matrix3d rotation = random_rotation(rng);
    const Eigen::Vector3d translation = 5.0 * Eigen::Vector3d::Random();
    const Alignment found =
        umeyama_alignment(source, similarity(source, rotation, translation, 1.0), false);
    EXPECT_LT((found.rotation - rotation).cwiseAbs().maxCoeff(), kRecoveryTolerance) << trial;
    EXPECT_LT((found.translation - translation).norm(), kRecoveryTolerance) << trial;
    EXPECT_EQ(found.scale, 1.0);
    EXPECT_NEAR(found.rotation.determinant(), 1.0, 1e-12);
  }
}

TEST(Umeyama, RecoversRandomSimilarities) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> log_scale(-3.0, 3.0);
  for (int trial = 0; trial < 50; ++trial) {
    const Eigen::Matrix3Xd source = random_points(rng, 20, 10.0);
    const Eigen::Matrix3d rotation = random_rotation(rng);
    const Eigen::Vector3d translation = 5.0 * Eigen::Vector3d::Random();
    const double scale = std::exp(log_scale(rng));  // 0.05 .. 20
    const Alignment found =
        umeyama_alignment(source, similarity(source, rotation, translation, scale), true);
    EXPECT_LT((found.rotation - rotation).cwiseAbs().maxCoeff(), kRecoveryTolerance) << trial;
    EXPECT_LT((found.translation - translation).norm(), kRecoveryTolerance * std::max(1.0, scale))
        << trial;
    EXPECT_NEAR(found.scale, scale, kRecoveryTolerance * scale) << trial;
  }
}

TEST(Umeyama, CoplanarAndMinimalPointSetsSuffice) {
  // Rank m - 1 = 2 is enough for a unique rotation: three points, or a flat map.
  std::mt19937 rng(3);
  Eigen::Matrix3Xd flat = random_points(rng, 10, 10.0);
  flat.row(2).setZero();
  const Eigen::Matrix3d rotation = random_rotation(rng);
  const Eigen::Vector3d translation(1.0, 2.0, 3.0);
  for (const Eigen::Matrix3Xd& source : {flat, Eigen::Matrix3Xd(flat.leftCols(3))}) {
    const Alignment found = umeyama_alignment(source, similarity(source, rotation, translation, 2.0), true);
    EXPECT_LT((found.rotation - rotation).cwiseAbs().maxCoeff(), kRecoveryTolerance);
    EXPECT_NEAR(found.scale, 2.0, kRecoveryTolerance);
  }
}

TEST(Umeyama, MirroredTargetStillGivesAProperRotation) {
  // No rotation maps a point set onto its mirror image; the sign fix (eq. 43) must
  // return the best proper rotation, det +1, not the reflection.
  std::mt19937 rng(5);
  const Eigen::Matrix3Xd source = random_points(rng, 30, 5.0);
  Eigen::Matrix3Xd mirrored = source;
  mirrored.row(0) *= -1.0;
  const Alignment found = umeyama_alignment(source, mirrored, false);
  EXPECT_NEAR(found.rotation.determinant(), 1.0, 1e-12);
  EXPECT_LT((found.rotation.transpose() * found.rotation - Eigen::Matrix3d::Identity()).norm(), 1e-12);
}

TEST(Umeyama, IsTheLeastSquaresOptimumUnderNoise) {
  std::mt19937 rng(13);
  std::normal_distribution<double> noise(0.0, 0.05);
  const Eigen::Matrix3Xd source = random_points(rng, 100, 10.0);
  const Eigen::Matrix3d rotation = random_rotation(rng);
  const Eigen::Vector3d translation(-2.0, 0.5, 4.0);
  Eigen::Matrix3Xd target = similarity(source, rotation, translation, 1.5);
  for (Eigen::Index i = 0; i < target.size(); ++i) target.data()[i] += noise(rng);

  const Alignment found = umeyama_alignment(source, target, true);
  const auto residual = [&](const Alignment& a) {
    return (similarity(source, a.rotation, a.translation, a.scale) - target).squaredNorm();
  };
  // No worse than the true transform, nor than small perturbations of the answer.
  EXPECT_LE(residual(found), residual(Alignment{rotation, translation, 1.5}));
  for (int k = 0; k < 3; ++k) {
    Alignment nudged = found;
    nudged.rotation = found.rotation * Eigen::AngleAxisd(1e-3, Eigen::Vector3d::Unit(k)).toRotationMatrix();
    EXPECT_LT(residual(found), residual(nudged));
    nudged = found;
    nudged.translation(k) += 1e-3;
    EXPECT_LT(residual(found), residual(nudged));
  }
  Alignment rescaled = found;
  rescaled.scale *= 1.001;
  EXPECT_LT(residual(found), residual(rescaled));
}

TEST(Umeyama, RejectsDegenerateInput) {
  Eigen::Matrix3Xd collinear(3, 5);
  for (Eigen::Index i = 0; i < 5; ++i) collinear.col(i) = static_cast<double>(i) * Eigen::Vector3d(1, 2, 3);
  EXPECT_THROW(umeyama_alignment(collinear, collinear, false), std::invalid_argument);
  const Eigen::Matrix3Xd one_point = Eigen::Vector3d(1, 2, 3);
  EXPECT_THROW(umeyama_alignment(one_point, one_point, false), std::invalid_argument);
  EXPECT_THROW(umeyama_alignment(Eigen::Matrix3Xd(3, 0), Eigen::Matrix3Xd(3, 0), false),
               std::invalid_argument);
  EXPECT_THROW(umeyama_alignment(Eigen::Matrix3Xd::Random(3, 4), Eigen::Matrix3Xd::Random(3, 5), false),
               std::invalid_argument);
  const Eigen::Matrix2Xd same_spot = Eigen::Matrix2Xd::Ones(2, 4);
  EXPECT_THROW(umeyama_alignment_2d(same_spot, same_spot, false), std::invalid_argument);
}

TEST(Umeyama2d, RecoversAngleTranslationAndScale) {
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> angle_draw(-3.1, 3.1);
  for (int trial = 0; trial < 30; ++trial) {
    const Eigen::Matrix2Xd source = random_points(rng, 2 + trial, 10.0).topRows<2>();
    const double angle = angle_draw(rng);
    const Eigen::Matrix2d rotation = Eigen::Rotation2Dd(angle).toRotationMatrix();
    const Eigen::Vector2d translation(3.0, -4.0);
    const Eigen::Matrix2Xd target = (0.5 * rotation * source).colwise() + translation;
    const Alignment2d found = umeyama_alignment_2d(source, target, true);
    EXPECT_NEAR(found.angle(), angle, kRecoveryTolerance) << trial;
    EXPECT_LT((found.translation - translation).norm(), kRecoveryTolerance) << trial;
    EXPECT_NEAR(found.scale, 0.5, kRecoveryTolerance) << trial;
    EXPECT_LT((found.apply(source.col(0)) - target.col(0)).norm(), kRecoveryTolerance);
  }
}

TEST(Se2Alignment, RecoversYawAndPlanarTranslationAndLeavesZAlone) {
  std::mt19937 rng(19);
  const Eigen::Matrix3Xd source = random_points(rng, 40, 10.0);
  const Eigen::Matrix3d yaw = Eigen::AngleAxisd(2.5, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  Eigen::Matrix3Xd target = (yaw * source).colwise() + Eigen::Vector3d(7.0, -2.0, 0.0);
  target.row(2).array() += 1.0;  // a height offset SE(2) must not absorb
  const Alignment found = se2_alignment(source, target);
  EXPECT_LT((found.rotation - yaw).cwiseAbs().maxCoeff(), kRecoveryTolerance);
  EXPECT_LT((found.translation - Eigen::Vector3d(7.0, -2.0, 0.0)).norm(), kRecoveryTolerance);
  EXPECT_EQ(found.rotation(2, 2), 1.0);  // exactly a rotation about z
  EXPECT_EQ(found.rotation(0, 2), 0.0);
  EXPECT_EQ(found.translation.z(), 0.0);
  EXPECT_EQ(found.scale, 1.0);
  // A tilt in the data does not leak into the SE(2) answer (SE(3) would take it).
  const Eigen::Matrix3d tilt = Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitX()).toRotationMatrix();
  const Alignment tilted_se2 = se2_alignment(source, tilt * source);
  EXPECT_EQ(tilted_se2.rotation(2, 2), 1.0);
  EXPECT_LT((align_points(source, tilt * source, AlignmentMode::kSE3).rotation - tilt).norm(),
            kRecoveryTolerance);
}

TEST(Alignment, AppliesToPosesAsEvoDoes) {
  Alignment alignment;
  alignment.rotation = Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitY()).toRotationMatrix();
  alignment.translation = Eigen::Vector3d(1, 2, 3);
  alignment.scale = 2.0;
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = Eigen::AngleAxisd(-0.3, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  pose.translation() = Eigen::Vector3d(0.5, -1.0, 4.0);
  const Eigen::Isometry3d moved = alignment.apply(pose);
  // evo: scale the position, then left-multiply [R | t].
  EXPECT_LT((moved.translation() - (alignment.rotation * (2.0 * pose.translation()) + alignment.translation)).norm(),
            1e-15);
  EXPECT_LT((moved.linear() - alignment.rotation * pose.linear()).norm(), 1e-15);
}

TEST(Alignment, ModeNamesRoundTrip) {
  for (const AlignmentMode mode :
       {AlignmentMode::kNone, AlignmentMode::kSE3, AlignmentMode::kSim3, AlignmentMode::kSE2}) {
    EXPECT_EQ(parse_alignment_mode(to_string(mode)), mode);
  }
  EXPECT_THROW(parse_alignment_mode("SE3"), std::invalid_argument);
  const Alignment identity = align_points(Eigen::Matrix3Xd::Random(3, 4), Eigen::Matrix3Xd::Random(3, 4),
                                          AlignmentMode::kNone);
  EXPECT_EQ(identity.rotation, Eigen::Matrix3d::Identity());
  EXPECT_EQ(identity.translation, Eigen::Vector3d::Zero());
  EXPECT_EQ(identity.scale, 1.0);
}

}  // namespace
}  // namespace ekfslam
