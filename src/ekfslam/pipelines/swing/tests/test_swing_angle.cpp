#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <stdexcept>

#include "ekfslam/core/numerical_jacobian.hpp"
#include "ekfslam/core/so3.hpp"
#include "ekfslam/models/swing_rate.hpp"
#include "ekfslam/pipelines/swing/swing_angle.hpp"

namespace ekfslam::pipelines::swing {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kDegree = kPi / 180.0;

// swing_sample-like geometry: axis ~ camera -y, centre 5.5 m ahead, camera and reference
// (first landmark = frame-0 camera) ~4.5 m from the axis.
struct Geometry {
  double inclination = 117.0 * kDegree;
  double azimuth = -89.5 * kDegree;
  Eigen::Vector3d centre{0.45, 0.63, 5.48};
  Eigen::Vector3d reference = Eigen::Vector3d::Zero();
  Eigen::Vector3d axis() const { return models::swing_axis_direction(inclination, azimuth); }
  Eigen::Vector3d camera_at(double angle, double along_axis = 0.0) const {
    return centre + so3::exp(angle * axis()) * (reference - centre) + along_axis * axis();
  }
};

TEST(SwingAngle, RecoversAnglesOverTheWholeCircle) {
  const Geometry g;
  for (double degrees = -179.0; degrees <= 180.0; degrees += 7.0) {
    const double angle = degrees * kDegree;
    const SwingAngle result =
        swing_angle(g.camera_at(angle, 0.3), g.reference, g.centre, g.inclination, g.azimuth);
    EXPECT_NEAR(result.angle_rad, angle, 1e-12) << degrees;
    EXPECT_FALSE(result.degenerate);
    EXPECT_EQ(result.std_rad, 0.0);
  }
  // Exactly half a turn is +pi, never -pi.
  const SwingAngle half =
      swing_angle(g.camera_at(kPi), g.reference, g.centre, g.inclination, g.azimuth);
  EXPECT_GT(half.angle_rad, 0.0);
  EXPECT_NEAR(half.angle_rad, kPi, 1e-9);
  EXPECT_EQ(wrap_angle(-kPi), kPi);
  EXPECT_NEAR(wrap_angle(3.0 * kPi + 0.1), -kPi + 0.1, 1e-12);
  // The sign convention: right-handed about the axis.
  EXPECT_GT(
      swing_angle(g.camera_at(0.2), g.reference, g.centre, g.inclination, g.azimuth).angle_rad,
      0.0);
}

TEST(SwingAngle, JacobianMatchesNumericalAndGivesStd) {
  std::mt19937 rng(7);
  std::normal_distribution<double> normal(0.0, 1.0);
  const Geometry g;
  for (const double degrees : {0.0, 24.1, -100.0, 179.9, -179.9}) {
    const Eigen::Vector3d camera = g.camera_at(degrees * kDegree, -0.2);
    Eigen::Matrix<double, 11, 1> x;
    x << camera, g.reference + Eigen::Vector3d(0.01, 0.02, -0.03), g.centre, g.inclination,
        g.azimuth;
    const VectorFunction f = [](const Eigen::VectorXd& y) -> Eigen::VectorXd {
      return Eigen::VectorXd::Constant(
          1, swing_angle(y.segment<3>(0), y.segment<3>(3), y.segment<3>(6), y(9), y(10)).angle_rad);
    };
    const VectorDifference wrapped = [](const Eigen::VectorXd& a,
                                        const Eigen::VectorXd& b) -> Eigen::VectorXd {
      return Eigen::VectorXd::Constant(1, wrap_angle(a(0) - b(0)));
    };
    const Eigen::MatrixXd numerical = numerical_jacobian(f, x, wrapped);
    Eigen::Matrix<double, 11, 11> covariance;
    {
      Eigen::Matrix<double, 11, 11> m;
      for (Eigen::Index i = 0; i < m.size(); ++i) m(i) = 0.01 * normal(rng);
      covariance = m * m.transpose();
    }
    Eigen::Matrix<double, 1, 11> analytic;
    const SwingAngle result = swing_angle(x.segment<3>(0), x.segment<3>(3), x.segment<3>(6), x(9),
                                          x(10), &covariance, &analytic);
    EXPECT_LT(jacobian_error(analytic, numerical), 1e-7) << degrees;
    EXPECT_NEAR(result.std_rad, std::sqrt((numerical * covariance * numerical.transpose())(0, 0)),
                1e-9);
  }
}

TEST(SwingAngle, DegenerateOnTheAxisAndBadInput) {
  const Geometry g;
  const Eigen::Vector3d on_axis = g.centre + 1.5 * g.axis();
  Eigen::Matrix<double, 11, 11> covariance = Eigen::Matrix<double, 11, 11>::Identity();
  Eigen::Matrix<double, 1, 11> jacobian = Eigen::Matrix<double, 1, 11>::Ones();
  SwingAngle result =
      swing_angle(on_axis, g.reference, g.centre, g.inclination, g.azimuth, &covariance, &jacobian);
  EXPECT_TRUE(result.degenerate);
  EXPECT_TRUE(std::isinf(result.std_rad));
  EXPECT_EQ(jacobian.norm(), 0.0);
  result = swing_angle(g.camera_at(0.3), g.centre, g.centre, g.inclination, g.azimuth);
  EXPECT_TRUE(result.degenerate);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(
      swing_angle(Eigen::Vector3d::Constant(nan), g.reference, g.centre, g.inclination, g.azimuth),
      std::invalid_argument);
}

TEST(CumulativeSwingAngle, CountsRevolutionsBothWays) {
  CumulativeSwingAngle cumulative;
  EXPECT_FALSE(cumulative.initialised());
  // Two and a half turns positive in 10-degree steps, then three turns back.
  double truth = 0.0;
  cumulative.update(0.0);
  for (int step = 0; step < 90; ++step) {
    truth += 10.0 * kDegree;
    EXPECT_NEAR(cumulative.update(wrap_angle(truth)), truth, 1e-9);
  }
  EXPECT_EQ(cumulative.revolutions(), 2);  // 900 deg = 180 + 2 x 360
  for (int step = 0; step < 120; ++step) {
    truth -= 10.0 * kDegree;
    EXPECT_NEAR(cumulative.update(wrap_angle(truth)), truth, 1e-9);
  }
  EXPECT_NEAR(cumulative.value(), -300.0 * kDegree, 1e-9);
  EXPECT_EQ(cumulative.revolutions(), -1);  // -300 deg is wrapped +60 minus one turn
  for (int step = 0; step < 12; ++step) cumulative.update(wrap_angle(truth += 10.0 * kDegree));
  // Now at -180 deg: jitter across +-pi back and forth does not count turns; the steps
  // -1, +2, -3, +3.5, -1.5, +0.1 deg sum to +0.1 deg.
  for (const double degrees : {179.0, -179.0, 178.0, -178.5, 180.0, -179.9}) {
    cumulative.update(degrees * kDegree);
  }
  EXPECT_NEAR(cumulative.value(), -179.9 * kDegree, 1e-9);
  EXPECT_EQ(cumulative.revolutions(), 0);
  // Unwrapped input is accepted (it is wrapped first).
  cumulative.reset();
  EXPECT_NEAR(cumulative.update(4.0 * kPi + 0.5), 0.5, 1e-12);
  EXPECT_EQ(cumulative.revolutions(), 0);
  EXPECT_THROW(cumulative.update(std::numeric_limits<double>::infinity()), std::invalid_argument);
}

}  // namespace
}  // namespace ekfslam::pipelines::swing
