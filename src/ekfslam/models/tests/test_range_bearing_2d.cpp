#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <stdexcept>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/core/numerical_jacobian.hpp"
#include "ekfslam/models/range_bearing_2d.hpp"

namespace ekfslam::models {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr int kTrials = 500;
constexpr double kJacobianTolerance = 1e-7;  // largest error seen: ~1e-9

// Measurement differences with the bearing wrapped, for the numerical Jacobian.
Eigen::VectorXd measurement_difference(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  return RangeBearingSensor::residual(a, b);
}

struct RandomScene {
  RangeBearingSensor sensor;
  Eigen::Vector3d pose;
  Eigen::Vector2d landmark;
};

// A random body pose, mount (zero in a quarter of the trials) and a landmark at
// least 0.5 m from the sensor, anywhere around it.
RandomScene random_scene(std::mt19937& rng) {
  std::uniform_real_distribution<double> position(-50.0, 50.0);
  std::uniform_real_distribution<double> angle(-kPi, kPi);
  std::uniform_real_distribution<double> mount_offset(-3.0, 3.0);
  std::uniform_real_distribution<double> range(0.5, 80.0);
  std::uniform_int_distribution<int> quarter(0, 3);
  RandomScene scene;
  if (quarter(rng) != 0) {
    scene.sensor.mount = Eigen::Vector3d(mount_offset(rng), mount_offset(rng), angle(rng));
  }
  scene.pose = Eigen::Vector3d(position(rng), position(rng), angle(rng));
  const Eigen::Vector3d sensor = scene.sensor.sensor_pose(scene.pose);
  const double direction = angle(rng);
  scene.landmark =
      sensor.head<2>() + range(rng) * Eigen::Vector2d(std::cos(direction), std::sin(direction));
  return scene;
}

TEST(RangeBearing2d, KnownGeometry) {
  RangeBearingSensor at_body;
  // Facing +y from (1, 2): a landmark 3 m straight ahead.
  Eigen::Vector2d z = at_body.observe(Eigen::Vector3d(1, 2, kPi / 2), Eigen::Vector2d(1, 5));
  EXPECT_NEAR(z(0), 3.0, 1e-15);
  EXPECT_NEAR(z(1), 0.0, 1e-15);
  // Facing +x from the origin: a landmark at (0, 2) is 90 degrees to the left.
  z = at_body.observe(Eigen::Vector3d::Zero(), Eigen::Vector2d(0, 2));
  EXPECT_NEAR(z(0), 2.0, 1e-15);
  EXPECT_NEAR(z(1), kPi / 2, 1e-15);

  // Sensor 0.5 m ahead of the axle (Victoria Park style): the range is measured from it.
  RangeBearingSensor ahead;
  ahead.mount = Eigen::Vector3d(0.5, 0.0, 0.0);
  z = ahead.observe(Eigen::Vector3d::Zero(), Eigen::Vector2d(3.5, 0.0));
  EXPECT_NEAR(z(0), 3.0, 1e-15);
  EXPECT_NEAR(z(1), 0.0, 1e-15);
  // Same mount, body turned to +y: the sensor moves to (0, 0.5).
  z = ahead.observe(Eigen::Vector3d(0, 0, kPi / 2), Eigen::Vector2d(0.0, 3.5));
  EXPECT_NEAR(z(0), 3.0, 1e-15);
  EXPECT_NEAR(z(1), 0.0, 1e-15);
  // A sensor looking left (theta_s = pi/2) sees a landmark on the body's left at bearing 0.
  RangeBearingSensor looking_left;
  looking_left.mount = Eigen::Vector3d(0.5, 0.0, kPi / 2);
  z = looking_left.observe(Eigen::Vector3d::Zero(), Eigen::Vector2d(0.5, 2.0));
  EXPECT_NEAR(z(0), 2.0, 1e-15);
  EXPECT_NEAR(z(1), 0.0, 1e-15);
}

TEST(RangeBearing2d, BearingIsWrappedAndResidualWrapsAcrossPi) {
  RangeBearingSensor sensor;
  // Landmarks just either side of straight behind: bearings near +pi and -pi.
  const Eigen::Vector2d left =
      sensor.observe(Eigen::Vector3d::Zero(), Eigen::Vector2d(-10.0, 1e-3));
  const Eigen::Vector2d right =
      sensor.observe(Eigen::Vector3d::Zero(), Eigen::Vector2d(-10.0, -1e-3));
  EXPECT_NEAR(left(1), kPi - 1e-4, 1e-12);
  EXPECT_NEAR(right(1), -kPi + 1e-4, 1e-12);
  // Heading far outside (-pi, pi] still gives a wrapped bearing.
  const Eigen::Vector2d wound =
      sensor.observe(Eigen::Vector3d(0, 0, 20.0 * kPi + 0.25), Eigen::Vector2d(1.0, 0.0));
  EXPECT_NEAR(wound(1), -0.25, 1e-12);
  const Eigen::Vector2d residual = RangeBearingSensor::residual(left, right);
  EXPECT_NEAR(residual(0), 0.0, 1e-15);
  EXPECT_NEAR(residual(1), -2e-4, 1e-12);  // the short way through pi, not ~2 pi
  EXPECT_NEAR(RangeBearingSensor::residual(Eigen::Vector2d(2, 0.1), Eigen::Vector2d(1.5, -0.2))(1),
              0.3, 1e-15);
}

TEST(RangeBearing2d, ObserveJacobiansMatchNumerical) {
  std::mt19937 rng(11);
  for (int trial = 0; trial < kTrials; ++trial) {
    const RandomScene scene = random_scene(rng);
    Eigen::Matrix<double, 2, 3> J_pose;
    Eigen::Matrix2d J_landmark;
    scene.sensor.observe(scene.pose, scene.landmark, &J_pose, &J_landmark);
    const auto of_pose = [&](const Eigen::VectorXd& pose) -> Eigen::VectorXd {
      return scene.sensor.observe(pose, scene.landmark);
    };
    const auto of_landmark = [&](const Eigen::VectorXd& landmark) -> Eigen::VectorXd {
      return scene.sensor.observe(scene.pose, landmark);
    };
    EXPECT_LT(
        jacobian_error(J_pose, numerical_jacobian(of_pose, scene.pose, measurement_difference)),
        kJacobianTolerance)
        << "trial " << trial;
    EXPECT_LT(jacobian_error(J_landmark, numerical_jacobian(of_landmark, scene.landmark,
                                                            measurement_difference)),
              kJacobianTolerance)
        << "trial " << trial;
  }
}

TEST(RangeBearing2d, InverseJacobiansMatchNumerical) {
  std::mt19937 rng(12);
  for (int trial = 0; trial < kTrials; ++trial) {
    const RandomScene scene = random_scene(rng);
    const Eigen::Vector2d z = scene.sensor.observe(scene.pose, scene.landmark);
    Eigen::Matrix<double, 2, 3> J_pose;
    Eigen::Matrix2d J_z;
    scene.sensor.inverse(scene.pose, z, &J_pose, &J_z);
    const auto of_pose = [&](const Eigen::VectorXd& pose) -> Eigen::VectorXd {
      return scene.sensor.inverse(pose, z);
    };
    const auto of_z = [&](const Eigen::VectorXd& measurement) -> Eigen::VectorXd {
      return scene.sensor.inverse(scene.pose, measurement);
    };
    EXPECT_LT(jacobian_error(J_pose, numerical_jacobian(of_pose, scene.pose)), kJacobianTolerance)
        << "trial " << trial;
    EXPECT_LT(jacobian_error(J_z, numerical_jacobian(of_z, z)), kJacobianTolerance)
        << "trial " << trial;
  }
}

TEST(RangeBearing2d, InverseRoundTripsWithObserveAndJacobiansAreConsistent) {
  std::mt19937 rng(13);
  std::uniform_real_distribution<double> range(0.1, 80.0);
  std::uniform_real_distribution<double> bearing(-kPi, kPi);
  for (int trial = 0; trial < kTrials; ++trial) {
    const RandomScene scene = random_scene(rng);
    Eigen::Matrix<double, 2, 3> H_pose;
    Eigen::Matrix2d H_landmark;
    const Eigen::Vector2d z =
        scene.sensor.observe(scene.pose, scene.landmark, &H_pose, &H_landmark);
    Eigen::Matrix<double, 2, 3> G_pose;
    Eigen::Matrix2d G_z;
    const Eigen::Vector2d landmark = scene.sensor.inverse(scene.pose, z, &G_pose, &G_z);
    EXPECT_LT((landmark - scene.landmark).norm(), 1e-12 * (1.0 + scene.landmark.norm()));
    // landmark = g(pose, h(pose, landmark)) for all poses and landmarks, so
    // G_z H_landmark = I and G_pose + G_z H_pose = 0.
    EXPECT_LT((G_z * H_landmark - Eigen::Matrix2d::Identity()).norm(), 1e-12);
    EXPECT_LT((G_pose + G_z * H_pose).norm(), 1e-10 * (1.0 + G_pose.norm()));

    // And the other way round: a random measurement survives inverse then observe.
    const Eigen::Vector2d z_random(range(rng), bearing(rng));
    const Eigen::Vector2d z_back =
        scene.sensor.observe(scene.pose, scene.sensor.inverse(scene.pose, z_random));
    EXPECT_NEAR(z_back(0), z_random(0), 1e-12 * (1.0 + scene.pose.head<2>().norm()));
    EXPECT_NEAR(RangeBearingSensor::residual(z_back, z_random)(1), 0.0,
                1e-12 * (1.0 + scene.pose.head<2>().norm()) / z_random(0));
  }
}

TEST(RangeBearing2d, RejectsCoincidentLandmarkBadRangeAndNonFiniteInput) {
  RangeBearingSensor sensor;
  sensor.mount = Eigen::Vector3d(0.5, 0.2, 0.1);
  const Eigen::Vector3d pose(3.0, -1.0, 0.7);
  const Eigen::Vector2d at_sensor = sensor.sensor_pose(pose).head<2>();
  EXPECT_THROW(sensor.observe(pose, at_sensor), std::invalid_argument);
  // At the body origin is fine when the sensor is mounted elsewhere.
  EXPECT_NO_THROW(sensor.observe(pose, pose.head<2>()));
  EXPECT_THROW(sensor.inverse(pose, Eigen::Vector2d(0.0, 0.3)), std::invalid_argument);
  EXPECT_THROW(sensor.inverse(pose, Eigen::Vector2d(-1.0, 0.3)), std::invalid_argument);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(sensor.observe(Eigen::Vector3d(nan, 0, 0), Eigen::Vector2d(1, 1)),
               std::invalid_argument);
  EXPECT_THROW(sensor.inverse(pose, Eigen::Vector2d(1.0, nan)), std::invalid_argument);
  try {
    sensor.observe(pose, at_sensor);
  } catch (const std::invalid_argument& error) {
    EXPECT_NE(std::string(error.what()).find("coincides with the sensor"), std::string::npos);
  }
}

}  // namespace
}  // namespace ekfslam::models
