#include "ekfslam/sim/world2d.hpp"

#include <fmt/format.h>

#include <cmath>
#include <numbers>
#include <stdexcept>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/models/range_bearing_2d.hpp"
#include "ekfslam/models/unicycle.hpp"

namespace ekfslam::sim {
namespace {

void validate(const Sim2dConfig& c) {
  auto require = [](bool ok, const char* what) {
    if (!ok) throw std::invalid_argument(fmt::format("sim2d: {}", what));
  };
  require(c.steps > 0, "steps must be positive");
  require(c.dt > 0.0, "dt must be positive");
  require(c.landmark_count >= 0, "landmark_count must not be negative");
  require(c.world_half_size > 0.0 && c.loop_radius > 0.0, "world sizes must be positive");
  require(c.waypoint_count >= 3, "a loop needs at least 3 waypoints");
  require(c.speed > 0.0 && c.max_turn_rate > 0.0, "speed and max_turn_rate must be positive");
  require(c.sigma_speed >= 0.0 && c.sigma_turn_rate >= 0.0, "odometry noise must be >= 0");
  require(c.max_range > 0.0 && c.field_of_view > 0.0, "sensor range and field of view must be > 0");
  require(c.sigma_range > 0.0 && c.sigma_bearing > 0.0, "sensor noise must be positive");
  require(c.outlier_probability >= 0.0 && c.outlier_probability < 1.0,
          "outlier_probability must lie in [0, 1)");
}

}  // namespace

Simulation2d simulate_2d(const Sim2dConfig& config) {
  validate(config);
  Simulation2d sim;
  sim.config = config;
  // Separate streams for the world, the motion noise and the sensor noise, so that
  // changing e.g. the sensor leaves the landmark layout of a seed unchanged.
  std::mt19937_64 world_rng(config.seed);
  std::mt19937_64 motion_rng(config.seed * 0x9E3779B97F4A7C15ULL + 1);
  std::mt19937_64 sensor_rng(config.seed * 0xC2B2AE3D27D4EB4FULL + 2);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);

  for (int i = 0; i < config.landmark_count; ++i) {
    sim.world.landmarks.emplace_back(config.world_half_size * uniform(world_rng),
                                     config.world_half_size * uniform(world_rng));
  }
  // A wobbly loop: radius varies by +-20 % so the path is not a perfect circle.
  for (int k = 0; k < config.waypoint_count; ++k) {
    const double a = 2.0 * std::numbers::pi * k / config.waypoint_count;
    const double r = config.loop_radius * (1.0 + 0.2 * uniform(world_rng));
    sim.world.waypoints.emplace_back(r * std::cos(a), r * std::sin(a));
  }
  const Eigen::Vector2d start = sim.world.waypoints[0];
  const Eigen::Vector2d toward = sim.world.waypoints[1] - start;
  sim.world.initial_pose << start.x(), start.y(), std::atan2(toward.y(), toward.x());

  const models::RangeBearingSensor sensor;
  Eigen::Vector3d pose = sim.world.initial_pose;
  std::size_t target = 1;
  sim.steps.reserve(static_cast<std::size_t>(config.steps));
  for (int step = 0; step < config.steps; ++step) {
    const Eigen::Vector2d to_target = sim.world.waypoints[target] - pose.head<2>();
    if (to_target.norm() < config.waypoint_radius) {
      target = (target + 1) % sim.world.waypoints.size();
    }
    const Eigen::Vector2d aim = sim.world.waypoints[target] - pose.head<2>();
    const double heading_error = wrap_angle(std::atan2(aim.y(), aim.x()) - pose.z());
    const double turn_rate =
        std::clamp(2.0 * heading_error, -config.max_turn_rate, config.max_turn_rate);
    const Eigen::Vector2d true_control(config.speed, turn_rate);
    pose = models::unicycle_predict(pose, true_control, config.dt);

    SimulatedStep out;
    out.time = (step + 1) * config.dt;
    out.true_pose = pose;
    out.odometry = true_control + Eigen::Vector2d(config.sigma_speed * normal(motion_rng),
                                                  config.sigma_turn_rate * normal(motion_rng));
    for (std::size_t i = 0; i < sim.world.landmarks.size(); ++i) {
      // A landmark under the sensor has no bearing; a real sensor would not see it.
      if ((sim.world.landmarks[i] - pose.head<2>()).norm() < 0.1) continue;
      const Eigen::Vector2d z_true = sensor.observe(pose, sim.world.landmarks[i]);
      if (z_true.x() > config.max_range || std::abs(z_true.y()) > 0.5 * config.field_of_view) {
        continue;
      }
      SimulatedReading reading;
      reading.landmark_index = static_cast<std::int64_t>(i);
      if (unit(sensor_rng) < config.outlier_probability) {
        reading.outlier = true;
        reading.range_bearing << config.max_range * unit(sensor_rng),
            0.5 * config.field_of_view * uniform(sensor_rng);
      } else {
        reading.range_bearing =
            z_true + Eigen::Vector2d(config.sigma_range * normal(sensor_rng),
                                     config.sigma_bearing * normal(sensor_rng));
        reading.range_bearing.y() = wrap_angle(reading.range_bearing.y());
      }
      out.readings.push_back(reading);
    }
    sim.steps.push_back(std::move(out));
  }
  return sim;
}

}  // namespace ekfslam::sim
