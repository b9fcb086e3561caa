// The 2D simulator: deterministic from its seed, sensor limits respected, and the
// injected noise has the statistics the configuration claims.

#include <gtest/gtest.h>

#include <cmath>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/models/range_bearing_2d.hpp"
#include "ekfslam/sim/world2d.hpp"

namespace ekfslam::sim {
namespace {

TEST(World2d, SameSeedSameRunOtherSeedOtherRun) {
  Sim2dConfig config;
  config.steps = 200;
  const Simulation2d a = simulate_2d(config);
  const Simulation2d b = simulate_2d(config);
  config.seed = 2;
  const Simulation2d c = simulate_2d(config);
  ASSERT_EQ(a.steps.size(), 200u);
  EXPECT_EQ(a.steps.back().true_pose, b.steps.back().true_pose);
  EXPECT_EQ(a.steps[100].odometry, b.steps[100].odometry);
  EXPECT_NE(a.world.landmarks[0], c.world.landmarks[0]);
}

TEST(World2d, ReadingsRespectRangeAndFieldOfViewAndHaveTheConfiguredNoise) {
  Sim2dConfig config;
  config.steps = 3000;
  const Simulation2d sim = simulate_2d(config);
  const models::RangeBearingSensor sensor;
  double range_sse = 0.0, bearing_sse = 0.0, range_sum = 0.0;
  long count = 0;
  for (const auto& step : sim.steps) {
    for (const auto& r : step.readings) {
      ASSERT_FALSE(r.outlier);
      const Eigen::Vector2d truth =
          sensor.observe(step.true_pose, sim.world.landmarks[static_cast<std::size_t>(r.landmark_index)]);
      EXPECT_LE(truth.x(), config.max_range);
      EXPECT_LE(std::abs(truth.y()), 0.5 * config.field_of_view);
      range_sse += std::pow(r.range_bearing.x() - truth.x(), 2);
      range_sum += r.range_bearing.x() - truth.x();
      bearing_sse += std::pow(wrap_angle(r.range_bearing.y() - truth.y()), 2);
      ++count;
    }
  }
  ASSERT_GT(count, 10000);
  // Sample sigma of N >= 10^4 draws is within 3 % of the truth (its relative sd is 1/sqrt(2N) < 0.7 %).
  EXPECT_NEAR(std::sqrt(range_sse / static_cast<double>(count)), config.sigma_range, 0.03 * config.sigma_range);
  EXPECT_NEAR(std::sqrt(bearing_sse / static_cast<double>(count)), config.sigma_bearing, 0.03 * config.sigma_bearing);
  EXPECT_NEAR(range_sum / static_cast<double>(count), 0.0, 4.0 * config.sigma_range / std::sqrt(static_cast<double>(count)));
}

TEST(World2d, OdometryNoiseMatchesConfiguration) {
  Sim2dConfig config;
  config.steps = 5000;
  const Simulation2d sim = simulate_2d(config);
  double speed_sse = 0.0;
  for (const auto& step : sim.steps) speed_sse += std::pow(step.odometry.x() - config.speed, 2);
  EXPECT_NEAR(std::sqrt(speed_sse / config.steps), config.sigma_speed, 0.03 * config.sigma_speed);
}

TEST(World2d, RobotFollowsTheLoop) {
  Sim2dConfig config;
  config.steps = 2000;
  const Simulation2d sim = simulate_2d(config);
  double max_radius = 0.0;
  for (const auto& step : sim.steps) max_radius = std::max(max_radius, step.true_pose.head<2>().norm());
  EXPECT_LT(max_radius, 1.4 * config.loop_radius);  // waypoints lie within +-20 % of it
  // 200 s at 1 m/s on a loop of perimeter ~2 pi 20 m: the robot passes its start again.
  double closest_return = 1e9;
  for (std::size_t k = 1000; k < sim.steps.size(); ++k) {
    closest_return = std::min(closest_return,
                              (sim.steps[k].true_pose.head<2>() - sim.world.initial_pose.head<2>()).norm());
  }
  EXPECT_LT(closest_return, 3.0);
}

TEST(World2d, OutliersAreInjectedAtTheConfiguredRate) {
  Sim2dConfig config;
  config.steps = 2000;
  config.outlier_probability = 0.1;
  const Simulation2d sim = simulate_2d(config);
  long total = 0, outliers = 0;
  for (const auto& step : sim.steps) {
    for (const auto& r : step.readings) {
      ++total;
      outliers += r.outlier ? 1 : 0;
    }
  }
  const double rate = static_cast<double>(outliers) / static_cast<double>(total);
  EXPECT_NEAR(rate, 0.1, 4.0 * std::sqrt(0.09 / static_cast<double>(total)));
}

TEST(World2d, RejectsNonsenseConfiguration) {
  Sim2dConfig config;
  config.steps = 0;
  EXPECT_THROW(simulate_2d(config), std::invalid_argument);
  config = {};
  config.sigma_range = -1.0;
  EXPECT_THROW(simulate_2d(config), std::invalid_argument);
  config = {};
  config.outlier_probability = 1.0;
  EXPECT_THROW(simulate_2d(config), std::invalid_argument);
}

}  // namespace
}  // namespace ekfslam::sim
