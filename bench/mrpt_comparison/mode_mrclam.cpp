// --mode mrclam: UTIAS MRCLAM Dataset6 (Leung et al., IJRR 2011), known association.
//
// Per robot K, the noise model is ekfslam's calibrate_mrclam_noise on the other four
// robots (leave one out), as `ekfslam mrclam` does. The input of MRPT is built from
// the same event stream the ekfslam runner (run_mrclam_slam) consumes, with the same
// corrections:
//  - odometry: the stream with odometry shifted by the model's latency; each logged
//    (v, omega) corrected (scale) and held until the next event; between two scans the
//    unicycle steps are composed into one SE(2) increment (ekfslam's unicycle_predict)
//    and its covariance propagated alongside, F Sigma F^T + G diag(q(v, omega) / dt) G^T
//    per event (the runner's process noise, motion-dependent densities q);
//  - each scan (one camera image) becomes one CObservationBearingRange: landmark
//    sightings only (robots dropped), range and bearing corrected by the model, the
//    barcode's subject as landmarkID; sensor at the robot's origin;
//  - MRPT takes one std for range and one for yaw: the model's range sigma at the
//    median corrected range of robot K's sightings, and its bearing sigma.
// The filter starts at the Vicon pose of the first event (MRPT's state is set to it,
// covariance zero). Accuracy with ekfslam's evaluation for every column: ATE RMSE (raw,
// and after the SE(2) alignment of the positions, as the ekfslam mrclam figures) against
// the Vicon at the scan times, landmark RMSE (no alignment) against
// Landmark_Groundtruth.dat.

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <stdexcept>

#include <mrpt/config/CConfigFile.h>

#include "comparison.hpp"
#include "ekfslam/core/angles.hpp"
#include "ekfslam/io/mrclam.hpp"
#include "ekfslam/models/unicycle.hpp"
#include "ekfslam/pipelines/mrclam/mrclam_calibration.hpp"
#include "ekfslam/pipelines/mrclam/mrclam_slam.hpp"

