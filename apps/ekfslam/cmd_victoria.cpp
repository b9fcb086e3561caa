// `ekfslam victoria`: EKF-SLAM with unknown association over the whole Victoria Park
// data set, evaluated against GPS after SE(2) alignment.

#include <fmt/format.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "ekfslam/eval/alignment.hpp"
#include "ekfslam/pipelines/victoria/victoria_evaluation.hpp"
#include "ekfslam/pipelines/victoria/victoria_slam.hpp"
#include "ekfslam/plot/svg_figure.hpp"
#include "planar_report.hpp"

namespace ekfslam::app {
namespace {

struct VictoriaOptions {
  std::string dataset = std::string(EKFSLAM_DATASETS_DIR) + "/victoria_park";
  std::string association = "jcbb";
  std::string filter = "compressed";
  std::string out = "out/victoria";
  pipelines::VictoriaSlamOptions slam;
};

void run_victoria(VictoriaOptions options) {
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  const VictoriaParkData data = read_victoria_park(options.dataset);
  const double read_seconds = std::chrono::duration<double>(Clock::now() - start).count();
  options.slam.association = options.association == "nn"
                                 ? pipelines::AssociationMethod::kNearestNeighbour
                                 : pipelines::AssociationMethod::kJcbb;
  options.slam.filter = options.filter == "full" ? pipelines::VictoriaFilter::kFull
                                                 : pipelines::VictoriaFilter::kCompressed;
  options.slam.progress = [](double f) { fmt::print(stderr, "\rvictoria: {:3.0f} %", 100.0 * f); };
  const pipelines::VictoriaSlamResult result = pipelines::run_victoria_slam(data, options.slam);
  const double wall_seconds = std::chrono::duration<double>(Clock::now() - start).count();
  fmt::print(stderr, "\rvictoria: 100 %\n");

  // The filter's positions at the GPS fixes, SE(2)-aligned onto the fixes.
  const pipelines::GpsEvaluation gps_eval = pipelines::evaluate_against_gps(
      result.gps_times, result.gps_positions, result.estimate_at_gps);
  const Alignment& alignment = gps_eval.alignment;
  const pipelines::GpsEvaluation dead_eval = pipelines::evaluate_against_gps(
      result.gps_times, result.gps_positions, result.dead_reckoning_at_gps);

  // Everything drawn in the GPS frame.
  PlanarRun run;
  run.title = fmt::format("Victoria Park: EKF-SLAM ({} filter), {} association, {} landmarks",
                          result.filter_name, options.association, result.landmark_means.size());
  const double angle = std::atan2(alignment.rotation(1, 0), alignment.rotation(0, 0));
  run.times = result.times;
  for (const auto& p : result.poses) {
    const Eigen::Vector3d q = alignment.apply(Eigen::Vector3d(p.x(), p.y(), 0.0));
    run.poses.emplace_back(q.x(), q.y(), p.z() + angle);
  }
  const double dead_angle =
      std::atan2(dead_eval.alignment.rotation(1, 0), dead_eval.alignment.rotation(0, 0));
  for (const auto& p : result.dead_reckoning) {
    const Eigen::Vector3d q = dead_eval.alignment.apply(Eigen::Vector3d(p.x(), p.y(), 0.0));
    run.dead_reckoning.emplace_back(q.x(), q.y(), p.z() + dead_angle);
  }
  for (std::size_t k = 0; k < result.gps_positions.size(); ++k) {
    if (gps_eval.jump[k]) continue;  // a 141 m spike would squash the map plot
    run.reference_times.push_back(result.gps_times[k]);
    run.reference_poses.emplace_back(result.gps_positions[k].x(), result.gps_positions[k].y(), 0.0);
  }
  run.reference_label = "GPS";
  run.reference_has_heading = false;
  run.evaluate_reference = false;
  const Eigen::Matrix2d R = alignment.rotation.topLeftCorner<2, 2>();
  for (std::size_t i = 0; i < result.landmark_means.size(); ++i) {
    const Eigen::Vector3d q = alignment.apply(
        Eigen::Vector3d(result.landmark_means[i].x(), result.landmark_means[i].y(), 0.0));
    run.landmarks.push_back({result.landmark_ids[i], Eigen::Vector2d(q.head<2>()),
                             R * result.landmark_covariances[i] * R.transpose(), std::nullopt});
  }
  const std::filesystem::path out(options.out);
  write_planar_run(out, run);
  {
    std::ofstream gps_file(out / "gps.csv");
    gps_file << "time,x,y,estimate_x,estimate_y,error,gps_jump\n";
    for (std::size_t k = 0; k < result.gps_positions.size(); ++k) {
      const Eigen::Vector3d a = alignment.apply(
          Eigen::Vector3d(result.estimate_at_gps[k].x(), result.estimate_at_gps[k].y(), 0.0));
      gps_file << fmt::format("{:.3f},{:.3f},{:.3f},{:.3f},{:.3f},{:.3f},{}\n", result.gps_times[k],
                              result.gps_positions[k].x(), result.gps_positions[k].y(), a.x(),
                              a.y(), gps_eval.errors[k], gps_eval.jump[k] ? 1 : 0);
    }
  }
  {
    plot::TimeSeriesPlotData errors;
    errors.title = "Position error against GPS (SE(2)-aligned; GPS jumps left out)";
    errors.x_label = "time [s]";
    errors.y_label = "error [m]";
    std::vector<double> slam_errors, dead_errors;
    for (std::size_t k = 0; k < gps_eval.errors.size(); ++k) {
      if (gps_eval.jump[k]) continue;
      errors.t.push_back(result.gps_times[k] - result.gps_times.front());
      slam_errors.push_back(gps_eval.errors[k]);
      dead_errors.push_back(dead_eval.errors[k]);
    }
    errors.series = {{"EKF-SLAM", slam_errors}, {"dead reckoning", dead_errors}};
    errors.log_y = true;
    plot::save_time_series_plot(errors, (out / "errors.svg").string());
  }
  const double updates = static_cast<double>(std::max<long>(1, result.updates));
  nlohmann::json summary = {
      {"command", "victoria"},
      {"dataset", options.dataset},
      {"association", options.association},
      {"filter", result.filter_name},
      {"scans", result.scans},
      {"detections", result.detections},
      {"detections_used", result.detections_used},
      {"landmarks", result.landmark_means.size()},
      {"updates", result.updates},
      {"initialized", result.initialized},
      {"rejected", result.rejected},
      {"removed", result.removed},
      {"mean_nis_per_update", result.nis_sum / updates},
      {"gps_fixes", result.gps_positions.size()},
      {"gps_jumps_left_out", gps_eval.jumps},
      {"gps_error_se2_aligned_m", statistics_json(gps_eval.kept)},
      {"gps_error_se2_aligned_every_fix_m", statistics_json(gps_eval.all)},
      {"dead_reckoning_gps_error_se2_aligned_m", statistics_json(dead_eval.kept)},
      {"wall_seconds", wall_seconds},
      {"read_seconds", read_seconds},
      {"filter_seconds", result.filter_seconds},
      {"filter_cpu_seconds", result.filter_cpu_seconds},
      {"predict_seconds", result.predict_seconds},
      {"observe_seconds", result.observe_seconds},
      {"association_cpu_seconds", result.association_seconds},
      {"compressed_flushes", result.flushes},
  };
  std::ofstream(out / "summary.json") << summary.dump(2) << "\n";
  fmt::print(
      "victoria: {} scans, {} of {} detections used, {} landmarks, {} association, {} filter\n",
      result.scans, result.detections_used, result.detections, result.landmark_means.size(),
      options.association, result.filter_name);
  fmt::print(
      "  RMSE against GPS (SE2-aligned) {:.3f} m over {} fixes, {} GPS jumps left out ({:.3f} m "
      "over every fix; dead reckoning {:.2f} m)\n",
      gps_eval.kept.rmse, gps_eval.kept.count, gps_eval.jumps, gps_eval.all.rmse,
      dead_eval.kept.rmse);
  fmt::print(
      "  updates {}, new landmarks {}, rejected {}, removed {}, mean NIS {:.2f} (2 if "
      "consistent)\n",
      result.updates, result.initialized, result.rejected, result.removed,
      result.nis_sum / updates);
  fmt::print(
      "  wall time {:.3f} s (reading {:.3f} s, filter {:.3f} s: prediction {:.3f} s, scans {:.3f} "
      "s); filter CPU {:.3f} s\n",
      wall_seconds, read_seconds, result.filter_seconds, result.predict_seconds,
      result.observe_seconds, result.filter_cpu_seconds);
  fmt::print(
      "  wrote {}/{{trajectory.tum, dead_reckoning.tum, gps.csv, landmarks.csv, landmarks.ply, "
      "summary.json, map.svg, errors.svg}}\n",
      options.out);
}

}  // namespace

void register_victoria_command(CLI::App& app) {
  auto options = std::make_shared<VictoriaOptions>();
  auto* cmd = app.add_subcommand("victoria",
                                 "EKF-SLAM with unknown association on Victoria Park, against GPS");
  cmd->add_option("--dataset", options->dataset, "Victoria Park folder")->capture_default_str();
  cmd->add_option("--association", options->association, "nn | jcbb")
      ->capture_default_str()
      ->check(CLI::IsMember({"nn", "jcbb"}));
  cmd->add_option("--filter", options->filter,
                  "compressed (Guivant & Nebot 2001) | full: same estimates, different cost")
      ->capture_default_str()
      ->check(CLI::IsMember({"compressed", "full"}));
  cmd->add_option("--out", options->out, "Output folder")->capture_default_str();
  auto& s = options->slam;
  cmd->add_option("--sigma-speed", s.sigma_speed, "Encoder speed noise [m/s]")
      ->capture_default_str();
  cmd->add_option("--sigma-steering", s.sigma_steering, "Steering noise [rad]")
      ->capture_default_str();
  cmd->add_option("--sigma-range", s.sigma_range, "Tree range noise [m]")->capture_default_str();
  cmd->add_option("--sigma-bearing", s.sigma_bearing, "Tree bearing noise [rad]")
      ->capture_default_str();
  cmd->add_option("--bearing-correction", s.bearing_correction,
                  "Added to every tree bearing [rad] (the extractor's half-ray offset)")
      ->capture_default_str();
  cmd->add_option("--max-range", s.max_range, "Discard detections beyond [m]")
      ->capture_default_str();
  cmd->add_option("--max-radius", s.max_radius, "Discard trunks wider than [m]")
      ->capture_default_str();
  cmd->add_option("--gate", s.gate_probability, "Individual-compatibility gate probability")
      ->capture_default_str();
  cmd->callback([options] { run_victoria(*options); });
}

}  // namespace ekfslam::app
