#include "ekfslam/pipelines/victoria/victoria_slam.hpp"

#include <chrono>
#include <ctime>

namespace ekfslam::pipelines {
namespace {

double thread_cpu_seconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

template <class Slam>
void configure_filter(Slam&, const VictoriaSlamOptions&) {}

void configure_filter(CompressedRangeBearingSlam& slam, const VictoriaSlamOptions& options) {
  CompressedEkfOptions compressed;
  compressed.max_active_landmarks = options.max_active_landmarks;
  compressed.keep_recent_landmarks = options.keep_recent_landmarks;
  slam.filter().set_options(compressed);
}

template <class Slam>
std::size_t flush_count(const Slam&) {
  return 0;
}
std::size_t flush_count(const CompressedRangeBearingSlam& slam) {
  return slam.filter().statistics().flushes;
}

template <class Slam>
VictoriaSlamResult run(const VictoriaParkData& data, const VictoriaSlamOptions& options) {
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  const double cpu_start = thread_cpu_seconds();
  const std::vector<VictoriaEvent> events = victoria_event_stream(data);
  RangeBearingSlamConfig config;
  config.sigma_range = options.sigma_range;
  config.sigma_bearing = options.sigma_bearing;
  config.gate_probability = options.gate_probability;
  config.confirmations_to_initialize = options.confirmations_to_initialize;
  config.batch_update = options.batch_update;
  config.max_range = options.max_range;
  config.field_of_view = std::numbers::pi;  // the laser's 180 degrees, centred on the heading
  Slam slam(config, Eigen::Vector3d::Zero(), Eigen::Matrix3d::Identity() * 1e-8);
  configure_filter(slam, options);

  VictoriaSlamResult result;
  const Eigen::Matrix2d control_covariance =
      Eigen::Vector2d(options.sigma_speed * options.sigma_speed,
                      options.sigma_steering * options.sigma_steering)
          .asDiagonal();
  Eigen::Vector2d control = Eigen::Vector2d::Zero();
  Eigen::Vector3d dead_reckoning = Eigen::Vector3d::Zero();
  double last_time = events.empty() ? 0.0 : events.front().time;
  Clock::duration predict_time{}, observe_time{};
  std::vector<Eigen::Vector2d> readings;
  std::size_t next_progress = 0;
  bool done = false;
  for (std::size_t i = 0; i < events.size() && !done; ++i) {
    const VictoriaEvent& event = events[i];
    const double dt = event.time - last_time;
    last_time = event.time;
    if (dt > 0.0) {
      const auto t0 = Clock::now();
      Eigen::Matrix3d F;
      Eigen::Matrix<double, 3, 2> G;
      const Eigen::Vector3d next =
          models::ackermann_predict(slam.pose(), control, dt, options.geometry, &F, &G);
      slam.predict(next, F, G * control_covariance * G.transpose());
      dead_reckoning = models::ackermann_predict(dead_reckoning, control, dt, options.geometry);
      predict_time += Clock::now() - t0;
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
          readings.emplace_back(tree.range, tree.bearing + options.bearing_correction);
        }
        ++result.scans;
        result.detections += static_cast<long>(event.scan.size());
        result.detections_used += static_cast<long>(readings.size());
        const auto t0 = Clock::now();
        const ScanStatistics stats = slam.observe_unknown(readings, options.association);
        observe_time += Clock::now() - t0;
        result.association_seconds += stats.association_seconds;
        result.updates += stats.updated;
        result.nis_sum += stats.nis_sum;
        result.initialized += stats.initialized;
        result.rejected += stats.rejected;
        result.removed += stats.removed;
        result.times.push_back(event.time);
        result.poses.push_back(slam.pose());
        result.dead_reckoning.push_back(dead_reckoning);
        if (options.max_scans > 0 && static_cast<std::size_t>(result.scans) >= options.max_scans) {
          done = true;
        }
        break;
      }
      case VictoriaEvent::Kind::kGps:
        result.gps_times.push_back(event.time);
        result.gps_positions.push_back(event.gps);
        result.estimate_at_gps.push_back(slam.pose().template head<2>());
        result.dead_reckoning_at_gps.push_back(dead_reckoning.head<2>());
        break;
    }
    if (options.progress && i >= next_progress) {
      options.progress(static_cast<double>(i) / static_cast<double>(events.size()));
      next_progress = i + events.size() / 20 + 1;
    }
  }
  for (const auto& slot : slam.filter().landmarks()) {
    result.landmark_ids.push_back(slot.id);
    result.landmark_means.push_back(slam.filter().landmark_mean(slot.id));
    // covariance_block assembles the block from the lower triangle, the part EkfSlam
    // keeps up to date (its landmark_covariance returns the stored block as is).
    result.landmark_covariances.push_back(
        slam.filter().covariance_block(slot.offset, slot.offset, slot.dim, slot.dim));
  }
  result.filter_seconds = std::chrono::duration<double>(Clock::now() - start).count();
  result.filter_cpu_seconds = thread_cpu_seconds() - cpu_start;
  result.predict_seconds = std::chrono::duration<double>(predict_time).count();
  result.observe_seconds = std::chrono::duration<double>(observe_time).count();
  result.flushes = flush_count(slam);
  result.filter_name = victoria_filter_name(options.filter);
  return result;
}

}  // namespace

const char* victoria_filter_name(VictoriaFilter filter) {
  return filter == VictoriaFilter::kCompressed ? "compressed" : "full";
}

VictoriaSlamResult run_victoria_slam(const VictoriaParkData& data,
                                     const VictoriaSlamOptions& options) {
  if (options.filter == VictoriaFilter::kCompressed) {
    return run<CompressedRangeBearingSlam>(data, options);
  }
  return run<RangeBearingSlam>(data, options);
}

}  // namespace ekfslam::pipelines
