// --mode mrpt-demo: MRPT's own kf-slam demo log (simulated by MRPT's simul-landmarks:
// 70 landmarks, 250 steps, a 180-degree 6 m sensor that reads landmark ids).
//
// The rawlog holds SF_0, act_0, SF_1, act_1, ... (the simulator writes the observation
// at pose i, then the noisy odometry from pose i to pose i+1). MRPT's reader,
// CRawlog::readActionObservationPair, skips SF_0 and returns (act_k, SF_{k+1}): the
// state after step k is the pose of ground-truth row k+1.

#include <fmt/format.h>

#include <fstream>
#include <sstream>
#include <stdexcept>

#include <mrpt/config/CConfigFile.h>
#include <mrpt/io/CFileGZInputStream.h>
#include <mrpt/obs/CRawlog.h>
#include <mrpt/serialization/CArchive.h>

#include "comparison.hpp"
#include "ekfslam/core/angles.hpp"

namespace ekfslam::mrpt_comparison {
namespace {

std::vector<std::vector<double>> read_numeric_rows(const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) throw std::runtime_error(fmt::format("{}: cannot open file", file.string()));
  std::vector<std::vector<double>> rows;
  std::string line;
  while (std::getline(in, line)) {
    const auto first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos || line[first] == '%' || line[first] == '#') continue;
    std::istringstream fields(line);
    std::vector<double> row;
    double value = 0.0;
    while (fields >> value) row.push_back(value);
    rows.push_back(std::move(row));
  }
  return rows;
}

}  // namespace

