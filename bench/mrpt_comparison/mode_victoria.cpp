// --mode victoria: Victoria Park (Guivant & Nebot 2001), unknown association.
//
// The event stream of ekfslam::victoria_event_stream(read_victoria_park(...)) becomes
// one Step per laser scan: the car's dead reckoning (encoder speed, steering) between
// two scans is integrated with ekfslam's Ackermann model into an SE(2) increment,
// its covariance propagated alongside (F Sigma F^T + G Sigma_u G^T per event, the
// same per-event control noise as ekfslam's Victoria pipeline), and the scan's trees
// (range, body-frame bearing, no id) become the CObservationBearingRange. The pose is
// the laser's (the car model's convention), so the sensor sits at the origin of the
// robot frame.
//
// Columns:
//  - MRPT: CRangeBearingKFSLAM2D on the steps, data_assoc_method assocJCBB or assocNN
//    (Mahalanobis metric, chi-square threshold = the pipeline's gate); every reading
//    it does not pair becomes a new landmark (MRPT has no confirmation stage).
//  - ekfslam (same steps): RangeBearingSlam::observe_unknown on the very same steps.
//  - ekfslam pipeline: ekfslam::pipelines::run_victoria_slam, when its header is in
//    the tree (it predicts at every event instead of once per scan; same model and noise).
// Accuracy: positions at the GPS fixes (interpolated between steps), SE(2)-aligned to
// GPS, through ekfslam::absolute_trajectory_error.

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <numbers>
#include <stdexcept>

#include <mrpt/config/CConfigFile.h>

#include "comparison.hpp"
#include "ekfslam/core/angles.hpp"
#include "ekfslam/io/victoria_park.hpp"
#include "ekfslam/models/ackermann_car.hpp"

#if __has_include("ekfslam/pipelines/victoria/victoria_slam.hpp")
#include "ekfslam/pipelines/victoria/victoria_slam.hpp"
#define COMPARE_MRPT_HAS_VICTORIA_PIPELINE 1
#else
#define COMPARE_MRPT_HAS_VICTORIA_PIPELINE 0
#endif

