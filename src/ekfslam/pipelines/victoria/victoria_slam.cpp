#include "ekfslam/pipelines/victoria/victoria_slam.hpp"

#include <chrono>

namespace ekfslam::pipelines {

VictoriaSlamResult run_victoria_slam(const VictoriaParkData& data, const VictoriaSlamOptions& options) {
  const std::vector<VictoriaEvent> events = victoria_event_stream(data);
  RangeBearingSlamConfig config;
  config.sigma_range = options.sigma_range;
  config.sigma_bearing = options.sigma_bearing;
  config.gate_probability = options.gate_probability;
  config.confirmations_to_initialize = options.confirmations_to_initialize;
  config.batch_update = options.batch_update;
  config.max_range = options.max_range;
  config.field_of_view = std::numbers::pi;  // the laser's 180 degrees, centred on the heading
  RangeBearingSlam slam(config, Eigen::Vector3d::Zero(), Eigen::Matrix3d::Identity() * 1e-8);

  VictoriaSlamResult result;
  const Eigen::Matrix2d control_covariance =
      Eigen::Vector2d(options.sigma_speed * options.sigma_speed,
                      options.sigma_steering * options.sigma_steering).asDiagonal();
  Eigen::Vector2d control = Eigen::Vector2d::Zero();
  Eigen::Vector3d dead_reckoning = Eigen::Vector3d::Zero();
  double last_time = events.empty() ? 0.0 : events.front().time;
  using Clock = std::chrono::steady_clock;
  Clock::duration filter_time{};
  std::vector<Eigen::Vector2d> readings;
  std::size_t next_progress = 0;
  for (std::size_t i = 0; i < events.size(); ++i) {
    const VictoriaEvent& event = events[i];
    const double dt = event.time - last_time;
    last_time = event.time;
    const auto t0 = Clock::now();
    if (dt > 0.0) {
      Eigen::Matrix3d F;
      Eigen::Matrix<double, 3, 2> G;
      const Eigen::Vector3d next =
          models::ackermann_predict(slam.pose(), control, dt, options.geometry, &F, &G);
      slam.predict(next, F, G * control_covariance * G.transpose());
      dead_reckoning = models::ackermann_predict(dead_reckoning, control, dt, options.geometry);
    }
    switch (event.kind) {
      case VictoriaEvent::Kind::kOdometry:
        control = event.odometry;
        break;
      case VictoriaEvent::Kind::kScan: {
        readings.clear();
        for (const auto& tree : event.scan) {
          if (tree.range > options.max_range || tree.radius < options.min_radius ||
              tree.radius > options.max_radius) {
            continue;
          }
          readings.emplace_back(tree.range, tree.bearing);
        }
        ++result.scans;
        result.detections += static_cast<long>(event.scan.size());
        result.detections_used += static_cast<long>(readings.size());
        const ScanStatistics stats = slam.observe_unknown(readings, options.association);
        result.updates += stats.updated;
        result.initialized += stats.initialized;
        result.rejected += stats.rejected;
        result.removed += stats.removed;
        result.times.push_back(event.time);
        result.poses.push_back(slam.pose());
        result.dead_reckoning.push_back(dead_reckoning);
        break;
      }
      case VictoriaEvent::Kind::kGps:
        result.gps_times.push_back(event.time);
        result.gps_positions.push_back(event.gps);
        result.estimate_at_gps.push_back(slam.pose().head<2>());
        break;
    }
    filter_time += Clock::now() - t0;
    if (options.progress && i >= next_progress) {
      options.progress(static_cast<double>(i) / static_cast<double>(events.size()));
      next_progress = i + events.size() / 20 + 1;
    }
  }
  result.filter_seconds = std::chrono::duration<double>(filter_time).count();
  for (const auto& slot : slam.filter().landmarks()) {
    result.landmark_ids.push_back(slot.id);
    result.landmark_means.push_back(slam.filter().landmark_mean(slot.id));
    result.landmark_covariances.push_back(slam.filter().landmark_covariance(slot.id));
  }
  return result;
}

}  // namespace ekfslam::pipelines