int run_mrpt_demo_mode(const CommonOptions& options) {
  const std::filesystem::path root = options.datasets / "mrpt";
  const std::filesystem::path rawlog = root / "datasets" / "kf-slam_demo.rawlog";
  const std::filesystem::path ini_file =
      options.mrpt_config.empty() ? root / "config_files" / "kf-slam" / "EKF-SLAM_test_2d.ini"
                                  : std::filesystem::path(options.mrpt_config);

  // ---- Input: the rawlog, read by MRPT ----
  std::vector<MrptPair> pairs;
  {
    mrpt::io::CFileGZInputStream file(rawlog.string());
    auto archive = mrpt::serialization::archiveFrom(file);
    std::size_t entry = 0;
    mrpt::obs::CActionCollection::Ptr action;
    mrpt::obs::CSensoryFrame::Ptr frame;
    while (mrpt::obs::CRawlog::readActionObservationPair(archive, action, frame, entry)) {
      pairs.push_back({action, frame});
      if (options.max_steps > 0 && static_cast<long>(pairs.size()) >= options.max_steps) break;
    }
  }
  if (pairs.empty()) throw std::runtime_error(fmt::format("{}: no action/observation pairs", rawlog.string()));
  std::vector<Step> steps;
  steps.reserve(pairs.size());
  std::size_t readings = 0;
  for (const auto& p : pairs) {
    steps.push_back(step_from_mrpt(*p.action, *p.frame));
    readings += steps.back().readings.size();
  }

  // ---- Ground truth ----
  std::map<std::int64_t, Eigen::Vector2d> true_landmarks;
  for (const auto& row : read_numeric_rows(root / "datasets" / "kf-slam_demo_ground_truth.txt")) {
    if (row.size() < 7) throw std::runtime_error("kf-slam_demo_ground_truth.txt: a row with fewer than 7 columns");
    true_landmarks[static_cast<std::int64_t>(std::llround(row[6]))] = Eigen::Vector2d(row[0], row[1]);
  }
  std::vector<Eigen::Vector3d> true_path;
  for (const auto& row : read_numeric_rows(root / "datasets" / "kf-slam_demo_ground_truth_robot_path.txt")) {
    if (row.size() != 6) throw std::runtime_error("kf-slam_demo_ground_truth_robot_path.txt: a row without 6 columns");
    true_path.emplace_back(row[0], row[1], row[3]);
  }
  if (true_path.size() < steps.size() + 1) {
    throw std::runtime_error(fmt::format("ground-truth path has {} rows for {} steps", true_path.size(), steps.size()));
  }
  const std::vector<Eigen::Vector3d> truth_at_steps(true_path.begin() + 1, true_path.begin() + 1 + static_cast<std::ptrdiff_t>(steps.size()));

  // ---- The same noise for both ----
  mrpt::config::CConfigFile ini(ini_file.string());
  MrptFilterOptions mrpt_options;
  mrpt_options.ini = &ini;
  mrpt_options.initial_pose = Eigen::Vector3d::Zero();
  if (!options.kf_method.empty()) mrpt_options.kf_method = options.kf_method;
  const MrptNoise noise = mrpt_noise(mrpt_options);
  EkfslamFilterOptions ekf_options;
  ekf_options.sigma_range = noise.std_sensor_range;
  ekf_options.sigma_bearing = noise.std_sensor_yaw;
  ekf_options.stds_no_odometry = noise.stds_no_odometry;
  ekf_options.initial_pose = Eigen::Vector3d::Zero();

  fmt::print("mrpt-demo: {} ({} steps, {} readings, {} true landmarks), config {}\n", rawlog.string(), steps.size(),
             readings, true_landmarks.size(), ini_file.filename().string());
  fmt::print("  sensor on robot (x, y, yaw) = ({}, {}, {}), max range {} m, field of view {:.0f} deg\n",
             steps.front().sensor_mount.x(), steps.front().sensor_mount.y(), steps.front().sensor_mount.z(),
             steps.front().max_range, rad_to_deg(steps.front().field_of_view));
  fmt::print("  sensor noise: std_sensor_range {:.6g} m, std_sensor_yaw {:.6g} rad ({:.4g} deg); KF method {}\n",
             noise.std_sensor_range, noise.std_sensor_yaw, rad_to_deg(noise.std_sensor_yaw), noise.kf_method);
  fmt::print("  odometry: CActionRobotMovement2D Gaussian, first step std (x, y, phi) = ({:.4g} m, {:.4g} m, {:.4g} deg)\n",
             std::sqrt(steps.front().increment_covariance(0, 0)), std::sqrt(steps.front().increment_covariance(1, 1)),
             rad_to_deg(std::sqrt(steps.front().increment_covariance(2, 2))));

  // ---- Run both (best of `repeat` for the timing; the estimates are deterministic) ----
  FilterRun mrpt_run, ekf_run;
  for (int r = 0; r < std::max(1, options.repeat); ++r) {
    FilterRun m = run_mrpt(pairs, mrpt_options);
    FilterRun e = run_ekfslam(steps, ekf_options);
    if (r == 0 || m.total_seconds < mrpt_run.total_seconds) mrpt_run = std::move(m);
    if (r == 0 || e.total_seconds < ekf_run.total_seconds) ekf_run = std::move(e);
  }

  const MapErrors mrpt_map = landmark_errors(mrpt_run.landmarks, true_landmarks);
  const MapErrors ekf_map = landmark_errors(ekf_run.landmarks, true_landmarks);
  const AteResult mrpt_ate = planar_ate(truth_at_steps, mrpt_run.poses);
  const AteResult ekf_ate = planar_ate(truth_at_steps, ekf_run.poses);
  auto final_error = [&](const FilterRun& run) {
    return (run.poses.back().head<2>() - truth_at_steps.back().head<2>()).norm();
  };
  const double mrpt_us = mean_microseconds(mrpt_run.step_seconds);
  const double ekf_us = mean_microseconds(ekf_run.step_seconds);
  const double mrpt_median = median_microseconds(mrpt_run.step_seconds);
  const double ekf_median = median_microseconds(ekf_run.step_seconds);

  auto m4 = [](double v) { return fmt::format("{:.4f} m", v); };
  auto m6 = [](double v) { return fmt::format("{:.6f} m", v); };
  std::vector<TableRow> rows = {
      {"mean landmark error (kf-slam app's figure)", {m6(mrpt_map.statistics.mean), m6(ekf_map.statistics.mean), ""}},
      {"landmark RMSE", {m6(mrpt_map.statistics.rmse), m6(ekf_map.statistics.rmse), ""}},
      {"max landmark error", {m6(mrpt_map.statistics.max), m6(ekf_map.statistics.max), ""}},
      {"landmarks mapped (with ground truth)",
       {fmt::format("{} ({})", mrpt_run.landmarks.size(), mrpt_map.matched),
        fmt::format("{} ({})", ekf_run.landmarks.size(), ekf_map.matched), ""}},
      {"robot path ATE RMSE (no alignment)", {m4(mrpt_ate.statistics.rmse), m4(ekf_ate.statistics.rmse), ""}},
      {"robot path max error", {m4(mrpt_ate.statistics.max), m4(ekf_ate.statistics.max), ""}},
      {"final position error", {m4(final_error(mrpt_run)), m4(final_error(ekf_run)), ""}},
      {"time per step, mean",
       {format_duration(1e-6 * mrpt_us), format_duration(1e-6 * ekf_us), fmt::format("{:.1f}x", mrpt_us / ekf_us)}},
      {"time per step, median",
       {format_duration(1e-6 * mrpt_median), format_duration(1e-6 * ekf_median),
        fmt::format("{:.1f}x", mrpt_median / ekf_median)}},
      {"filter time, whole log",
       {format_duration(mrpt_run.total_seconds), format_duration(ekf_run.total_seconds),
        fmt::format("{:.1f}x", mrpt_run.total_seconds / ekf_run.total_seconds)}},
  };
  fmt::print("\n");
  print_table({"kf-slam_demo.rawlog", "MRPT CRangeBearingKFSLAM2D", "ekfslam RangeBearingSlam", "MRPT/ekfslam"}, rows);
  fmt::print("\nMRPT vs ekfslam estimates: max position difference {:.3g} m, max heading difference {:.3g} rad, "
             "max landmark difference {:.3g} m; ekfslam gate rejections {}\n",
             max_pose_difference(mrpt_run.poses, ekf_run.poses), max_heading_difference(mrpt_run.poses, ekf_run.poses),
             max_landmark_difference(mrpt_run.landmarks, ekf_run.landmarks), ekf_run.rejected);
  fmt::print("time ratio (MRPT / ekfslam, whole log): {:.2f}; timing best of {} run(s)\n",
             mrpt_run.total_seconds / ekf_run.total_seconds, std::max(1, options.repeat));
  return 0;
}

}  // namespace ekfslam::mrpt_comparison