namespace ekfslam::mrpt_comparison {
namespace {

/// How the event stream is turned into steps, and the noise both filters get.
struct VictoriaConversion {
  models::AckermannCarGeometry geometry;
  double sigma_speed = 0.5;      ///< m/s, per odometry event
  double sigma_steering = 0.05;  ///< rad, per odometry event
  double sigma_range = 0.5;      ///< m
  double sigma_bearing = 0.02;   ///< rad
  double bearing_correction = 0.0;  ///< rad, added to every bearing (the extractor's half ray)
  double max_range = 30.0;       ///< m: farther trees are dropped
  double min_radius = 0.0;       ///< m
  double max_radius = 1.0;       ///< m
  double gate_probability = 0.999;
};

VictoriaConversion default_conversion() {
  VictoriaConversion c;
#if COMPARE_MRPT_HAS_VICTORIA_PIPELINE
  // Take the pipeline's own defaults, so every column runs on the same model.
  const pipelines::VictoriaSlamOptions p;
  c.geometry = p.geometry;
  c.sigma_speed = p.sigma_speed;
  c.sigma_steering = p.sigma_steering;
  c.sigma_range = p.sigma_range;
  c.sigma_bearing = p.sigma_bearing;
  c.bearing_correction = p.bearing_correction;
  c.max_range = p.max_range;
  c.min_radius = p.min_radius;
  c.max_radius = p.max_radius;
  c.gate_probability = p.gate_probability;
#endif
  return c;
}

struct GpsFix {
  double time = 0.0;
  Eigen::Vector2d position = Eigen::Vector2d::Zero();
};

struct VictoriaSteps {
  std::vector<Step> steps;
  std::vector<GpsFix> gps;  ///< fixes up to the last step's time
  long detections = 0, used = 0;
};

/// The Victoria Park event stream as filter steps (one per laser scan).
VictoriaSteps victoria_steps(const std::vector<VictoriaEvent>& events, const VictoriaConversion& c, long max_steps) {
  VictoriaSteps out;
  const Eigen::Matrix2d control_covariance =
      Eigen::Vector2d(c.sigma_speed * c.sigma_speed, c.sigma_steering * c.sigma_steering).asDiagonal();
  Eigen::Vector2d control = Eigen::Vector2d::Zero();
  Eigen::Vector3d increment = Eigen::Vector3d::Zero();
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  double last_time = events.empty() ? 0.0 : events.front().time;
  for (const VictoriaEvent& event : events) {
    const double dt = event.time - last_time;
    last_time = event.time;
    if (dt > 0.0) {
      // The increment, in the frame of the pose at the previous scan, and its
      // covariance: the same Euler step and per-event noise the pipeline applies to
      // the pose (the model is the same in any frame, so p (+) increment is what the
      // pipeline's chain of predictions reaches).
      Eigen::Matrix3d F;
      Eigen::Matrix<double, 3, 2> G;
      increment = models::ackermann_predict(increment, control, dt, c.geometry, &F, &G);
      covariance = F * covariance * F.transpose() + G * control_covariance * G.transpose();
    }
    switch (event.kind) {
      case VictoriaEvent::Kind::kOdometry:
        control = event.odometry;
        break;
      case VictoriaEvent::Kind::kGps:
        out.gps.push_back({event.time, event.gps});
        break;
      case VictoriaEvent::Kind::kScan: {
        Step step;
        step.time = event.time;
        step.increment = increment;
        step.increment_covariance = 0.5 * (covariance + covariance.transpose());
        step.sensor_mount = Eigen::Vector3d::Zero();
        step.max_range = c.max_range;
        step.field_of_view = std::numbers::pi;
        for (const auto& tree : event.scan) {
          ++out.detections;
          if (tree.range > c.max_range || tree.radius < c.min_radius || tree.radius > c.max_radius) continue;
          step.readings.push_back({tree.range, tree.bearing + c.bearing_correction, -1});
          ++out.used;
        }
        out.steps.push_back(std::move(step));
        increment.setZero();
        covariance.setZero();
        break;
      }
    }
    if (max_steps > 0 && static_cast<long>(out.steps.size()) >= max_steps) break;
  }
  return out;
}

/// Positions at the GPS fixes, linearly interpolated between the steps around each.
struct GpsPairs {
  std::vector<Eigen::Vector3d> gps, estimate;
};
GpsPairs positions_at_gps(const std::vector<GpsFix>& gps, const std::vector<double>& times,
                          const std::vector<Eigen::Vector3d>& poses) {
  GpsPairs pairs;
  std::size_t j = 0;
  for (const GpsFix& fix : gps) {
    if (times.empty() || fix.time < times.front() || fix.time > times.back()) continue;
    while (j + 1 < times.size() && times[j + 1] < fix.time) ++j;
    const std::size_t k = std::min(j + 1, times.size() - 1);
    const double span = times[k] - times[j];
    const double a = span > 0.0 ? (fix.time - times[j]) / span : 0.0;
    const Eigen::Vector2d p = (1.0 - a) * poses[j].head<2>() + a * poses[k].head<2>();
    pairs.gps.emplace_back(fix.position.x(), fix.position.y(), 0.0);
    pairs.estimate.emplace_back(p.x(), p.y(), 0.0);
  }
  return pairs;
}

struct VictoriaFigures {
  std::string name;
  double gps_rmse = 0.0, gps_median = 0.0, gps_max = 0.0;
  std::size_t gps_fixes = 0;
  std::size_t landmarks = 0;
  std::size_t steps = 0;
  double total_seconds = 0.0;
  double mean_step_us = 0.0, median_step_us = 0.0;
  double final_max_step_us = 0.0;  ///< mean of the last 5 % of the steps (the map is largest)
};

/// Figures over the first `count` steps of a run (all if count is 0 or too large).
VictoriaFigures figures_of(const FilterRun& run, const std::vector<Step>& steps, const std::vector<GpsFix>& gps,
                           std::size_t count = 0) {
  if (count == 0 || count > run.poses.size()) count = run.poses.size();
  VictoriaFigures f;
  f.name = run.name;
  std::vector<double> times;
  for (std::size_t k = 0; k < count; ++k) times.push_back(steps[k].time);
  const std::vector<Eigen::Vector3d> poses(run.poses.begin(), run.poses.begin() + static_cast<std::ptrdiff_t>(count));
  const GpsPairs pairs = positions_at_gps(gps, times, poses);
  if (pairs.gps.size() >= 3) {
    const AteResult ate = planar_ate(pairs.gps, pairs.estimate, AlignmentMode::kSE2);
    f.gps_rmse = ate.statistics.rmse;
    f.gps_median = ate.statistics.median;
    f.gps_max = ate.statistics.max;
  }
  f.gps_fixes = pairs.gps.size();
  f.landmarks = count > 0 ? run.landmark_counts[count - 1] : 0;
  f.steps = count;
  const std::vector<double> seconds(run.step_seconds.begin(),
                                    run.step_seconds.begin() + static_cast<std::ptrdiff_t>(count));
  for (double x : seconds) f.total_seconds += x;
  f.mean_step_us = mean_microseconds(seconds);
  f.median_step_us = median_microseconds(seconds);
  const std::size_t tail = std::max<std::size_t>(1, seconds.size() / 20);
  f.final_max_step_us =
      mean_microseconds(std::vector<double>(seconds.end() - static_cast<std::ptrdiff_t>(tail), seconds.end()));
  return f;
}

}  // namespace

int run_victoria_mode(const CommonOptions& options) {
  const std::filesystem::path directory = options.datasets / "victoria_park";
  const VictoriaParkData data = read_victoria_park(directory);
  const std::vector<VictoriaEvent> events = victoria_event_stream(data);
  const VictoriaConversion conversion = default_conversion();
  VictoriaSteps input = victoria_steps(events, conversion, options.max_steps);
  // MRPT would drop the motion before the first scan (no prediction with an empty map).
  Eigen::Vector3d initial_pose = Eigen::Vector3d::Zero();
  Eigen::Matrix3d initial_covariance = Eigen::Matrix3d::Zero();
  fold_first_increment(input.steps, initial_pose, initial_covariance);
  std::size_t readings = 0;
  for (const Step& s : input.steps) readings += s.readings.size();

  const std::filesystem::path ini_file =
      options.mrpt_config.empty() ? options.datasets / "mrpt" / "config_files" / "kf-slam" / "EKF-SLAM_test_2d.ini"
                                  : std::filesystem::path(options.mrpt_config);
  mrpt::config::CConfigFile ini(ini_file.string());
  const bool jcbb = options.association != "nn";
  MrptFilterOptions mrpt_options;
  mrpt_options.ini = &ini;
  mrpt_options.std_sensor_range = conversion.sigma_range;
  mrpt_options.std_sensor_yaw = conversion.sigma_bearing;
  mrpt_options.data_assoc_method = jcbb ? "assocJCBB" : "assocNN";
  mrpt_options.data_assoc_IC_chi2_thres = conversion.gate_probability;
  mrpt_options.progress = true;
  mrpt_options.initial_pose = initial_pose;
  mrpt_options.initial_covariance = initial_covariance;
  if (!options.kf_method.empty()) mrpt_options.kf_method = options.kf_method;
  const MrptNoise noise = mrpt_noise(mrpt_options);

  fmt::print("victoria: {} ({} events, {} scans{}, {} tree detections, {} used: range <= {} m, radius in [{}, {}] m)\n",
             directory.string(), events.size(), input.steps.size(),
             options.max_steps > 0 ? fmt::format(" (first {})", options.max_steps) : "", input.detections, input.used,
             conversion.max_range, conversion.min_radius, conversion.max_radius);
  fmt::print("  odometry: Ackermann car (L {} m, H {} m, laser {} m ahead, {} m left), per-event sigma speed {} m/s, "
             "steering {} rad\n",
             conversion.geometry.wheelbase, conversion.geometry.encoder_lateral_offset,
             conversion.geometry.laser_forward_offset(), conversion.geometry.laser_left_offset, conversion.sigma_speed,
             conversion.sigma_steering);
  fmt::print("  sensor noise: range {:.6g} m, bearing {:.6g} rad; MRPT {} + {}, IC chi2 threshold {}, KF method {}\n",
             noise.std_sensor_range, noise.std_sensor_yaw, noise.data_assoc_method, "metricMaha",
             noise.data_assoc_IC_chi2_thres, noise.kf_method);

  const std::size_t mrpt_steps =
      options.mrpt_max_steps > 0 ? std::min<std::size_t>(static_cast<std::size_t>(options.mrpt_max_steps), input.steps.size())
                                 : input.steps.size();
  const bool prefix = mrpt_steps < input.steps.size();
  std::vector<MrptPair> pairs;
  pairs.reserve(mrpt_steps);
  for (std::size_t k = 0; k < mrpt_steps; ++k) pairs.push_back(step_to_mrpt(input.steps[k]));

  const std::string method = jcbb ? "JCBB" : "NN";
  std::vector<VictoriaFigures> on_prefix, on_all;
  {
    FilterRun run = run_mrpt(pairs, mrpt_options);
    on_prefix.push_back(figures_of(run, input.steps, input.gps));
    on_prefix.back().name = fmt::format("MRPT CRangeBearingKFSLAM2D (assoc{}, {})", method, noise.kf_method);
  }
  for (const bool mrpt_map : {false, true}) {
    EkfslamFilterOptions ekf;
    ekf.sigma_range = conversion.sigma_range;
    ekf.sigma_bearing = conversion.sigma_bearing;
    ekf.unknown_association = true;
    ekf.mrpt_map_management = mrpt_map;
    ekf.association = jcbb ? association::AssociationMethod::kJcbb : association::AssociationMethod::kNearestNeighbour;
    ekf.gate_probability = conversion.gate_probability;
    ekf.max_range = conversion.max_range;
    ekf.field_of_view = std::numbers::pi;
    ekf.progress = true;
    ekf.initial_pose = initial_pose;
    ekf.initial_covariance = initial_covariance;
    const FilterRun run = run_ekfslam(input.steps, ekf);
    const std::string name = fmt::format("ekfslam observe_unknown ({}), same steps{}", method,
                                         mrpt_map ? ", MRPT's map management" : "");
    on_prefix.push_back(figures_of(run, input.steps, input.gps, mrpt_steps));
    on_prefix.back().name = name;
    if (prefix) {
      on_all.push_back(figures_of(run, input.steps, input.gps));
      on_all.back().name = name;
    }
  }
#if COMPARE_MRPT_HAS_VICTORIA_PIPELINE
  // The pipeline (compressed filter) on MRPT's scans, and on every scan if MRPT ran a prefix.
  const auto run_pipeline = [&](std::size_t scans, std::vector<VictoriaFigures>& table) {
    pipelines::VictoriaSlamOptions slam;
    slam.association = jcbb ? pipelines::AssociationMethod::kJcbb : pipelines::AssociationMethod::kNearestNeighbour;
    slam.max_scans = scans;
    slam.progress = [](double f) { fmt::print(stderr, "\r  pipeline {:3.0f} %", 100.0 * f); };
    const pipelines::VictoriaSlamResult result = pipelines::run_victoria_slam(data, slam);
    fmt::print(stderr, "\r  pipeline 100 %\n");
    VictoriaFigures f;
    f.name = fmt::format("ekfslam run_victoria_slam ({}, {} filter), every event", method, result.filter_name);
    std::vector<Eigen::Vector3d> gps, estimate;
    for (std::size_t k = 0; k < result.gps_positions.size(); ++k) {
      gps.emplace_back(result.gps_positions[k].x(), result.gps_positions[k].y(), 0.0);
      estimate.emplace_back(result.estimate_at_gps[k].x(), result.estimate_at_gps[k].y(), 0.0);
    }
    if (gps.size() >= 3) {
      const AteResult ate = planar_ate(gps, estimate, AlignmentMode::kSE2);
      f.gps_rmse = ate.statistics.rmse;
      f.gps_median = ate.statistics.median;
      f.gps_max = ate.statistics.max;
    }
    f.gps_fixes = gps.size();
    f.landmarks = result.landmark_means.size();
    f.steps = static_cast<std::size_t>(result.scans);
    f.total_seconds = result.filter_seconds;
    f.mean_step_us = result.scans > 0 ? 1e6 * result.filter_seconds / static_cast<double>(result.scans) : 0.0;
    f.median_step_us = -1.0;
    f.final_max_step_us = -1.0;
    table.push_back(f);
  };
  run_pipeline(mrpt_steps, on_prefix);
  if (prefix && options.max_steps <= 0) run_pipeline(0, on_all);
#endif

  auto print_figures = [](const std::string& title, const std::vector<VictoriaFigures>& figures) {
    const double reference = figures.front().total_seconds;
    std::vector<TableRow> rows;
    for (const VictoriaFigures& f : figures) {
      rows.push_back({f.name,
                      {fmt::format("{:.2f} m", f.gps_rmse), fmt::format("{:.2f} m", f.gps_median),
                       fmt::format("{:.2f} m", f.gps_max),
                       fmt::format("{}", f.gps_fixes), fmt::format("{}", f.landmarks), fmt::format("{}", f.steps),
                       format_duration(1e-6 * f.mean_step_us),
                       f.median_step_us >= 0.0 ? format_duration(1e-6 * f.median_step_us) : "-",
                       f.final_max_step_us >= 0.0 ? format_duration(1e-6 * f.final_max_step_us) : "-",
                       format_duration(f.total_seconds), fmt::format("{:.2f}", reference / f.total_seconds)}});
    }
    fmt::print("\n");
    print_table({title, "GPS RMSE (SE2)", "GPS median", "GPS max", "fixes", "landmarks", "steps", "time/step mean",
                 "median", "last 5 %", "total", "row 1/this"},
                rows);
  };
  print_figures(fmt::format("Victoria Park, first {} scans", mrpt_steps), on_prefix);
  fmt::print("\ntime ratio MRPT / ekfslam over the same {} scans: {:.2f} (ekfslam's map management), {:.2f} "
             "(MRPT's map management)\n",
             mrpt_steps, on_prefix[0].total_seconds / on_prefix[1].total_seconds,
             on_prefix[0].total_seconds / on_prefix[2].total_seconds);
#if COMPARE_MRPT_HAS_VICTORIA_PIPELINE
  fmt::print("time ratio MRPT / ekfslam victoria pipeline (the `ekfslam victoria` run) over the same {} scans: "
             "{:.2f}\n",
             mrpt_steps, on_prefix[0].total_seconds / on_prefix.back().total_seconds);
#endif
  if (!on_all.empty()) print_figures(fmt::format("Victoria Park, all {} scans (ekfslam only)", input.steps.size()), on_all);
  return 0;
}

}  // namespace ekfslam::mrpt_comparison