namespace ekfslam::mrpt_comparison {
namespace {

using Clock = std::chrono::steady_clock;

struct MrclamInput {
  std::vector<Step> steps;
  Eigen::Vector3d start_pose = Eigen::Vector3d::Zero();
  double start_time = 0.0;
  double median_range = 0.0;
  std::size_t events = 0;
  std::size_t readings = 0;
  double conversion_seconds = 0.0;
};

MrclamInput mrclam_steps(const MrclamDataset& dataset, int robot, const pipelines::MrclamNoiseModel& noise,
                         const pipelines::MrclamSlamOptions& runner, long max_steps) {
  const auto t0 = Clock::now();
  MrclamEventStream stream = mrclam_event_stream(dataset, robot);
  if (noise.odometry_latency != 0.0) {
    for (auto& e : stream.events) {
      if (e.kind == MrclamEvent::Kind::kOdometry) e.time += noise.odometry_latency;
    }
    std::stable_sort(stream.events.begin(), stream.events.end(),
                     [](const MrclamEvent& a, const MrclamEvent& b) { return a.time < b.time; });
  }
  const PlanarPoseInterpolator truth(dataset.robot(robot).groundtruth, 0.25);
  std::size_t first = 0;
  MrclamInput input;
  for (; first < stream.events.size(); ++first) {
    if (const auto pose = truth.at(stream.events[first].time)) {
      input.start_pose = *pose;
      break;
    }
  }
  if (first == stream.events.size()) throw std::runtime_error(fmt::format("robot {}: no event within the Vicon", robot));
  input.start_time = stream.events[first].time;
  input.events = stream.events.size() - first;

  Eigen::Vector2d velocity = Eigen::Vector2d::Zero();
  Eigen::Vector3d increment = Eigen::Vector3d::Zero();
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  double last_time = input.start_time;
  std::vector<double> ranges;
  for (std::size_t i = first; i < stream.events.size(); ++i) {
    const MrclamEvent& event = stream.events[i];
    const double dt = event.time - last_time;
    last_time = event.time;
    if (dt > 0.0) {
      Eigen::Matrix3d F;
      Eigen::Matrix<double, 3, 2> G;
      increment = models::unicycle_predict(increment, velocity, dt, &F, &G);
      const Eigen::Vector2d variance = noise.odometry_noise_density(velocity) / dt;
      covariance = F * covariance * F.transpose() + G * variance.asDiagonal() * G.transpose();
    }
    if (event.kind == MrclamEvent::Kind::kOdometry) {
      velocity = noise.corrected_odometry(event.odometry);
      continue;
    }
    Step step;
    step.time = event.time;
    step.increment = increment;
    step.increment_covariance = 0.5 * (covariance + covariance.transpose());
    step.sensor_mount = Eigen::Vector3d::Zero();
    // The runner's footprint (6.5 m, 70 deg): MRPT only uses it to pick which
    // landmarks to predict, which does not change a known-association result.
    step.max_range = 6.5;
    step.field_of_view = deg_to_rad(70.0);
    for (const auto& s : event.scan) {
      if (s.is_robot) continue;
      const double bearing = s.range_bearing.y();
      if (std::abs(bearing) > runner.max_abs_bearing) continue;
      // MRPT stores floats: give both filters the same float-rounded numbers.
      const double r = static_cast<float>(noise.corrected_range(s.range_bearing.x(), bearing));
      const double b = static_cast<float>(noise.corrected_bearing(bearing));
      step.readings.push_back({r, b, s.subject});
      ranges.push_back(r);
    }
    if (step.readings.empty()) continue;  // the odometry keeps accumulating into the next scan
    increment.setZero();
    covariance.setZero();
    input.readings += step.readings.size();
    input.steps.push_back(std::move(step));
    if (max_steps > 0 && static_cast<long>(input.steps.size()) >= max_steps) break;
  }
  if (!ranges.empty()) {
    std::nth_element(ranges.begin(), ranges.begin() + static_cast<std::ptrdiff_t>(ranges.size() / 2), ranges.end());
    input.median_range = ranges[ranges.size() / 2];
  }
  input.conversion_seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  return input;
}

struct RobotFigures {
  std::string name;
  double ate_rmse = 0.0;
  double ate_aligned_rmse = 0.0;  ///< after the SE(2) alignment of the positions
  std::size_t ate_poses = 0;
  double landmark_rmse = 0.0;
  std::size_t landmarks = 0;
  std::size_t steps = 0;
  double per_step_us = 0.0;  ///< per scan (MRPT step)
  double total_seconds = 0.0;
  std::string note;
};

/// ATE at the steps' times where the Vicon has a pose (SE(2)-aligned if `aligned`).
std::pair<double, std::size_t> scan_time_ate(const std::vector<double>& times, const std::vector<Eigen::Vector3d>& poses,
                                             const PlanarPoseInterpolator& truth, bool aligned = false) {
  std::vector<Eigen::Vector3d> reference, estimate;
  for (std::size_t k = 0; k < times.size(); ++k) {
    if (const auto p = truth.at(times[k])) {
      reference.push_back(*p);
      estimate.push_back(poses[k]);
    }
  }
  if (reference.empty()) return {0.0, 0};
  return {planar_ate(reference, estimate, aligned ? AlignmentMode::kSE2 : AlignmentMode::kNone).statistics.rmse,
          reference.size()};
}

}  // namespace

int run_mrclam_mode(const CommonOptions& options) {
  const std::filesystem::path directory = options.datasets / "mrclam" / "MRCLAM_Dataset6";
  const MrclamDataset dataset = read_mrclam_dataset(directory);
  std::map<std::int64_t, Eigen::Vector2d> true_landmarks;
  for (const auto& l : dataset.landmarks) true_landmarks[l.subject] = l.position;
  const std::filesystem::path ini_file =
      options.mrpt_config.empty() ? options.datasets / "mrpt" / "config_files" / "kf-slam" / "EKF-SLAM_test_2d.ini"
                                  : std::filesystem::path(options.mrpt_config);
  mrpt::config::CConfigFile ini(ini_file.string());

  std::vector<int> robots;
  if (options.robot > 0) {
    robots.push_back(options.robot);
  } else {
    for (int r = 1; r <= kMrclamRobotCount; ++r) robots.push_back(r);
  }
  fmt::print("mrclam: {}, known association, MRPT config {}\n", directory.string(), ini_file.filename().string());

  std::vector<TableRow> rows;
  struct Sum {
    double ate = 0.0, ate_aligned = 0.0, lm = 0.0, us = 0.0;
    int n = 0;
  };
  std::map<std::string, Sum> sums;
  std::vector<std::string> order;
  for (const int robot : robots) {
    const pipelines::MrclamNoiseModel noise = pipelines::calibrate_mrclam_noise(dataset, pipelines::mrclam_other_robots(robot));
    pipelines::MrclamSlamOptions runner;
    runner.noise = noise;
    runner.association = pipelines::MrclamAssociation::kKnown;
    const MrclamInput input = mrclam_steps(dataset, robot, noise, runner, options.max_steps);
    const PlanarPoseInterpolator truth(dataset.robot(robot).groundtruth, 0.25);
    std::vector<double> step_times;
    for (const Step& s : input.steps) step_times.push_back(s.time);

    MrptFilterOptions mrpt_options;
    mrpt_options.ini = &ini;
    mrpt_options.std_sensor_range = noise.range_sigma(input.median_range);
    mrpt_options.std_sensor_yaw = noise.bearing_sigma;
    mrpt_options.initial_pose = input.start_pose;
    if (!options.kf_method.empty()) mrpt_options.kf_method = options.kf_method;
    const MrptNoise mrpt_noise_used = mrpt_noise(mrpt_options);
    fmt::print("robot {}: {} events -> {} steps, {} readings; model from robots {}: range sigma {:.4f} + {:.4f} r m, "
               "bearing sigma {:.4f} rad, latency {:.3f} s; MRPT std_sensor_range {:.4f} m (at the median range {:.3f} m), "
               "std_sensor_yaw {:.4f} rad; first increment (skipped by MRPT, empty map) {:.3f} m {:.3f} rad\n",
               robot, input.events, input.steps.size(), input.readings,
               fmt::join(pipelines::mrclam_other_robots(robot), ","), noise.range_sigma0, noise.range_sigma_slope,
               noise.bearing_sigma, noise.odometry_latency, mrpt_noise_used.std_sensor_range, input.median_range,
               mrpt_noise_used.std_sensor_yaw,
               input.steps.empty() ? 0.0 : input.steps.front().increment.head<2>().norm(),
               input.steps.empty() ? 0.0 : input.steps.front().increment.z());

    // Check of the conversion: the increments composed from the start against ekfslam's
    // own dead reckoning (latency and scale corrected) at the scan times.
    {
      std::vector<Eigen::Vector3d> composed;
      Eigen::Vector3d pose = input.start_pose;
      for (const Step& s : input.steps) composed.push_back(pose = compose_se2(pose, s.increment));
      const std::vector<Eigen::Vector3d> dead = pipelines::mrclam_dead_reckoning(dataset, robot, step_times, &noise);
      fmt::print("  increments composed vs ekfslam's dead reckoning: max difference {:.2g} m, {:.2g} rad; "
                 "dead-reckoning ATE {:.3f} m\n",
                 max_pose_difference(composed, dead), max_heading_difference(composed, dead),
                 scan_time_ate(step_times, dead, truth).first);
    }

    // MRPT fed the increments as they are loses the motion before the first scan (no
    // prediction while its map is empty); the columns below start both filters from
    // the dead-reckoned pose at the first scan instead (fold_first_increment).
    double unfolded_ate = 0.0;
    {
      std::vector<MrptPair> unfolded;
      for (const Step& s : input.steps) unfolded.push_back(step_to_mrpt(s));
      unfolded_ate = scan_time_ate(step_times, run_mrpt(unfolded, mrpt_options).poses, truth).first;
    }
    std::vector<Step> steps = input.steps;
    Eigen::Vector3d initial_pose = input.start_pose;
    Eigen::Matrix3d initial_covariance = Eigen::Matrix3d::Zero();
    fold_first_increment(steps, initial_pose, initial_covariance);
    mrpt_options.initial_pose = initial_pose;
    mrpt_options.initial_covariance = initial_covariance;

    std::vector<MrptPair> pairs;
    const auto c0 = Clock::now();
    for (const Step& s : steps) pairs.push_back(step_to_mrpt(s));
    const double to_mrpt_seconds = std::chrono::duration<double>(Clock::now() - c0).count();

    FilterRun mrpt_run, same_run;
    for (int r = 0; r < std::max(1, options.repeat); ++r) {
      FilterRun m = run_mrpt(pairs, mrpt_options);
      EkfslamFilterOptions ekf;
      ekf.sigma_range = mrpt_noise_used.std_sensor_range;
      ekf.sigma_bearing = mrpt_noise_used.std_sensor_yaw;
      ekf.stds_no_odometry = mrpt_noise_used.stds_no_odometry;
      ekf.initial_pose = initial_pose;
      ekf.initial_covariance = initial_covariance;
      FilterRun e = run_ekfslam(steps, ekf);
      if (r == 0 || m.total_seconds < mrpt_run.total_seconds) mrpt_run = std::move(m);
      if (r == 0 || e.total_seconds < same_run.total_seconds) same_run = std::move(e);
    }

    std::vector<RobotFigures> figures;
    for (const FilterRun* run : {&mrpt_run, &same_run}) {
      RobotFigures f;
      f.name = run == &mrpt_run ? "MRPT (increments, constant noise)" : "ekfslam, MRPT's input";
      std::tie(f.ate_rmse, f.ate_poses) = scan_time_ate(step_times, run->poses, truth);
      f.ate_aligned_rmse = scan_time_ate(step_times, run->poses, truth, true).first;
      const MapErrors map = landmark_errors(run->landmarks, true_landmarks);
      f.landmark_rmse = map.statistics.rmse;
      f.landmarks = map.matched;
      f.steps = run->step_seconds.size();
      f.per_step_us = mean_microseconds(run->step_seconds);
      f.total_seconds = run->total_seconds;
      figures.push_back(f);
    }
    {
      // The same filter with no gate at all, as MRPT: the pose difference left is rounding.
      EkfslamFilterOptions ekf;
      ekf.sigma_range = mrpt_noise_used.std_sensor_range;
      ekf.sigma_bearing = mrpt_noise_used.std_sensor_yaw;
      ekf.initial_pose = initial_pose;
      ekf.initial_covariance = initial_covariance;
      ekf.fuse_everything = true;
      const FilterRun ungated = run_ekfslam(steps, ekf);
      figures[1].note = fmt::format("{} readings beyond chi2 69 refused; max |diff| to MRPT {:.2g} m (every reading "
                                    "fused: {:.2g} m, ATE {:.4f} m)",
                                    same_run.rejected, max_pose_difference(mrpt_run.poses, same_run.poses),
                                    max_pose_difference(mrpt_run.poses, ungated.poses),
                                    scan_time_ate(step_times, ungated.poses, truth).first);
    }

    // ekfslam's own runner (its noise model per reading, gate, robust and iterated
    // updates, prediction at every event). Full runs only: it has no step limit.
    if (options.max_steps <= 0) {
      pipelines::MrclamSlamResult result;
      double best = 1e300;
      for (int r = 0; r < std::max(1, options.repeat); ++r) {
        pipelines::MrclamSlamResult attempt = pipelines::run_mrclam_slam(dataset, robot, runner);
        if (attempt.filter_seconds < best) {
          best = attempt.filter_seconds;
          result = std::move(attempt);
        }
      }
      // Its pose at each scan time (the last record at that time: a scan is recorded
      // after its update).
      std::map<double, Eigen::Vector3d> at_time;
      for (std::size_t k = 0; k < result.times.size(); ++k) at_time[result.times[k]] = result.poses[k];
      std::vector<double> times;
      std::vector<Eigen::Vector3d> poses;
      for (const double t : step_times) {
        const auto it = at_time.find(t);
        if (it == at_time.end()) continue;
        times.push_back(t);
        poses.push_back(it->second);
      }
      RobotFigures f;
      f.name = "ekfslam run_mrclam_slam";
      std::tie(f.ate_rmse, f.ate_poses) = scan_time_ate(times, poses, truth);
      f.ate_aligned_rmse = scan_time_ate(times, poses, truth, true).first;
      std::map<std::int64_t, Eigen::Vector2d> landmarks;
      for (const auto& l : result.landmarks) landmarks[l.subject] = l.mean;
      const MapErrors map = landmark_errors(landmarks, true_landmarks);
      f.landmark_rmse = map.statistics.rmse;
      f.landmarks = map.matched;
      f.steps = input.steps.size();
      f.per_step_us = 1e6 * result.filter_seconds / static_cast<double>(std::max<std::size_t>(1, input.steps.size()));
      f.total_seconds = result.filter_seconds;
      const auto [all_ate, all_n] = scan_time_ate(result.times, result.poses, truth);
      f.note = fmt::format("{} events, {:.2f} us/event; ATE over all {} records {:.4f} m; {} rejected",
                           result.events, 1e6 * result.filter_seconds / static_cast<double>(std::max<std::size_t>(1, result.events)),
                           all_n, all_ate, result.rejected);
      figures.push_back(f);
    }
    figures[0].note = fmt::format("first increment not folded: ATE {:.4f} m; input built in {} + {} (MRPT objects)",
                                  unfolded_ate, format_duration(input.conversion_seconds),
                                  format_duration(to_mrpt_seconds));

    const double mrpt_total = figures[0].total_seconds;
    for (const RobotFigures& f : figures) {
      rows.push_back({fmt::format("{}", robot),
                      {f.name, fmt::format("{:.4f} m", f.ate_rmse), fmt::format("{:.4f} m", f.ate_aligned_rmse),
                       fmt::format("{}", f.ate_poses),
                       fmt::format("{:.4f} m", f.landmark_rmse), fmt::format("{}", f.landmarks),
                       fmt::format("{}", f.steps), format_duration(1e-6 * f.per_step_us),
                       format_duration(f.total_seconds), fmt::format("{:.2f}", mrpt_total / f.total_seconds), f.note}});
      if (!sums.contains(f.name)) order.push_back(f.name);
      Sum& s = sums[f.name];
      s.ate += f.ate_rmse;
      s.ate_aligned += f.ate_aligned_rmse;
      s.lm += f.landmark_rmse;
      s.us += f.per_step_us;
      ++s.n;
    }
  }
  if (robots.size() > 1) {
    const double mrpt_us = sums[order.front()].us;
    for (const std::string& name : order) {
      const Sum& s = sums[name];
      const double n = s.n;
      rows.push_back({"mean", {name, fmt::format("{:.4f} m", s.ate / n), fmt::format("{:.4f} m", s.ate_aligned / n), "",
                               fmt::format("{:.4f} m", s.lm / n), "", "",
                               format_duration(1e-6 * s.us / n), "", fmt::format("{:.2f}", mrpt_us / s.us), ""}});
    }
  }
  fmt::print("\n");
  print_table({"robot", "filter", "ATE RMSE", "ATE SE2-aligned", "poses", "landmark RMSE", "landmarks", "steps", "time/step", "total",
               "MRPT/this", "notes"},
              rows, 2, true);
  fmt::print("\nATE at the scan times against the Vicon, raw and after the SE(2) alignment of the positions;\n"
             "landmark RMSE (no alignment) against the survey;\n"
             "time/step = filter time / scans (MRPT steps); MRPT/this = time ratio.\n");
  return 0;
}

}  // namespace ekfslam::mrpt_comparison
