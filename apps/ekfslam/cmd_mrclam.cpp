// `ekfslam mrclam`: EKF-SLAM on one robot of UTIAS MRCLAM, against Vicon ground truth.

#include <cmath>
#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <filesystem>
#include <fstream>
#include <limits>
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
  bool table = false;
  double ambiguity_ratio = 0.0;
  double max_init_range = std::numeric_limits<double>::infinity();
  double fusion_gate = 1.0;
  bool withheld_not_tentative = false;
  int seldom_seen_exempt = 0;
  bool seed_surveyed_map = false;
  int hypotheses = 50;
  int hypothesis_branching = 3;
  double new_landmark_cost = 50.0;
  double merge_distance = 0.01;
  bool correlated_likelihood = false;
  bool joint_likelihood = true;
  double abstain_ratio = 0.0;
  int refine_rounds = 5;
  double refine_abstain_ratio = 10.0;
  double refine_merge_distance = 0.05;
  int refine_flip_sweeps = 1;
  int refine_visit_flip_sweeps = 0;
  bool refine_from_barcodes = false;
  bool refine_shared_offsets = false;
  double refine_odometry_variance_scale = 1.0;
  double refine_reading_variance_scale = 1.0;
  double refine_odometry_huber = 0.0;
  double refine_ambiguity_ratio = 30.0;
  int refine_ambiguity_span = 3;
  bool score_barcode_hypothesis = false;
  int fusion_gate_recent = 0;
  double delayed_init_heading_sigma = 0.05;
  double delayed_init_max_seconds = 30.0;
  bool replace_provisional = true;
  double replacement_correction = 0.2;
};

// associations.csv: every landmark reading, the landmark it went to and whether that
// counts as a wrong association (MrclamAssociationRecord).
void write_association_log(const std::filesystem::path& path, const pipelines::MrclamSlamResult& result) {
  std::ofstream file(path);
  file << "time,barcode_subject,landmark,landmark_label,started_landmark,wrong,withheld\n";
  for (const auto& r : result.association_log) {
    file << fmt::format("{:.3f},{},{},{},{},{},{}\n", r.time, r.subject, r.landmark, r.landmark_label,
                        r.started_landmark ? 1 : 0, r.wrong ? 1 : 0, r.withheld ? 1 : 0);
  }
}

double fused_share(const pipelines::MrclamSlamResult& result) {
  return result.readings > 0
             ? static_cast<double>(result.associated_readings) / static_cast<double>(result.readings)
             : 0.0;
}

void apply_unknown_options(const MrclamOptions& options, pipelines::MrclamSlamOptions& slam) {
  slam.ambiguity_likelihood_ratio = options.ambiguity_ratio;
  slam.max_initialization_range = options.max_init_range;
  slam.fusion_gate_probability = options.fusion_gate;
  slam.withheld_to_tentative = !options.withheld_not_tentative;
  slam.seldom_seen_exempt_detections = options.seldom_seen_exempt;
  slam.seed_surveyed_map = options.seed_surveyed_map;
  slam.hypotheses = options.hypotheses;
  slam.hypothesis_branching = options.hypothesis_branching;
  slam.new_landmark_cost = options.new_landmark_cost;
  slam.hypothesis_merge_distance = options.merge_distance;
  slam.hypothesis_correlated_likelihood = options.correlated_likelihood;
  slam.hypothesis_joint_likelihood = options.joint_likelihood;
  slam.hypothesis_abstain_ratio = options.abstain_ratio;
  slam.refinement_rounds = options.refine_rounds;
  slam.refinement_abstain_ratio = options.refine_abstain_ratio;
  slam.refinement_merge_distance = options.refine_merge_distance;
  slam.refinement_flip_sweeps = options.refine_flip_sweeps;
  slam.refinement_visit_flip_sweeps = options.refine_visit_flip_sweeps;
  slam.refinement_from_barcodes = options.refine_from_barcodes;
  slam.refinement_shared_offsets = options.refine_shared_offsets;
  slam.refinement_odometry_variance_scale = options.refine_odometry_variance_scale;
  slam.refinement_reading_variance_scale = options.refine_reading_variance_scale;
  slam.refinement_odometry_huber = options.refine_odometry_huber;
  slam.refinement_ambiguity_ratio = options.refine_ambiguity_ratio;
  slam.refinement_ambiguity_span_segments = options.refine_ambiguity_span;
  slam.score_barcode_hypothesis = options.score_barcode_hypothesis;
  slam.fusion_gate_recent_scans = options.fusion_gate_recent;
  slam.delayed_initialization_heading_sigma = options.delayed_init_heading_sigma;
  slam.delayed_initialization_max_seconds = options.delayed_init_max_seconds;
  slam.replace_provisional_landmarks = options.replace_provisional;
  slam.provisional_replacement_correction = options.replacement_correction;
}

