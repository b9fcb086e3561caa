#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <stdexcept>
#include <vector>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/core/numerical_jacobian.hpp"
#include "ekfslam/models/diff_drive_arc.hpp"
#include "ekfslam/models/unicycle.hpp"

namespace ekfslam::models {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr int kTrials = 500;
constexpr double kJacobianTolerance = 1e-7;
const double kFiveDegrees = deg_to_rad(5.0);

Eigen::VectorXd pose_difference(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  return Eigen::Vector3d(a(0) - b(0), a(1) - b(1), wrap_angle(a(2) - b(2)));
}

DiffDriveArcModel make_model(ChordLength length, ChordHeading heading) {
  DiffDriveArcModel model;
  model.chord_length = length;
  model.chord_heading = heading;
  return model;
}

std::vector<DiffDriveArcModel> all_variants() {
  return {make_model(ChordLength::kExact, ChordHeading::kMidArc),
          make_model(ChordLength::kExact, ChordHeading::kInitialHeading),
          make_model(ChordLength::kSmallRotationRule, ChordHeading::kMidArc),
          make_model(ChordLength::kSmallRotationRule, ChordHeading::kInitialHeading)};
}

TEST(DiffDriveArc, WheelRotationsToArcEquations82And83) {
  const WheelGeometry koala{0.03, 0.3};  // 3 cm wheels, 30 cm apart
  // Both wheels one turn forwards: straight, s = 2 pi radius.
  Eigen::Vector2d arc = arc_from_wheel_rotations(2 * kPi, 2 * kPi, koala);
  EXPECT_NEAR(arc(0), 2 * kPi * 0.03, 1e-15);
  EXPECT_EQ(arc(1), 0.0);
  // Opposite turns: on the spot, theta = radius (right - left) / base, counter-clockwise
  // when the right wheel goes forwards.
  arc = arc_from_wheel_rotations(-1.0, 1.0, koala);
  EXPECT_EQ(arc(0), 0.0);
  EXPECT_NEAR(arc(1), 0.03 * 2.0 / 0.3, 1e-15);
  // theta = s / r: the centre's arc radius is base/2 * (right + left)/(right - left).
  arc = arc_from_wheel_rotations(1.0, 3.0, koala);
  EXPECT_NEAR(arc(0) / arc(1), 0.3 / 2 * (3.0 + 1.0) / (3.0 - 1.0), 1e-15);
  Eigen::Matrix2d J;
  arc_from_wheel_rotations(0.4, -0.7, koala, &J);
  const auto f = [&](const Eigen::VectorXd& lr) -> Eigen::VectorXd {
    return arc_from_wheel_rotations(lr(0), lr(1), koala);
  };
  EXPECT_LT(jacobian_error(J, numerical_jacobian(f, Eigen::Vector2d(0.4, -0.7))), 1e-9);
  EXPECT_THROW(arc_from_wheel_rotations(1, 1, WheelGeometry{0.0, 0.3}), std::invalid_argument);
  EXPECT_THROW(arc_from_wheel_rotations(1, 1, WheelGeometry{0.03, -0.3}), std::invalid_argument);
  EXPECT_THROW(arc_from_wheel_rotations(std::numeric_limits<double>::quiet_NaN(), 1, koala),
               std::invalid_argument);
}

TEST(DiffDriveArc, AsPrintedFollowsEquations84And85) {
  const DiffDriveArcModel printed = DiffDriveArcModel::as_printed();
  EXPECT_EQ(printed.small_rotation_threshold, kFiveDegrees);
  const Eigen::Vector3d pose(1.0, 2.0, 0.4);
  // Below 5 degrees: AC = s along the initial heading phi.
  const double small = deg_to_rad(4.0);
  Eigen::Vector3d next = printed.predict(pose, Eigen::Vector2d(0.8, small));
  EXPECT_NEAR(next(0), 1.0 + 0.8 * std::cos(0.4), 1e-15);
  EXPECT_NEAR(next(1), 2.0 + 0.8 * std::sin(0.4), 1e-15);
  EXPECT_NEAR(next(2), 0.4 + small, 1e-15);
  // Above: AC = 2 r sin(theta/2), r = s/theta, still along phi (eq. 8.4 as printed).
  const double large = deg_to_rad(30.0);
  next = printed.predict(pose, Eigen::Vector2d(0.8, large));
  const double chord = 2.0 * (0.8 / large) * std::sin(large / 2.0);
  EXPECT_NEAR(next(0), 1.0 + chord * std::cos(0.4), 1e-15);
  EXPECT_NEAR(next(1), 2.0 + chord * std::sin(0.4), 1e-15);
  // The Jacobians below the threshold are eqs. (8.6) and (8.7) literally.
  Eigen::Matrix3d J_pose;
  Eigen::Matrix<double, 3, 2> J_arc;
  printed.predict(pose, Eigen::Vector2d(0.8, small), &J_pose, &J_arc);
  Eigen::Matrix<double, 3, 2> eq_8_6;
  eq_8_6 << std::cos(0.4), 0, std::sin(0.4), 0, 0, 1;
  Eigen::Matrix3d eq_8_7;
  eq_8_7 << 1, 0, -0.8 * std::sin(0.4), 0, 1, 0.8 * std::cos(0.4), 0, 0, 1;
  EXPECT_LT((J_arc - eq_8_6).norm(), 1e-15);
  EXPECT_LT((J_pose - eq_8_7).norm(), 1e-15);
}

TEST(DiffDriveArc, SmallRotationRuleJumpsAtTheThresholdByTheDocumentedAmount) {
  for (ChordHeading heading : {ChordHeading::kInitialHeading, ChordHeading::kMidArc}) {
    const DiffDriveArcModel rule = make_model(ChordLength::kSmallRotationRule, heading);
    const double s = 2.0;
    const double below = std::nextafter(kFiveDegrees, 0.0);
    const double chord_below = rule.chord(s, below);
    const double chord_above = rule.chord(s, kFiveDegrees);
    EXPECT_EQ(chord_below, s);
    EXPECT_NEAR(chord_below - chord_above, rule.chord_jump_at_threshold(s), 1e-15);
    EXPECT_NEAR(rule.chord_jump_at_threshold(1.0), 3.1728e-4, 1e-8);  // the header's figure
    // The same jump in the predicted position, along the chord.
    const Eigen::Vector3d pose(0.0, 0.0, 1.0);
    const Eigen::Vector3d p_below = rule.predict(pose, Eigen::Vector2d(s, below));
    const Eigen::Vector3d p_above = rule.predict(pose, Eigen::Vector2d(s, kFiveDegrees));
    EXPECT_NEAR((p_below - p_above).head<2>().norm(), rule.chord_jump_at_threshold(s), 1e-12);
    // Negative rotations switch at -5 degrees alike.
    EXPECT_EQ(rule.chord(s, -below), s);
    EXPECT_LT(rule.chord(s, -kFiveDegrees), s);
  }
  // A custom threshold moves the switch.
  DiffDriveArcModel wide = DiffDriveArcModel::as_printed();
  wide.small_rotation_threshold = deg_to_rad(20.0);
  EXPECT_EQ(wide.chord(1.0, deg_to_rad(19.0)), 1.0);
  EXPECT_LT(wide.chord(1.0, deg_to_rad(21.0)), 1.0);
}

TEST(DiffDriveArc, ExactChordIsContinuousAndAgreesWithTheRuleAboveTheThreshold) {
  const DiffDriveArcModel exact;  // the default
  EXPECT_EQ(exact.chord_length, ChordLength::kExact);
  EXPECT_EQ(exact.chord_heading, ChordHeading::kMidArc);
  const DiffDriveArcModel rule = make_model(ChordLength::kSmallRotationRule, ChordHeading::kMidArc);
  const double s = 1.5;
  // Continuous across 5 degrees, across the series switch at theta/2 = 0.25 and at 0.
  for (double at : {kFiveDegrees, 0.5, 0.0}) {
    Eigen::RowVector2d J_below, J_above;
    const double below = exact.chord(s, std::nextafter(at, -1.0), &J_below);
    const double above = exact.chord(s, at, &J_above);
    EXPECT_NEAR(below, above, 1e-15) << at;
    EXPECT_LT((J_below - J_above).norm(), 1e-14) << at;
  }
  EXPECT_EQ(exact.chord(s, 0.0), s);
  std::mt19937 rng(51);
  std::uniform_real_distribution<double> angle(-kPi, kPi);
  for (int trial = 0; trial < kTrials; ++trial) {
    const double theta = angle(rng);
    if (std::abs(theta) >= kFiveDegrees) {
      EXPECT_NEAR(exact.chord(s, theta), rule.chord(s, theta), 1e-15);
    } else {
      // Below the switch the rule overestimates by s (1 - sinc(theta/2)) <= s theta^2/24.
      const double excess = rule.chord(s, theta) - exact.chord(s, theta);
      EXPECT_GE(excess, 0.0);
      EXPECT_LE(excess, s * theta * theta / 24.0 + 1e-16);
      EXPECT_NEAR(excess, s * (1.0 - std::sin(theta / 2) / (theta / 2)), 1e-13);
    }
  }
}

// The exact, mid-arc model is the unicycle integrated over one unit of time with
// v = s and omega = theta: two independent derivations of the same arc.
TEST(DiffDriveArc, DefaultModelIsTheExactArc) {
  const DiffDriveArcModel model;
  std::mt19937 rng(52);
  std::uniform_real_distribution<double> position(-10.0, 10.0);
  std::uniform_real_distribution<double> angle(-kPi, kPi);
  std::uniform_real_distribution<double> distance(-2.0, 2.0);
  for (int trial = 0; trial < kTrials; ++trial) {
    const Eigen::Vector3d pose(position(rng), position(rng), angle(rng));
    const Eigen::Vector2d arc(distance(rng), trial % 4 == 0 ? 1e-3 * angle(rng) : angle(rng));
    const Eigen::Vector3d by_chord = model.predict(pose, arc);
    const Eigen::Vector3d by_unicycle = unicycle_predict(pose, arc, 1.0);
    EXPECT_LT(pose_difference(by_chord, by_unicycle).norm(), 1e-14) << "trial " << trial;
  }
  // Quarter circle of radius 1 to the left: from the origin facing +x to (1, 1) facing +y.
  const Eigen::Vector3d quarter =
      model.predict(Eigen::Vector3d::Zero(), Eigen::Vector2d(kPi / 2, kPi / 2));
  EXPECT_LT((quarter - Eigen::Vector3d(1.0, 1.0, kPi / 2)).norm(), 1e-15);
}

TEST(DiffDriveArc, PureTranslationAndPureRotationAgreeInEveryVariant) {
  const Eigen::Vector3d pose(0.3, -0.2, 2.5);
  for (const DiffDriveArcModel& model : all_variants()) {
    const Eigen::Vector3d straight = model.predict(pose, Eigen::Vector2d(0.7, 0.0));
    EXPECT_LT(
        (straight - Eigen::Vector3d(0.3 + 0.7 * std::cos(2.5), -0.2 + 0.7 * std::sin(2.5), 2.5))
            .norm(),
        1e-15);
    const Eigen::Vector3d spin = model.predict(pose, Eigen::Vector2d(0.0, 1.5));
    EXPECT_EQ(spin.head<2>(), pose.head<2>());
    EXPECT_NEAR(spin(2), wrap_angle(4.0), 1e-15);
  }
}

TEST(DiffDriveArc, JacobiansMatchNumericalInEveryVariant) {
  std::mt19937 rng(53);
  std::uniform_real_distribution<double> position(-10.0, 10.0);
  std::uniform_real_distribution<double> angle(-kPi, kPi);
  std::uniform_real_distribution<double> distance(-2.0, 2.0);
  const std::vector<double> special = {0.0,   1e-12, -1e-7, 1e-3,
                                       -0.02, 0.49,  0.51,  2 * kFiveDegrees};
  for (const DiffDriveArcModel& model : all_variants()) {
    for (int trial = 0; trial < kTrials; ++trial) {
      const Eigen::Vector3d pose(position(rng), position(rng), angle(rng));
      double theta = trial % 4 == 0 ? special[static_cast<std::size_t>(trial / 4) % special.size()]
                                    : angle(rng);
      // The printed rule is discontinuous at the threshold: keep the difference step off it.
      if (model.chord_length == ChordLength::kSmallRotationRule &&
          std::abs(std::abs(theta) - model.small_rotation_threshold) < 1e-4) {
        theta += 1e-3;
      }
      const Eigen::Vector2d arc(distance(rng), theta);
      Eigen::Matrix3d J_pose;
      Eigen::Matrix<double, 3, 2> J_arc;
      model.predict(pose, arc, &J_pose, &J_arc);
      const auto of_pose = [&](const Eigen::VectorXd& x) -> Eigen::VectorXd {
        return model.predict(x, arc);
      };
      const auto of_arc = [&](const Eigen::VectorXd& u) -> Eigen::VectorXd {
        return model.predict(pose, u);
      };
      EXPECT_LT(jacobian_error(J_pose, numerical_jacobian(of_pose, pose, pose_difference)),
                kJacobianTolerance)
          << "trial " << trial;
      EXPECT_LT(jacobian_error(J_arc, numerical_jacobian(of_arc, arc, pose_difference)),
                kJacobianTolerance)
          << "trial " << trial << " theta " << theta;
    }
  }
}

TEST(DiffDriveArc, NoiseIsProportionalToDistanceAndRotation) {
  const DiffDriveNoise noise{0.05, 0.1};
  const Eigen::Matrix2d Q = noise.covariance(Eigen::Vector2d(-2.0, 0.5));
  EXPECT_NEAR(Q(0, 0), (2.0 * 0.05) * (2.0 * 0.05), 1e-17);
  EXPECT_NEAR(Q(1, 1), (0.5 * 0.1) * (0.5 * 0.1), 1e-17);
  EXPECT_EQ(Q(0, 1), 0.0);
  EXPECT_EQ(Q(1, 0), 0.0);
  EXPECT_EQ(noise.covariance(Eigen::Vector2d::Zero()), Eigen::Matrix2d::Zero());
  // Pure translation: no heading noise at all, as the paper's Q has it.
  EXPECT_EQ(noise.covariance(Eigen::Vector2d(1.0, 0.0))(1, 1), 0.0);
  EXPECT_THROW((DiffDriveNoise{-0.1, 0.1}.covariance(Eigen::Vector2d(1, 1))),
               std::invalid_argument);
}

TEST(DiffDriveArc, RejectsBadInput) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const DiffDriveArcModel model;
  EXPECT_THROW(model.predict(Eigen::Vector3d(nan, 0, 0), Eigen::Vector2d(1, 0)),
               std::invalid_argument);
  EXPECT_THROW(model.predict(Eigen::Vector3d::Zero(), Eigen::Vector2d(1, nan)),
               std::invalid_argument);
  DiffDriveArcModel bad = DiffDriveArcModel::as_printed();
  bad.small_rotation_threshold = -0.1;
  EXPECT_THROW(bad.predict(Eigen::Vector3d::Zero(), Eigen::Vector2d(1, 0)), std::invalid_argument);
}

}  // namespace
}  // namespace ekfslam::models
