// `ekfslam victoria`: EKF-SLAM with unknown association over the whole Victoria Park
// data set, evaluated against GPS after SE(2) alignment.

#include <fmt/format.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "ekfslam/eval/alignment.hpp"
#include "ekfslam/pipelines/victoria/victoria_slam.hpp"
#include "planar_report.hpp"

namespace ekfslam::app {
namespace {

struct VictoriaOptions {
  std::string dataset = std::string(EKFSLAM_DATASETS_DIR) + "/victoria_park";
  std::string association = "jcbb";
  std::string out = "out/victoria";
  pipelines::VictoriaSlamOptions slam;
};

void run_victoria(VictoriaOptions options) {
  const VictoriaParkData data = read_victoria_park(options.dataset);
  options.slam.association = options.association == "nn" ? pipelines::AssociationMethod::kNearestNeighbour
                                                         : pipelines::AssociationMethod::kJcbb;
  options.slam.progress = [](double f) { fmt::print(stderr, "\rvictoria: {:3.0f} %", 100.0 * f); };
  const pipelines::VictoriaSlamResult result = pipelines::run_victoria_slam(data, options.slam);
  fmt::print(stderr, "\rvictoria: 100 %\n");

  // SE(2) alignment of the filter's positions at the GPS fixes onto the fixes.
  const auto n = static_cast<Eigen::Index>(result.gps_positions.size());
  Eigen::Matrix3Xd estimate(3, n), gps(3, n);
  for (Eigen::Index k = 0; k < n; ++k) {
    estimate.col(k) << result.estimate_at_gps[static_cast<std::size_t>(k)], 0.0;
    gps.col(k) << result.gps_positions[static_cast<std::size_t>(k)], 0.0;
  }
  const Alignment alignment = align_points(estimate, gps, AlignmentMode::kSE2);
  std::vector<double> errors;
  for (Eigen::Index k = 0; k < n; ++k) errors.push_back((alignment.apply(estimate.col(k)) - gps.col(k)).norm());
  const ErrorStatistics gps_error = compute_error_statistics(errors);
  Eigen::Matrix3Xd dead(3, n);
  if (!result.dead_reckoning.empty()) {
    // Dead reckoning at the GPS times: nearest scan time before each fix.
    std::size_t j = 0;
    for (Eigen::Index k = 0; k < n; ++k) {
      while (j + 1 < result.times.size() && result.times[j + 1] <= result.gps_times[static_cast<std::size_t>(k)]) ++j;
      dead.col(k) << result.dead_reckoning[j].head<2>(), 0.0;
    }
  }
  const Alignment dead_alignment = align_points(dead, gps, AlignmentMode::kSE2);
  std::vector<double> dead_errors;
  for (Eigen::Index k = 0; k < n; ++k) dead_errors.push_back((dead_alignment.apply(dead.col(k)) - gps.col(k)).norm());
  const ErrorStatistics dead_error = compute_error_statistics(dead_errors);

  // Everything drawn in the GPS frame.
  PlanarRun run;
  run.title = fmt::format("Victoria Park: EKF-SLAM, {} association, {} landmarks", options.association,
                          result.landmark_means.size());
  const double angle = std::atan2(alignment.rotation(1, 0), alignment.rotation(0, 0));
  run.times = result.times;
  for (const auto& p : result.poses) {
    const Eigen::Vector3d q = alignment.apply(Eigen::Vector3d(p.x(), p.y(), 0.0));
    run.poses.emplace_back(q.x(), q.y(), p.z() + angle);
  }
  for (const auto& p : result.dead_reckoning) {
    const Eigen::Vector3d q = dead_alignment.apply(Eigen::Vector3d(p.x(), p.y(), 0.0));
    run.dead_reckoning.emplace_back(q.x(), q.y(), p.z());
  }
  run.reference_times = result.gps_times;
  for (const auto& g : result.gps_positions) run.reference_poses.emplace_back(g.x(), g.y(), 0.0);
  run.reference_label = "GPS";
  run.reference_has_heading = false;
  run.evaluate_reference = false;
  const Eigen::Matrix2d R = alignment.rotation.topLeftCorner<2, 2>();
  for (std::size_t i = 0; i < result.landmark_means.size(); ++i) {
    const Eigen::Vector3d q =
        alignment.apply(Eigen::Vector3d(result.landmark_means[i].x(), result.landmark_means[i].y(), 0.0));
    run.landmarks.push_back({result.landmark_ids[i], Eigen::Vector2d(q.head<2>()),
                             R * result.landmark_covariances[i] * R.transpose(), std::nullopt});
  }
  const std::filesystem::path out(options.out);
  write_planar_run(out, run);
  {
    std::ofstream gps_file(out / "gps.csv");
    gps_file << "time,x,y,estimate_x,estimate_y,error\n";
    for (Eigen::Index k = 0; k < n; ++k) {
      const Eigen::Vector3d a = alignment.apply(estimate.col(k));
      gps_file << fmt::format("{:.3f},{:.3f},{:.3f},{:.3f},{:.3f},{:.3f}\n", result.gps_times[static_cast<std::size_t>(k)],
                              gps(0, k), gps(1, k), a.x(), a.y(), errors[static_cast<std::size_t>(k)]);
    }
  }
  nlohmann::json summary = {
      {"command", "victoria"},
      {"dataset", options.dataset},
      {"association", options.association},
      {"scans", result.scans},
      {"detections", result.detections},
      {"detections_used", result.detections_used},
      {"landmarks", result.landmark_means.size()},
      {"updates", result.updates},
      {"initialized", result.initialized},
      {"rejected", result.rejected},
      {"removed", result.removed},
      {"gps_error_se2_aligned_m", statistics_json(gps_error)},
      {"dead_reckoning_gps_error_se2_aligned_m", statistics_json(dead_error)},
      {"filter_seconds", result.filter_seconds},
  };
  std::ofstream(out / "summary.json") << summary.dump(2) << "\n";
  fmt::print("victoria: {} scans, {} of {} detections used, {} landmarks, {} association\n", result.scans,
             result.detections_used, result.detections, result.landmark_means.size(), options.association);
  fmt::print("  RMSE against GPS (SE2-aligned) {:.3f} m over {} fixes (dead reckoning {:.2f} m)\n", gps_error.rmse,
             gps_error.count, dead_error.rmse);
  fmt::print("  updates {}, new landmarks {}, rejected {}, removed {}\n", result.updates, result.initialized,
             result.rejected, result.removed);
  fmt::print("  filter time {:.3f} s for the whole data set\n", result.filter_seconds);
  fmt::print("  wrote {}/{{trajectory.tum, dead_reckoning.tum, gps.csv, landmarks.csv, landmarks.ply, summary.json, map.svg}}\n",
             options.out);
}

}  // namespace

void register_victoria_command(CLI::App& app) {
  auto options = std::make_shared<VictoriaOptions>();
  auto* cmd = app.add_subcommand("victoria", "EKF-SLAM with unknown association on Victoria Park, against GPS");
  cmd->add_option("--dataset", options->dataset, "Victoria Park folder")->capture_default_str();
  cmd->add_option("--association", options->association, "nn | jcbb")
      ->capture_default_str()->check(CLI::IsMember({"nn", "jcbb"}));
  cmd->add_option("--out", options->out, "Output folder")->capture_default_str();
  auto& s = options->slam;
  cmd->add_option("--sigma-speed", s.sigma_speed, "Encoder speed noise [m/s]")->capture_default_str();
  cmd->add_option("--sigma-steering", s.sigma_steering, "Steering noise [rad]")->capture_default_str();
  cmd->add_option("--sigma-range", s.sigma_range, "Tree range noise [m]")->capture_default_str();
  cmd->add_option("--sigma-bearing", s.sigma_bearing, "Tree bearing noise [rad]")->capture_default_str();
  cmd->add_option("--max-range", s.max_range, "Discard detections beyond [m]")->capture_default_str();
  cmd->add_option("--max-radius", s.max_radius, "Discard trunks wider than [m]")->capture_default_str();
  cmd->add_option("--gate", s.gate_probability, "Individual-compatibility gate probability")->capture_default_str();
  cmd->callback([options] { run_victoria(*options); });
}

}  // namespace ekfslam::app