void add_diagnostics(const pipelines::MrclamSlamResult& result, nlohmann::json& entry) {
  entry["withheld_readings"] = result.withheld_readings;
  entry["fused_share_of_readings"] = fused_share(result);
  entry["running_wrong_barcode_mapped"] = result.running_wrong_barcode_mapped;
  entry["running_wrong_barcode_unmapped"] = result.running_wrong_barcode_unmapped;
  entry["median_nis_running_right"] = result.median_nis_running_right;
  entry["median_nis_running_wrong"] = result.median_nis_running_wrong;
  if (!std::isnan(result.best_hypothesis_cost)) entry["best_hypothesis_cost"] = result.best_hypothesis_cost;
  if (!std::isnan(result.barcode_hypothesis_cost)) entry["barcode_hypothesis_cost"] = result.barcode_hypothesis_cost;
  if (result.refinement_rounds > 0) {
    nlohmann::json refinement;
    refinement["rounds"] = result.refinement_rounds;
    refinement["labels_changed_per_round"] = result.refinement_changed;
    refinement["smoother_cost_per_round"] = result.refinement_cost;
    refinement["smoother_odometry_cost_per_round"] = result.refinement_odometry_cost;
    refinement["smoother_reading_cost_per_round"] = result.refinement_reading_cost;
    refinement["paired_readings_per_round"] = result.refinement_paired;
    refinement["scans"] = result.refinement_scans;
    refinement["ambiguous_held"] = result.refinement_ambiguous_held;
    refinement["ambiguity_alternatives_tried"] = result.refinement_ambiguity_alternatives_tried;
    refinement["landmarks_merged"] = result.refinement_merged;
    refinement["landmarks_dropped"] = result.refinement_dropped;
    refinement["flips_tried"] = result.refinement_flips_tried;
    refinement["flips_kept"] = result.refinement_flips_kept;
    refinement["visit_flips_tried"] = result.refinement_visit_flips_tried;
    refinement["visit_flips_kept"] = result.refinement_visit_flips_kept;
    refinement["online_associated_readings"] = result.online_associated_readings;
    refinement["online_wrong_associations"] = result.online_wrong_associations;
    refinement["online_wrong_fraction"] =
        result.online_associated_readings > 0
            ? static_cast<double>(result.online_wrong_associations) / static_cast<double>(result.online_associated_readings)
            : 0.0;
    refinement["online_withheld_readings"] = result.online_withheld_readings;
    refinement["online_duplicate_landmarks"] = result.online_duplicate_landmarks;
    if (result.online_estimates_at_truth.size() == result.truth_poses.size() && !result.truth_poses.empty()) {
      refinement["online_ate_aligned_rmse"] = pipelines::mrclam_ate_rmse(result, result.online_estimates_at_truth, true);
      refinement["online_ate_rmse"] = pipelines::mrclam_ate_rmse(result, result.online_estimates_at_truth, false);
    }
    entry["refinement"] = refinement;
  }
}


double wrong_fraction(const pipelines::MrclamSlamResult& result) {
  return result.associated_readings > 0
             ? static_cast<double>(result.wrong_associations) / static_cast<double>(result.associated_readings)
             : 0.0;
}

