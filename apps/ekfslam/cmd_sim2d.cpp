// `ekfslam sim2d`: range-bearing EKF-SLAM on the built-in 2D simulator, with every
// figure against ground truth, and `ekfslam consistency`: the Monte-Carlo NEES study.

#include <fmt/format.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "ekfslam/core/angles.hpp"
#include "ekfslam/core/chi_square.hpp"
#include "ekfslam/eval/trajectory_metrics.hpp"
#include "ekfslam/io/landmark_map_io.hpp"
#include "ekfslam/io/trajectory_io.hpp"
#include "ekfslam/models/unicycle.hpp"
#include "ekfslam/pipelines/range_bearing/sim2d_slam.hpp"
#include "ekfslam/plot/svg_figure.hpp"

namespace ekfslam::app {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

Trajectory to_trajectory(const std::vector<double>& times, const std::vector<Eigen::Vector3d>& poses) {
  std::vector<PlanarStampedPose> rows;
  rows.reserve(poses.size());
  for (std::size_t k = 0; k < poses.size(); ++k) {
    rows.push_back({times[k], poses[k].x(), poses[k].y(), poses[k].z()});
  }
  return planar_trajectory(rows);
}

json statistics_json(const ErrorStatistics& s) {
  return {{"rmse", s.rmse}, {"mean", s.mean}, {"median", s.median}, {"std", s.std},
          {"min", s.min},   {"max", s.max},   {"count", s.count}};
}

struct Sim2dOptions {
  sim::Sim2dConfig sim;
  std::string out = "out/sim2d";
  bool batch = false;
  bool joseph = false;
  double field_of_view_deg = 180.0;
};

void run_sim2d(const Sim2dOptions& options) {
  sim::Sim2dConfig sim_config = options.sim;
  sim_config.field_of_view = deg_to_rad(options.field_of_view_deg);
  const sim::Simulation2d simulation = sim::simulate_2d(sim_config);
  pipelines::RangeBearingSlamConfig slam_config = pipelines::matched_slam_config(sim_config);
  slam_config.batch_update = options.batch;
  slam_config.covariance_form =
      options.joseph ? CovarianceUpdateForm::kJoseph : CovarianceUpdateForm::kStandard;
  const pipelines::Sim2dSlamResult result = pipelines::run_sim2d_slam(simulation, slam_config);

  // Dead reckoning on the same odometry, for scale.
  std::vector<Eigen::Vector3d> dead_reckoning;
  Eigen::Vector3d pose = simulation.world.initial_pose;
  for (const auto& step : simulation.steps) {
    pose = models::unicycle_predict(pose, step.odometry, sim_config.dt);
    dead_reckoning.push_back(pose);
  }

  const Trajectory estimate = to_trajectory(result.times, result.estimated_poses);
  const Trajectory truth = to_trajectory(result.times, result.true_poses);
  const Trajectory odometry_only = to_trajectory(result.times, dead_reckoning);
  const AteResult ate_raw = absolute_trajectory_error(truth, estimate, {AlignmentMode::kNone, 0});
  const AteResult ate_se2 = absolute_trajectory_error(truth, estimate, {AlignmentMode::kSE2, 0});
  const AteResult ate_dr = absolute_trajectory_error(truth, odometry_only, {AlignmentMode::kNone, 0});
  const RpeResult rpe = relative_pose_error(truth, estimate, {});

  Eigen::Matrix2Xd map_estimate(2, result.landmarks.size());
  Eigen::Matrix2Xd map_truth(2, result.landmarks.size());
  double predicted_landmark_variance = 0.0;
  for (std::size_t i = 0; i < result.landmarks.size(); ++i) {
    map_estimate.col(static_cast<Eigen::Index>(i)) = result.landmarks[i].mean;
    map_truth.col(static_cast<Eigen::Index>(i)) = result.landmarks[i].truth;
    predicted_landmark_variance += result.landmarks[i].covariance.trace();
  }
  const LandmarkMapError map_error = landmark_map_error(map_estimate, map_truth, AlignmentMode::kNone);
  const double predicted_landmark_rms =
      result.landmarks.empty() ? 0.0 : std::sqrt(predicted_landmark_variance / static_cast<double>(result.landmarks.size()));
  double predicted_position_variance = 0.0;
  for (const auto& P : result.pose_covariances) predicted_position_variance += P.topLeftCorner<2, 2>().trace();
  const double predicted_position_rms =
      std::sqrt(predicted_position_variance / static_cast<double>(result.pose_covariances.size()));

  // One run's NEES against the single-run band (3 dof); NIS mean against 2.
  const double nees_lo = chi_square_quantile(0.025, 3), nees_hi = chi_square_quantile(0.975, 3);
  std::size_t inside = 0;
  double nees_sum = 0.0, nis_sum = 0.0;
  std::size_t nis_count = 0;
  for (std::size_t k = 0; k < result.pose_nees.size(); ++k) {
    inside += (result.pose_nees[k] >= nees_lo && result.pose_nees[k] <= nees_hi) ? 1 : 0;
    nees_sum += result.pose_nees[k];
    if (!std::isnan(result.mean_nis[k])) {
      nis_sum += result.mean_nis[k];
      ++nis_count;
    }
  }
  const double steps = static_cast<double>(result.pose_nees.size());

  fs::create_directories(options.out);
  const fs::path out(options.out);
  write_tum_trajectory(out / "trajectory.tum", estimate);
  write_tum_trajectory(out / "groundtruth.tum", truth);
  write_tum_trajectory(out / "dead_reckoning.tum", odometry_only);
  std::vector<LandmarkRecord> records;
  for (const auto& l : result.landmarks) records.push_back({l.id, l.mean, l.covariance, l.truth});
  write_landmarks_csv(out / "landmarks.csv", records);
  write_landmarks_ply(out / "landmarks.ply", records);

  plot::MapPlotData map;
  map.title = fmt::format("sim2d seed {}: EKF-SLAM, {} steps", sim_config.seed, sim_config.steps);
  for (const auto& p : result.estimated_poses) map.estimated_path.push_back(p.head<2>());
  for (const auto& p : result.true_poses) map.true_path.push_back(p.head<2>());
  for (const auto& l : result.landmarks) {
    map.landmark_means.push_back(l.mean);
    map.landmark_covariances.push_back(l.covariance);
  }
  map.true_landmarks = simulation.world.landmarks;
  plot::save_map_plot(map, (out / "map.svg").string());
  plot::TimeSeriesPlotData nees_plot;
  nees_plot.title = "Pose NEES (3 dof) with its 95 % band";
  nees_plot.x_label = "time [s]";
  nees_plot.y_label = "NEES";
  nees_plot.t = result.times;
  nees_plot.series = {{"pose NEES", result.pose_nees}};
  nees_plot.band_lower = nees_lo;
  nees_plot.band_upper = nees_hi;
  nees_plot.band_label = "95 % chi-square band";
  nees_plot.log_y = true;
  plot::save_time_series_plot(nees_plot, (out / "nees.svg").string());
  plot::TimeSeriesPlotData error_plot;
  error_plot.title = "Position error against ground truth";
  error_plot.x_label = "time [s]";
  error_plot.y_label = "error [m]";
  error_plot.t = result.times;
  error_plot.series = {{"EKF-SLAM", ate_raw.errors}, {"dead reckoning", ate_dr.errors}};
  plot::save_time_series_plot(error_plot, (out / "errors.svg").string());

  const json summary = {
      {"command", "sim2d"},
      {"seed", sim_config.seed},
      {"steps", sim_config.steps},
      {"landmarks_in_world", sim_config.landmark_count},
      {"landmarks_mapped", result.landmarks.size()},
      {"readings", result.readings},
      {"updates", result.updates},
      {"rejected", result.rejected},
      {"outliers_injected", result.outliers},
      {"ate_m", statistics_json(ate_raw.statistics)},
      {"ate_se2_aligned_m", statistics_json(ate_se2.statistics)},
      {"dead_reckoning_ate_m", statistics_json(ate_dr.statistics)},
      {"rpe_translation_m", statistics_json(rpe.translation)},
      {"rpe_rotation_deg", statistics_json(rpe.rotation_deg)},
      {"landmark_error_m", statistics_json(map_error.statistics)},
      {"predicted_position_sigma_rms_m", predicted_position_rms},
      {"predicted_landmark_sigma_rms_m", predicted_landmark_rms},
      {"pose_nees_mean", nees_sum / steps},
      {"pose_nees_fraction_in_95_band", static_cast<double>(inside) / steps},
      {"nis_mean", nis_count > 0 ? nis_sum / static_cast<double>(nis_count) : 0.0},
      {"filter_ms_per_step", 1e3 * result.filter_seconds / steps},
  };
  std::ofstream(out / "summary.json") << summary.dump(2) << "\n";

  fmt::print("sim2d: seed {}, {} steps, {} of {} landmarks mapped, {} readings ({} rejected, {} outliers injected)\n",
             sim_config.seed, sim_config.steps, result.landmarks.size(), sim_config.landmark_count,
             result.readings, result.rejected, result.outliers);
  fmt::print("  ATE RMSE          {:.4f} m  (SE2-aligned {:.4f} m; dead reckoning {:.3f} m)\n",
             ate_raw.statistics.rmse, ate_se2.statistics.rmse, ate_dr.statistics.rmse);
  fmt::print("  filter position sigma (RMS over steps) {:.4f} m\n", predicted_position_rms);
  fmt::print("  RPE (1 step)      {:.4f} m, {:.4f} deg RMSE\n", rpe.translation.rmse, rpe.rotation_deg.rmse);
  fmt::print("  landmark RMSE     {:.4f} m  (filter sigma RMS {:.4f} m)\n", map_error.statistics.rmse,
             predicted_landmark_rms);
  fmt::print("  pose NEES mean    {:.3f} (3 expected), {:.1f} % of steps in the 95 % band\n",
             nees_sum / steps, 100.0 * static_cast<double>(inside) / steps);
  fmt::print("  NIS mean          {:.3f} (2 expected)\n",
             nis_count > 0 ? nis_sum / static_cast<double>(nis_count) : 0.0);
  fmt::print("  filter time       {:.3f} ms per step\n", 1e3 * result.filter_seconds / steps);
  fmt::print("  wrote {}/{{trajectory.tum, groundtruth.tum, dead_reckoning.tum, landmarks.csv, landmarks.ply, summary.json, map.svg, nees.svg, errors.svg}}\n",
             options.out);
}

struct ConsistencyOptions {
  sim::Sim2dConfig sim;
  int runs = 50;
  std::string out = "out/consistency";
};

void run_consistency(const ConsistencyOptions& options) {
  fmt::print(stderr, "consistency: {} Monte-Carlo runs of {} steps ...\n", options.runs, options.sim.steps);
  const pipelines::ConsistencyStudy study = pipelines::run_consistency_study(options.sim, options.runs);
  const auto& r = study.report;
  fmt::print("consistency: {} runs x {} steps, seeds {}..{}\n", study.runs, study.steps, options.sim.seed,
             options.sim.seed + static_cast<std::uint64_t>(study.runs) - 1);
  fmt::print("  averaged pose NEES inside the 95 % band [{:.3f}, {:.3f}] at {:.1f} % of steps\n",
             study.nees_band.lower, study.nees_band.upper, 100.0 * r.fraction_inside);
  fmt::print("  above the band (over-confident) {} steps, below {} steps; first step above: {}\n", r.above,
             r.below, r.first_step_above < 0 ? std::string("none") : std::to_string(r.first_step_above + 1));
  fmt::print("  largest NEES / upper bound {:.2f}, final averaged NEES {:.3f}\n", r.max_ratio_to_upper,
             r.final_value);
  if (r.lasting_exit_step >= 0) {
    fmt::print("  lasting exit above the band from step {} (t = {:.1f} s): 90 % of later steps are above\n",
               r.lasting_exit_step + 1, static_cast<double>(r.lasting_exit_step + 1) * options.sim.dt);
  } else {
    fmt::print("  no lasting exit from the band\n");
  }
  std::string deciles;
  for (double f : r.decile_fraction_inside) deciles += fmt::format(" {:.0f}%", 100.0 * f);
  fmt::print("  inside the band per tenth of the run:{}\n", deciles);
  fmt::print("  mean ATE RMSE over runs {:.4f} m\n", study.mean_ate_rmse);

  fs::create_directories(options.out);
  const fs::path out(options.out);
  {
    std::ofstream csv(out / "nees.csv");
    csv << "step,time,average_nees,average_nis,band_lower,band_upper\n";
    for (std::size_t k = 0; k < study.average_nees.size(); ++k) {
      csv << fmt::format("{},{:.3f},{:.6f},{:.6f},{:.6f},{:.6f}\n", k + 1, static_cast<double>(k + 1) * options.sim.dt,
                         study.average_nees[k], study.average_nis[k], study.nees_band.lower,
                         study.nees_band.upper);
    }
  }
  plot::TimeSeriesPlotData plot_data;
  plot_data.title = fmt::format("Average pose NEES over {} runs", study.runs);
  plot_data.x_label = "time [s]";
  plot_data.y_label = "average NEES";
  for (std::size_t k = 0; k < study.average_nees.size(); ++k) plot_data.t.push_back(static_cast<double>(k + 1) * options.sim.dt);
  plot_data.series = {{"average NEES (3 dof)", study.average_nees}};
  plot_data.band_lower = study.nees_band.lower;
  plot_data.band_upper = study.nees_band.upper;
  plot_data.band_label = "95 % band";
  plot_data.log_y = true;
  plot::save_time_series_plot(plot_data, (out / "nees.svg").string());
  const json summary = {{"command", "consistency"},
                        {"runs", study.runs},
                        {"steps", study.steps},
                        {"first_seed", options.sim.seed},
                        {"band_lower", study.nees_band.lower},
                        {"band_upper", study.nees_band.upper},
                        {"fraction_inside", r.fraction_inside},
                        {"steps_above", r.above},
                        {"steps_below", r.below},
                        {"first_step_above", r.first_step_above < 0 ? json(nullptr) : json(r.first_step_above + 1)},
                        {"max_ratio_to_upper", r.max_ratio_to_upper},
                        {"lasting_exit_step", r.lasting_exit_step < 0 ? json(nullptr) : json(r.lasting_exit_step + 1)},
                        {"decile_fraction_inside", r.decile_fraction_inside},
                        {"final_average_nees", r.final_value},
                        {"mean_ate_rmse_m", study.mean_ate_rmse}};
  std::ofstream(out / "summary.json") << summary.dump(2) << "\n";
  fmt::print("  wrote {}/{{nees.csv, nees.svg, summary.json}}\n", options.out);
}

void add_sim_options(CLI::App* cmd, sim::Sim2dConfig& c) {
  cmd->add_option("--seed", c.seed, "Random seed of the simulation")->capture_default_str();
  cmd->add_option("--steps", c.steps, "Number of 0.1 s steps")->capture_default_str()->check(CLI::PositiveNumber);
  cmd->add_option("--landmarks", c.landmark_count, "Landmarks in the world")->capture_default_str();
  cmd->add_option("--outliers", c.outlier_probability, "Probability a reading is garbage")
      ->capture_default_str()->check(CLI::Range(0.0, 0.99));
  cmd->add_option("--max-range", c.max_range, "Sensor range [m]")->capture_default_str();
  cmd->add_option("--sigma-range", c.sigma_range, "Range noise [m]")->capture_default_str();
  cmd->add_option("--sigma-bearing", c.sigma_bearing, "Bearing noise [rad]")->capture_default_str();
  cmd->add_option("--sigma-speed", c.sigma_speed, "Odometry speed noise [m/s]")->capture_default_str();
  cmd->add_option("--sigma-turn-rate", c.sigma_turn_rate, "Odometry turn-rate noise [rad/s]")->capture_default_str();
}

}  // namespace

void register_sim2d_command(CLI::App& app) {
  auto options = std::make_shared<Sim2dOptions>();
  auto* cmd = app.add_subcommand("sim2d", "Range-bearing EKF-SLAM on the built-in 2D simulator");
  add_sim_options(cmd, options->sim);
  cmd->add_option("--out", options->out, "Output folder")->capture_default_str();
  cmd->add_option("--fov-deg", options->field_of_view_deg, "Sensor field of view [deg]")->capture_default_str();
  cmd->add_flag("--batch", options->batch, "One batched update per scan");
  cmd->add_flag("--joseph", options->joseph, "Joseph-form covariance update");
  cmd->callback([options] { run_sim2d(*options); });

  auto consistency = std::make_shared<ConsistencyOptions>();
  consistency->sim.steps = 500;
  auto* mc = app.add_subcommand("consistency", "Monte-Carlo NEES consistency study on the 2D simulator");
  add_sim_options(mc, consistency->sim);
  mc->add_option("--runs", consistency->runs, "Monte-Carlo runs")->capture_default_str()->check(CLI::PositiveNumber);
  mc->add_option("--out", consistency->out, "Output folder")->capture_default_str();
  mc->callback([consistency] { run_consistency(*consistency); });
}

}  // namespace ekfslam::app
