#include "ekfslam/models/range_bearing_2d.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "ekfslam/core/angles.hpp"

namespace ekfslam::models {
namespace {

void require_finite(const Eigen::Vector3d& pose, const Eigen::Vector2d& other, const char* what) {
  if (!pose.allFinite() || !other.allFinite()) {
    throw std::invalid_argument(std::string("RangeBearingSensor::") + what +
                                ": pose and measurement/landmark must be finite");
  }
}

}  // namespace

Eigen::Vector3d RangeBearingSensor::sensor_pose(const Eigen::Vector3d& pose,
                                                Eigen::Matrix3d* J_pose) const {
  const double c = std::cos(pose(2));
  const double s = std::sin(pose(2));
  const Eigen::Vector3d world(pose(0) + c * mount(0) - s * mount(1),
                              pose(1) + s * mount(0) + c * mount(1), pose(2) + mount(2));
  if (J_pose) {
    *J_pose << 1.0, 0.0, -s * mount(0) - c * mount(1),  //
        0.0, 1.0, c * mount(0) - s * mount(1),          //
        0.0, 0.0, 1.0;
  }
  return world;
}

Eigen::Vector2d RangeBearingSensor::observe(const Eigen::Vector3d& pose,
                                            const Eigen::Vector2d& landmark,
                                            Eigen::Matrix<double, 2, 3>* J_pose,
                                            Eigen::Matrix2d* J_landmark) const {
  require_finite(pose, landmark, "observe");
  Eigen::Matrix3d J_sensor_pose;
  const Eigen::Vector3d sensor = sensor_pose(pose, &J_sensor_pose);
  const Eigen::Vector2d delta = landmark - sensor.head<2>();
  const double range_squared = delta.squaredNorm();
  const double range = std::sqrt(range_squared);
  if (!(range > kMinimumRange)) {
    throw std::invalid_argument(
        "RangeBearingSensor::observe: landmark coincides with the sensor (range " +
        std::to_string(range) + " m), bearing undefined");
  }
  const Eigen::Vector2d z(range, wrap_angle(std::atan2(delta.y(), delta.x()) - sensor(2)));

  // d(range, bearing)/d(landmark); the same with a minus sign for the sensor position.
  Eigen::Matrix2d J_delta;
  J_delta << delta.x() / range, delta.y() / range,  //
      -delta.y() / range_squared, delta.x() / range_squared;
  if (J_landmark) *J_landmark = J_delta;
  if (J_pose) {
    // z depends on the sensor pose (s_x, s_y, s_heading) as [-J_delta | (0, -1)].
    Eigen::Matrix<double, 2, 3> J_sensor;
    J_sensor.leftCols<2>() = -J_delta;
    J_sensor.col(2) << 0.0, -1.0;
    *J_pose = J_sensor * J_sensor_pose;
  }
  return z;
}

Eigen::Vector2d RangeBearingSensor::inverse(const Eigen::Vector3d& pose, const Eigen::Vector2d& z,
                                            Eigen::Matrix<double, 2, 3>* J_pose,
                                            Eigen::Matrix2d* J_z) const {
  require_finite(pose, z, "inverse");
  const double range = z(0);
  if (!(range > kMinimumRange)) {
    throw std::invalid_argument("RangeBearingSensor::inverse: range must be positive, got " +
                                std::to_string(range) + " m");
  }
  Eigen::Matrix3d J_sensor_pose;
  const Eigen::Vector3d sensor = sensor_pose(pose, &J_sensor_pose);
  const double direction = sensor(2) + z(1);
  const double c = std::cos(direction);
  const double s = std::sin(direction);
  const Eigen::Vector2d landmark = sensor.head<2>() + range * Eigen::Vector2d(c, s);
  if (J_z) {
    *J_z << c, -range * s,  //
        s, range * c;
  }
  if (J_pose) {
    // l = s_xy + range (cos, sin)(s_heading + bearing): d l / d(sensor pose).
    Eigen::Matrix<double, 2, 3> J_sensor;
    J_sensor << 1.0, 0.0, -range * s,  //
        0.0, 1.0, range * c;
    *J_pose = J_sensor * J_sensor_pose;
  }
  return landmark;
}

Eigen::Vector2d RangeBearingSensor::residual(const Eigen::Vector2d& z,
                                             const Eigen::Vector2d& z_predicted) {
  return Eigen::Vector2d(z(0) - z_predicted(0), wrap_angle(z(1) - z_predicted(1)));
}

}  // namespace ekfslam::models