// --table: every robot with known, nn and jcbb association (each calibrated on the
// other four), the unknown runs against the known run of the same robot.
void run_association_table(const MrclamOptions& options) {
  const MrclamDataset dataset = read_mrclam_dataset(options.dataset);
  nlohmann::json rows = nlohmann::json::array();
  fmt::print("MRCLAM {}: unknown association against known, every robot calibrated on the other four\n",
             std::filesystem::path(options.dataset).filename().string());
  fmt::print("wrong = readings fused into a mapped landmark whose majority barcode differs from the reading's\n");
  fmt::print("ratio = unknown / known ATE of the same robot (aligned; raw in brackets)\n\n");
  fmt::print("fused = readings fused into mapped landmarks / all landmark readings\n\n");
  fmt::print("{:>5} | {:>14} | {:^52} | {:^52}\n", "", "known", "nn", "jcbb");
  fmt::print("{:>5} | {:>14} | {:>14} {:>13} {:>7} {:>5} {:>9} | {:>14} {:>13} {:>7} {:>5} {:>9}\n", "robot",
             "ATE al / raw", "ATE al / raw", "ratio", "wrong", "fused", "lm (dup)", "ATE al / raw", "ratio",
             "wrong", "fused", "lm (dup)");
  std::array<double, 3> mean_aligned{}, mean_ratio{};
  std::array<double, 3> max_wrong{}, max_ratio{};
  std::vector<std::string> known_lines;
  const std::array<pipelines::MrclamAssociation, 3> methods = {
      pipelines::MrclamAssociation::kKnown, pipelines::MrclamAssociation::kNearestNeighbour,
      pipelines::MrclamAssociation::kJcbb};
  for (int robot = 1; robot <= kMrclamRobotCount; ++robot) {
    pipelines::MrclamSlamOptions slam;
    slam.noise = pipelines::calibrate_mrclam_noise(dataset, pipelines::mrclam_other_robots(robot));
    apply_unknown_options(options, slam);
    std::array<pipelines::MrclamRunMetrics, 3> metrics;
    std::string line = fmt::format("{:>5} |", robot);
    nlohmann::json row = {{"robot", robot}};
    for (std::size_t m = 0; m < methods.size(); ++m) {
      fmt::print(stderr, "\nmrclam --table: robot {}, {}      ", robot, pipelines::to_string(methods[m]));
      slam.association = methods[m];
      const pipelines::MrclamSlamResult result = pipelines::run_mrclam_slam(dataset, robot, slam);
      metrics[m] = pipelines::mrclam_metrics(result);
      const auto& f = metrics[m];
      nlohmann::json entry = {{"ate_rmse_m", f.ate_rmse},
                              {"ate_se2_aligned_rmse_m", f.ate_aligned_rmse},
                              {"landmark_rmse_m", f.landmark_rmse},
                              {"landmark_aligned_rmse_m", f.landmark_aligned_rmse},
                              {"landmarks_mapped", result.landmarks.size()},
                              {"pose_nees_fraction_in_95_band", f.nees_fraction_in_band},
                              {"readings", result.readings},
                              {"rejected", result.rejected},
                              {"filter_seconds", result.filter_seconds}};
      mean_aligned[m] += f.ate_aligned_rmse / kMrclamRobotCount;
      if (m == 0) {
        line += fmt::format(" {:>6.3f} / {:>5.3f} |", f.ate_aligned_rmse, f.ate_rmse);
        known_lines.push_back(fmt::format("{:>5} | ATE aligned / raw {:.3f} / {:.3f} m, landmarks aligned / raw "
                                          "{:.3f} / {:.3f} m, NEES in band {:.2f}, delayed {}",
                                          robot, f.ate_aligned_rmse, f.ate_rmse, f.landmark_aligned_rmse,
                                          f.landmark_rmse, f.nees_fraction_in_band,
                                          result.delayed_initializations));
      } else {
        const double ratio = f.ate_aligned_rmse / metrics[0].ate_aligned_rmse;
        const double raw_ratio = f.ate_rmse / metrics[0].ate_rmse;
        const double wrong = wrong_fraction(result);
        mean_ratio[m] += ratio / kMrclamRobotCount;
        max_ratio[m] = std::max(max_ratio[m], ratio);
        max_wrong[m] = std::max(max_wrong[m], wrong);
        entry["associated_readings"] = result.associated_readings;
        entry["wrong_associations"] = result.wrong_associations;
        entry["wrong_association_fraction"] = wrong;
        add_diagnostics(result, entry);
        entry["duplicate_landmarks"] = result.duplicate_landmarks;
        entry["landmarks_removed"] = result.removed;
        entry["ate_ratio_to_known_aligned"] = ratio;
        entry["ate_ratio_to_known_raw"] = raw_ratio;
        line += fmt::format(" {:>6.3f} / {:>5.3f} {:>5.2f} ({:>4.2f}) {:>6.2f}% {:>4.0f}% {:>4} ({}) |",
                            f.ate_aligned_rmse, f.ate_rmse, ratio, raw_ratio, 100.0 * wrong,
                            100.0 * fused_share(result), result.landmarks.size(), result.duplicate_landmarks);
      }
      row[pipelines::to_string(methods[m])] = entry;
    }
    fmt::print(stderr, "\r");
    fmt::print("{}\n", line);
    rows.push_back(row);
  }
  fmt::print("{:>5} | {:>6.3f}         | {:>6.3f} mean ratio {:.2f}, max ratio {:.2f}, max wrong {:.2f} % | {:>6.3f} "
             "mean ratio {:.2f}, max ratio {:.2f}, max wrong {:.2f} %\n",
             "mean", mean_aligned[0], mean_aligned[1], mean_ratio[1], max_ratio[1], 100.0 * max_wrong[1],
             mean_aligned[2], mean_ratio[2], max_ratio[2], 100.0 * max_wrong[2]);
  fmt::print("\nknown association:\n");
  for (const auto& known_line : known_lines) fmt::print("{}\n", known_line);
  const std::filesystem::path out(options.out);
  std::filesystem::create_directories(out);
  nlohmann::json summary = {{"command", "mrclam --table"},
                            {"dataset", options.dataset},
                            {"wrong_association_definition",
                             "a reading fused into a mapped landmark whose label (the majority barcode of all "
                             "readings the landmark received, tentative and fused) differs from the reading's "
                             "barcode; fraction = wrong / readings fused into mapped landmarks"},
                            {"robots", rows}};
  std::ofstream(out / "association_table.json") << summary.dump(2) << "\n";
  fmt::print("wrote {}\n", (out / "association_table.json").string());
}

