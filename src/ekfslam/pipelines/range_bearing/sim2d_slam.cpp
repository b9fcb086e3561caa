#include "ekfslam/pipelines/range_bearing/sim2d_slam.hpp"

#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <mutex>
#include <thread>

#include "ekfslam/core/angles.hpp"

namespace ekfslam::pipelines {

RangeBearingSlamConfig matched_slam_config(const sim::Sim2dConfig& config) {
  RangeBearingSlamConfig slam;
  slam.sigma_speed = config.sigma_speed;
  slam.sigma_turn_rate = config.sigma_turn_rate;
  slam.sigma_range = config.sigma_range;
  slam.sigma_bearing = config.sigma_bearing;
  return slam;
}

Sim2dSlamResult run_sim2d_slam(const sim::Simulation2d& simulation,
                               const RangeBearingSlamConfig& config,
                               const Eigen::Vector3d& initial_sigma) {
  std::mt19937_64 prior_rng(simulation.config.seed * 0x2545F4914F6CDD1DULL + 3);
  std::normal_distribution<double> normal;
  const Eigen::Vector3d initial_error(initial_sigma.x() * normal(prior_rng),
                                      initial_sigma.y() * normal(prior_rng),
                                      initial_sigma.z() * normal(prior_rng));
  RangeBearingSlam slam(config, simulation.world.initial_pose + initial_error,
                        initial_sigma.cwiseAbs2().asDiagonal());
  Sim2dSlamResult result;
  const std::size_t n = simulation.steps.size();
  result.times.reserve(n);
  result.estimated_poses.reserve(n);
  result.true_poses.reserve(n);
  result.pose_covariances.reserve(n);
  result.pose_nees.reserve(n);
  result.mean_nis.reserve(n);
  std::vector<RangeBearingReading> readings;
  using Clock = std::chrono::steady_clock;
  Clock::duration filter_time{};
  for (const auto& step : simulation.steps) {
    readings.clear();
    for (const auto& r : step.readings) {
      readings.push_back({r.landmark_index, r.range_bearing});
      result.outliers += r.outlier ? 1 : 0;
    }
    const auto t0 = Clock::now();
    slam.predict_unicycle(step.odometry, simulation.config.dt);
    const ScanStatistics stats = slam.observe_known(readings);
    filter_time += Clock::now() - t0;
    result.readings += static_cast<long>(readings.size());
    result.updates += stats.updated;
    result.initialized += stats.initialized;
    result.rejected += stats.rejected;

    const Eigen::Vector3d pose = slam.pose();
    const Eigen::Matrix3d cov = slam.pose_covariance();
    Eigen::Vector3d error = pose - step.true_pose;
    error.z() = wrap_angle(error.z());
    result.times.push_back(step.time);
    result.estimated_poses.push_back(pose);
    result.true_poses.push_back(step.true_pose);
    result.pose_covariances.push_back(cov);
    result.pose_nees.push_back(eval::normalized_error_squared(error, cov));
    result.mean_nis.push_back(stats.updated > 0 ? stats.nis_sum / stats.updated
                                                : std::numeric_limits<double>::quiet_NaN());
  }
  result.filter_seconds = std::chrono::duration<double>(filter_time).count();
  for (const auto& slot : slam.filter().landmarks()) {
    LandmarkEstimate estimate;
    estimate.id = slot.id;
    estimate.mean = slam.filter().landmark_mean(slot.id);
    estimate.covariance = slam.filter().landmark_covariance(slot.id);
    estimate.truth = simulation.world.landmarks.at(static_cast<std::size_t>(slot.id));
    result.landmarks.push_back(estimate);
  }
  return result;
}

ConsistencyStudy run_consistency_study(const sim::Sim2dConfig& base, int runs,
                                       double band_probability, int threads) {
  ConsistencyStudy study;
  study.runs = runs;
  study.steps = base.steps;
  const auto steps = static_cast<std::size_t>(base.steps);
  study.average_nees.assign(steps, 0.0);
  study.average_nis.assign(steps, 0.0);
  std::vector<double> nis_counts(steps, 0.0);
  std::atomic<int> next_run{0};
  std::mutex merge;
  double ate_sum = 0.0;
  auto worker = [&] {
    for (int run = next_run++; run < runs; run = next_run++) {
      sim::Sim2dConfig config = base;
      config.seed = base.seed + static_cast<std::uint64_t>(run);
      const sim::Simulation2d simulation = sim::simulate_2d(config);
      const Sim2dSlamResult result = run_sim2d_slam(simulation, matched_slam_config(config));
      double sse = 0.0;
      for (std::size_t k = 0; k < steps; ++k) {
        sse += (result.estimated_poses[k] - result.true_poses[k]).head<2>().squaredNorm();
      }
      const std::lock_guard lock(merge);
      ate_sum += std::sqrt(sse / static_cast<double>(steps));
      for (std::size_t k = 0; k < steps; ++k) {
        study.average_nees[k] += result.pose_nees[k];
        if (!std::isnan(result.mean_nis[k])) {
          study.average_nis[k] += result.mean_nis[k];
          nis_counts[k] += 1.0;
        }
      }
    }
  };
  std::vector<std::thread> pool;
  for (int t = 0; t < std::max(1, threads); ++t) pool.emplace_back(worker);
  for (auto& thread : pool) thread.join();
  for (std::size_t k = 0; k < steps; ++k) {
    study.average_nees[k] /= runs;
    study.average_nis[k] = nis_counts[k] > 0 ? study.average_nis[k] / nis_counts[k]
                                             : std::numeric_limits<double>::quiet_NaN();
  }
  study.mean_ate_rmse = ate_sum / runs;
  study.nees_band = eval::average_nees_band(3, runs, band_probability);
  study.report = eval::band_report(study.average_nees, study.nees_band);
  return study;
}

}  // namespace ekfslam::pipelines
