// `ekfslam mrclam`: EKF-SLAM on one robot of UTIAS MRCLAM, against Vicon ground truth.

#include <fmt/format.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "ekfslam/pipelines/mrclam/mrclam_slam.hpp"
#include "planar_report.hpp"

namespace ekfslam::app {
namespace {

struct MrclamOptions {
  std::string dataset = std::string(EKFSLAM_DATASETS_DIR) + "/mrclam/MRCLAM_Dataset6";
  int robot = 1;
  std::string association = "known";
  std::string calibration = "others";
  std::string out = "out/mrclam";
};

void run_mrclam(const MrclamOptions& options) {
  const MrclamDataset dataset = read_mrclam_dataset(options.dataset);
  pipelines::MrclamSlamOptions slam;
  slam.association = pipelines::parse_mrclam_association(options.association);
  std::vector<int> calibration_robots;
  if (options.calibration == "others") {
    for (int r = 1; r <= kMrclamRobotCount; ++r) {
      if (r != options.robot) calibration_robots.push_back(r);
    }
  } else if (options.calibration == "all") {
    for (int r = 1; r <= kMrclamRobotCount; ++r) calibration_robots.push_back(r);
  } else if (options.calibration != "default") {
    throw std::invalid_argument(fmt::format("--calibration '{}': use others, all or default", options.calibration));
  }
  if (!calibration_robots.empty()) slam.noise = pipelines::calibrate_mrclam_noise(dataset, calibration_robots);
  slam.progress = [](double fraction) { fmt::print(stderr, "\rmrclam: {:3.0f} %", 100.0 * fraction); };
  const pipelines::MrclamSlamResult result = pipelines::run_mrclam_slam(dataset, options.robot, slam);
  fmt::print(stderr, "\rmrclam: 100 %\n");

  PlanarRun run;
  run.title = fmt::format("MRCLAM {} robot {}: EKF-SLAM, {} association",
                          std::filesystem::path(options.dataset).filename().string(), options.robot,
                          options.association);
  run.times = result.times;
  run.poses = result.poses;
  run.reference_times = result.truth_times;
  run.reference_poses = result.truth_poses;
  run.reference_label = "Vicon";
  run.dead_reckoning = pipelines::mrclam_dead_reckoning(dataset, options.robot, result.times);
  run.nees = result.nees;
  Eigen::Matrix2Xd map_estimate(2, 0), map_truth(2, 0);
  for (const auto& l : result.landmarks) {
    LandmarkRecord record{l.id, l.mean, l.covariance, std::nullopt};
    record.truth = l.has_truth ? std::optional<Eigen::VectorXd>(l.truth)
                               : std::optional<Eigen::VectorXd>(Eigen::Vector2d::Constant(std::nan("")));
    run.landmarks.push_back(record);
    if (l.has_truth) {
      map_estimate.conservativeResize(2, map_estimate.cols() + 1);
      map_truth.conservativeResize(2, map_truth.cols() + 1);
      map_estimate.col(map_estimate.cols() - 1) = l.mean;
      map_truth.col(map_truth.cols() - 1) = l.truth;
    }
  }
  for (const auto& l : dataset.landmarks) run.true_landmarks.push_back(l.position);
  const std::filesystem::path out(options.out);
  PlanarRunFigures figures = write_planar_run(out, run);
  const LandmarkMapError map_error = landmark_map_error(map_estimate, map_truth, AlignmentMode::kNone);
  nlohmann::json summary = figures.json;
  summary["command"] = "mrclam";
  summary["dataset"] = options.dataset;
  summary["robot"] = options.robot;
  summary["association"] = options.association;
  summary["calibration_robots"] = calibration_robots;
  summary["noise_model"] = {{"range_bias0", slam.noise.range_bias0},
                            {"range_bias_slope", slam.noise.range_bias_slope},
                            {"range_sigma0", slam.noise.range_sigma0},
                            {"range_sigma_slope", slam.noise.range_sigma_slope},
                            {"bearing_sigma", slam.noise.bearing_sigma},
                            {"speed_noise_density", slam.noise.speed_noise_density},
                            {"turn_rate_noise_density", slam.noise.turn_rate_noise_density}};
  summary["landmark_error_m"] = statistics_json(map_error.statistics);
  summary["landmarks_mapped"] = result.landmarks.size();
  summary["readings"] = result.readings;
  summary["updates"] = result.updates;
  summary["rejected"] = result.rejected;
  summary["removed"] = result.removed;
  summary["robot_sightings_dropped"] = result.stream_counts.robot_sightings;
  summary["unknown_barcode_sightings_dropped"] = result.stream_counts.unknown_sightings;
  if (slam.association != pipelines::MrclamAssociation::kKnown) {
    summary["associated_readings"] = result.associated_readings;
    summary["wrong_associations"] = result.wrong_associations;
    summary["wrong_association_fraction"] =
        result.associated_readings > 0
            ? static_cast<double>(result.wrong_associations) / static_cast<double>(result.associated_readings)
            : 0.0;
  }
  summary["filter_seconds"] = result.filter_seconds;
  summary["events"] = result.events;
  std::ofstream(out / "summary.json") << summary.dump(2) << "\n";

  fmt::print("mrclam: robot {}, {} association, {} events, {} readings ({} rejected), {} landmarks\n",
             options.robot, options.association, result.events, result.readings, result.rejected,
             result.landmarks.size());
  fmt::print("  ATE RMSE        {:.4f} m (SE2-aligned {:.4f} m; dead reckoning {:.3f} m)\n",
             figures.ate.statistics.rmse, figures.ate_aligned.statistics.rmse,
             figures.dead_reckoning_ate.statistics.rmse);
  fmt::print("  landmark RMSE   {:.4f} m over {} landmarks\n", map_error.statistics.rmse, map_error.statistics.count);
  fmt::print("  pose NEES       mean {:.2f}, {:.1f} % of the time inside the 95 % band\n", figures.nees_mean,
             100.0 * figures.nees_fraction_in_band);
  if (slam.association != pipelines::MrclamAssociation::kKnown) {
    fmt::print("  associations    {} wrong of {} ({:.2f} %)\n", result.wrong_associations,
               result.associated_readings,
               result.associated_readings > 0 ? 100.0 * static_cast<double>(result.wrong_associations) /
                                                    static_cast<double>(result.associated_readings)
                                              : 0.0);
  }
  fmt::print("  filter time     {:.3f} s ({:.2f} us per event)\n", result.filter_seconds,
             1e6 * result.filter_seconds / static_cast<double>(result.events));
  fmt::print("  wrote {}/{{trajectory.tum, reference.tum, dead_reckoning.tum, landmarks.csv, landmarks.ply, summary.json, map.svg, errors.svg, nees.svg}}\n",
             options.out);
}

}  // namespace

void register_mrclam_command(CLI::App& app) {
  auto options = std::make_shared<MrclamOptions>();
  auto* cmd = app.add_subcommand("mrclam", "EKF-SLAM on one robot of UTIAS MRCLAM against Vicon ground truth");
  cmd->add_option("--dataset", options->dataset, "MRCLAM dataset folder")->capture_default_str();
  cmd->add_option("--robot", options->robot, "Robot 1..5")->capture_default_str()->check(CLI::Range(1, 5));
  cmd->add_option("--association", options->association, "known | nn | jcbb")
      ->capture_default_str()->check(CLI::IsMember({"known", "nn", "jcbb"}));
  cmd->add_option("--calibration", options->calibration,
                  "Noise model fitted on: others (the other robots, default), all, or default (built-in)")
      ->capture_default_str()->check(CLI::IsMember({"others", "all", "default"}));
  cmd->add_option("--out", options->out, "Output folder")->capture_default_str();
  cmd->callback([options] { run_mrclam(*options); });
}

}  // namespace ekfslam::app
