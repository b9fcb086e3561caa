#pragma once
// A planar world for range-bearing SLAM with ground truth, deterministic from a seed:
// point landmarks, a robot driving a waypoint loop on noisy odometry, and a
// range-bearing sensor with limited range and field of view and optional outliers.

#include <Eigen/Core>
#include <cstdint>
#include <random>
#include <vector>

namespace ekfslam::sim {

struct Sim2dConfig {
  std::uint64_t seed = 1;
  int steps = 2000;
  double dt = 0.1;  ///< s between odometry readings and sensor scans

  // World: landmarks uniform in a square, a waypoint loop inside it.
  int landmark_count = 80;
  double world_half_size = 30.0;  ///< m
  double loop_radius = 20.0;      ///< m, waypoints on a circle-ish loop
  int waypoint_count = 10;

  // Motion: constant speed, steering toward the next waypoint.
  double speed = 1.0;           ///< m/s
  double max_turn_rate = 0.6;   ///< rad/s
  double waypoint_radius = 2.0; ///< m: closer than this counts as reached

  // Odometry noise, added to the (v, omega) the robot really drove.
  double sigma_speed = 0.1;        ///< m/s
  double sigma_turn_rate = 0.035;  ///< rad/s (2 deg/s)

  // Sensor.
  double max_range = 12.0;              ///< m
  double field_of_view = 3.14159265358979;  ///< rad, centred on the heading
  double sigma_range = 0.1;             ///< m
  double sigma_bearing = 0.0175;        ///< rad (1 deg)
  double outlier_probability = 0.0;     ///< chance a reading is replaced by garbage
};

/// One range-bearing reading with its true correspondence.
struct SimulatedReading {
  std::int64_t landmark_index = -1;  ///< index into World2d::landmarks
  Eigen::Vector2d range_bearing = Eigen::Vector2d::Zero();
  bool outlier = false;              ///< true if the reading is garbage, not the landmark
};

struct SimulatedStep {
  double time = 0.0;
  Eigen::Vector3d true_pose = Eigen::Vector3d::Zero();  ///< after this step's motion
  Eigen::Vector2d odometry = Eigen::Vector2d::Zero();   ///< measured (v, omega) over the step
  std::vector<SimulatedReading> readings;               ///< taken at true_pose
};

struct World2d {
  std::vector<Eigen::Vector2d> landmarks;
  std::vector<Eigen::Vector2d> waypoints;
  Eigen::Vector3d initial_pose = Eigen::Vector3d::Zero();
};

struct Simulation2d {
  Sim2dConfig config;
  World2d world;
  std::vector<SimulatedStep> steps;
};

/// Runs the simulator. Throws std::invalid_argument for a nonsensical config.
Simulation2d simulate_2d(const Sim2dConfig& config);

}  // namespace ekfslam::sim