void run_mrclam(const MrclamOptions& options) {
  if (options.table) {
    run_association_table(options);
    return;
  }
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
  apply_unknown_options(options, slam);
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
  const pipelines::MrclamNoiseModel& nm = slam.noise;
  summary["noise_model"] = {{"range_bias0", nm.range_bias0},
                            {"range_scale", nm.range_scale},
                            {"range_bearing_coeff", nm.range_bearing_coeff},
                            {"range_sigma0", nm.range_sigma0},
                            {"range_sigma_slope", nm.range_sigma_slope},
                            {"bearing_bias0", nm.bearing_bias0},
                            {"bearing_bias2", nm.bearing_bias2},
                            {"bearing_sigma", nm.bearing_sigma},
                            {"outlier_fraction", nm.outlier_fraction},
                            {"odometry_latency", nm.odometry_latency},
                            {"speed_scale", nm.speed_scale},
                            {"turn_rate_scale", nm.turn_rate_scale},
                            {"speed_noise_floor", nm.speed_noise_floor},
                            {"speed_noise_per_v2", nm.speed_noise_per_v2},
                            {"speed_noise_per_w2", nm.speed_noise_per_w2},
                            {"turn_noise_floor", nm.turn_noise_floor},
                            {"turn_noise_per_v2", nm.turn_noise_per_v2},
                            {"turn_noise_per_w2", nm.turn_noise_per_w2}};
  // The yardstick: the same filter localising against the surveyed map.
  const pipelines::MrclamRunMetrics slam_metrics = pipelines::mrclam_metrics(result);
  const pipelines::MrclamRunMetrics localization =
      pipelines::mrclam_metrics(pipelines::run_mrclam_localization(dataset, options.robot, slam));
  summary["landmark_error_aligned_rmse_m"] = slam_metrics.landmark_aligned_rmse;
  summary["localization_with_true_map"] = {{"ate_rmse_m", localization.ate_rmse},
                                           {"ate_se2_aligned_rmse_m", localization.ate_aligned_rmse},
                                           {"pose_nees_mean", localization.nees_mean},
                                           {"pose_nees_fraction_in_95_band", localization.nees_fraction_in_band}};
  const double corrected_dead_reckoning = pipelines::mrclam_ate_rmse(
      result, pipelines::mrclam_dead_reckoning(dataset, options.robot, result.truth_times, &slam.noise));
  summary["corrected_dead_reckoning_ate_rmse_m"] = corrected_dead_reckoning;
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
    summary["wrong_association_fraction"] = wrong_fraction(result);
    summary["wrong_association_definition"] =
        "a reading fused into a mapped landmark whose label (the majority barcode of all readings the landmark "
        "received, tentative and fused) differs from the reading's barcode; fraction = wrong / associated_readings";
    summary["duplicate_landmarks"] = result.duplicate_landmarks;
    add_diagnostics(result, summary);
    write_association_log(out / "associations.csv", result);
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
  fmt::print("  landmark RMSE   {:.4f} m over {} landmarks (moved by the trajectory's SE2 alignment {:.4f} m)\n",
             map_error.statistics.rmse, map_error.statistics.count, slam_metrics.landmark_aligned_rmse);
  fmt::print("  localisation with the true map: ATE RMSE {:.4f} m (SE2-aligned {:.4f} m), NEES {:.1f} % in band\n",
             localization.ate_rmse, localization.ate_aligned_rmse, 100.0 * localization.nees_fraction_in_band);
  fmt::print("  dead reckoning with the corrected odometry: ATE RMSE {:.3f} m\n", corrected_dead_reckoning);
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
  fmt::print("  wrote {}/{{trajectory.tum, reference.tum, dead_reckoning.tum, landmarks.csv, landmarks.ply, summary.json, "
             "map.svg, errors.svg, nees.svg{}}}\n",
             options.out, slam.association != pipelines::MrclamAssociation::kKnown ? ", associations.csv" : "");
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
  cmd->add_flag("--table", options->table,
                "Run every robot with known, nn and jcbb association and print the per-robot table "
                "(wrong associations, ATE against known); writes OUT/association_table.json");
  cmd->add_option("--ambiguity-ratio", options->ambiguity_ratio,
                  "Unknown association, single filter (--hypotheses 1): fuse a pairing only if no other landmark is at least 1/ratio as "
                  "likely (0 = fuse every pairing)")
      ->capture_default_str();
  cmd->add_option("--max-init-range", options->max_init_range,
                  "Unknown association, single filter (--hypotheses 1): readings beyond this range [m] do not found landmarks")
      ->capture_default_str();
  cmd->add_option("--fusion-gate", options->fusion_gate,
                  "Unknown association, single filter (--hypotheses 1): fuse a paired reading only within this chi-square probability "
                  "(1 = off); the others count as detections and go to the tentative stage")
      ->capture_default_str();
  cmd->add_flag("--withheld-not-tentative", options->withheld_not_tentative,
                "Unknown association, single filter (--hypotheses 1): readings held back by --fusion-gate do not go to the tentative stage");
  cmd->add_option("--fusion-gate-recent", options->fusion_gate_recent,
                  "Unknown association, single filter (--hypotheses 1): --fusion-gate applies only to landmarks fused within this many "
                  "scans (0 = always)")
      ->capture_default_str();
  cmd->add_option("--seldom-seen-exempt", options->seldom_seen_exempt,
                  "Unknown association, single filter (--hypotheses 1): landmarks with this many detections are never removed as seldom "
                  "seen (0 = none)")
      ->capture_default_str();
  cmd->add_option("--hypotheses", options->hypotheses,
                  "Unknown association: beam width of the multiple-hypothesis association (1 = single filter)")
      ->capture_default_str();
  cmd->add_option("--hypothesis-branching", options->hypothesis_branching,
                  "Unknown association: assignments each hypothesis proposes per scan")
      ->capture_default_str();
  cmd->add_option("--new-landmark-cost", options->new_landmark_cost,
                  "Unknown association (--hypotheses): -2 log prior odds of a new landmark against a mapped one")
      ->capture_default_str();
  cmd->add_option("--merge-distance", options->merge_distance,
                  "Unknown association (--hypotheses): merge hypotheses whose states differ by at most this in every "
                  "element [m, rad] (0 = never)")
      ->capture_default_str();
  cmd->add_flag("--correlated-likelihood", options->correlated_likelihood,
                "Unknown association (--hypotheses): score pairings with the correlated-error noise the update uses");
  cmd->add_flag("--joint-likelihood,!--no-joint-likelihood", options->joint_likelihood,
                "Unknown association (--hypotheses): score a scan's pairings jointly (the shared pose error counted "
                "once), re-ranking three times as many proposals (default on; --no-joint-likelihood sums one-reading "
                "terms, the scoring before stop 14)");
  cmd->add_option("--abstain-ratio", options->abstain_ratio,
                  "Unknown association (--hypotheses): hold back a reading when another proposal pairs it with another "
                  "mapped landmark within this likelihood ratio (0 = off)")
      ->capture_default_str();
  cmd->add_option("--refine-rounds", options->refine_rounds,
                  "Unknown association (--hypotheses > 1): rounds of association refinement over the whole log "
                  "after the beam (smooth every pose and landmark, pair every reading again, chain flipping; 0 = "
                  "off); the result is a run with the refined labels, the beam's figures are in summary.json's "
                  "refinement block")
      ->capture_default_str();
  cmd->add_option("--refine-abstain-ratio", options->refine_abstain_ratio,
                  "Association refinement: pair a reading only when the runner-up is this many times less likely "
                  "(others are held)")
      ->capture_default_str();
  cmd->add_option("--refine-flip-sweeps", options->refine_flip_sweeps,
                  "Association refinement: sweeps of chain flipping (swap two neighbours' labels over a track, "
                  "keep the swap if the re-fitted window is cheaper; 0 = off)")
      ->capture_default_str();
  cmd->add_option("--refine-visit-flip-sweeps", options->refine_visit_flip_sweeps,
                  "Association refinement: sweeps of chain flipping over whole visits of a cluster, judged by the "
                  "whole log re-smoothed (0 = off)")
      ->capture_default_str();
  cmd->add_flag("--refine-shared-offsets", options->refine_shared_offsets,
                "Association refinement: model the camera's correlated errors as offsets shared by a landmark's "
                "readings close in time");
  cmd->add_flag("--refine-from-barcodes", options->refine_from_barcodes,
                "Association refinement, diagnostic: start from the barcode labels and the surveyed map instead "
                "of the beam's");
  cmd->add_option("--refine-odometry-variance-scale", options->refine_odometry_variance_scale,
                  "Association refinement: factor on the odometry's noise covariance in the smoother (1 = the "
                  "filter's)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--refine-reading-variance-scale", options->refine_reading_variance_scale,
                  "Association refinement: factor on the readings' noise covariance in the smoother and the pairing "
                  "(1 = the filter's)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--refine-odometry-huber", options->refine_odometry_huber,
                  "Association refinement: Huber threshold (sigmas) on the odometry factors of the smoother, so a "
                  "slip is charged linearly (0 = plain least squares)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--refine-ambiguity-ratio", options->refine_ambiguity_ratio,
                  "Association refinement: after the last round, hold every reading that a relabelling of its track "
                  "within this likelihood ratio of the result labels otherwise (0 = off)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--refine-ambiguity-span", options->refine_ambiguity_span,
                  "Association refinement, ambiguity sweep: split each track where the landmark's neighbours in the "
                  "image change and try runs of up to this many segments (0 = whole tracks)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--refine-merge-distance", options->refine_merge_distance,
                  "Association refinement: landmarks closer than this (m) are merged")
      ->capture_default_str();
  cmd->add_flag("--score-barcode-hypothesis", options->score_barcode_hypothesis,
                "Unknown association (--hypotheses), diagnostic: also score the hypothesis that follows the "
                "barcodes (summary.json: barcode_hypothesis_cost against best_hypothesis_cost)");
  cmd->add_flag("--seed-surveyed-map", options->seed_surveyed_map,
                "Unknown association, single filter (--hypotheses 1), diagnostic: start the map from the surveyed landmarks (separates the "
                "association from the map building)");
  cmd->add_option("--delayed-init-heading-sigma", options->delayed_init_heading_sigma,
                  "Known association: landmarks first seen while the heading std exceeds this (rad) are "
                  "held (--no-replace-provisional) or placed provisionally (0 = off)")
      ->capture_default_str();
  cmd->add_option("--delayed-init-max-seconds", options->delayed_init_max_seconds,
                  "Known association: longest hold of a delayed landmark (s)")
      ->capture_default_str();
  cmd->add_flag("--replace-provisional,!--no-replace-provisional", options->replace_provisional,
                "Known association, with --delayed-init-heading-sigma: place such landmarks at once and "
                "place them again if the next loop closure turns the heading by more than the threshold "
                "(default on; --no-replace-provisional holds them instead)");
  cmd->add_option("--replacement-correction", options->replacement_correction,
                  "Known association, --replace-provisional: summed heading correction (rad) that triggers "
                  "the re-placement")
      ->capture_default_str();
  cmd->callback([options] { run_mrclam(*options); });
}

}  // namespace ekfslam::app
