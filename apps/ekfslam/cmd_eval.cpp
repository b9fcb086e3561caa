// `ekfslam eval`: ATE and RPE of an estimated trajectory against ground truth, with
// evo's conventions (association, Umeyama alignment, RPE pairing, statistics), so the
// figures can be compared with evo_ape / evo_rpe directly.

#include <fmt/format.h>

#include <cmath>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <memory>
#include <stdexcept>
#include <string>

#include "commands.hpp"
#include "ekfslam/core/angles.hpp"
#include "ekfslam/eval/trajectory_metrics.hpp"
#include "ekfslam/io/trajectory_io.hpp"

namespace ekfslam::app {
namespace {

using nlohmann::json;

struct EvalOptions {
  std::string reference_file;
  std::string estimate_file;
  std::string format = "tum";
  std::string reference_format;  // empty: same as format
  std::string reference_times_file;
  std::string estimate_times_file;
  std::string alignment = "se3";
  std::size_t align_first_n = 0;
  double delta = 1.0;
  std::string delta_unit = "frames";
  bool all_pairs = false;
  double max_time_difference = 0.01;
  double time_offset = 0.0;
  std::string summary_file;
};

/// A trajectory file and whether its times are real (KITTI without a times file has
/// frame indices only).
struct LoadedTrajectory {
  Trajectory trajectory;
  bool has_times = true;
};

LoadedTrajectory load(const std::string& file, const std::string& format_name,
                      const std::string& times_file) {
  const TrajectoryFormat format = parse_trajectory_format(format_name);
  if (!times_file.empty() && format != TrajectoryFormat::kKitti) {
    throw std::invalid_argument(fmt::format("a times file is for KITTI poses only, not {}", format_name));
  }
  if (format == TrajectoryFormat::kKitti) {
    if (times_file.empty()) return {read_kitti_trajectory(file), false};
    return {read_kitti_trajectory(file, times_file), true};
  }
  return {read_trajectory(file, format), true};
}

json statistics_json(const ErrorStatistics& s) {
  return {{"count", s.count}, {"rmse", s.rmse}, {"mean", s.mean}, {"median", s.median},
          {"std", s.std},     {"min", s.min},   {"max", s.max},   {"sse", s.sse}};
}

void print_statistics(const std::string& title, const ErrorStatistics& s) {
  std::cout << title << "\n"
            << fmt::format("  rmse   {:.6f}\n  mean   {:.6f}\n  median {:.6f}\n  std    {:.6f}\n"
                           "  min    {:.6f}\n  max    {:.6f}\n  sse    {:.6f}\n  count  {}\n",
                           s.rmse, s.mean, s.median, s.std, s.min, s.max, s.sse, s.count);
}

void run_eval(const EvalOptions& options) {
  const std::string reference_format =
      options.reference_format.empty() ? options.format : options.reference_format;
  const LoadedTrajectory reference =
      load(options.reference_file, reference_format, options.reference_times_file);
  const LoadedTrajectory estimate = load(options.estimate_file, options.format, options.estimate_times_file);

  // Frame-index "times" cannot be matched to real ones: without times on both
  // sides, pose i goes with pose i (as evo does for KITTI files).
  AssociatedTrajectories associated;
  json association;
  if (reference.has_times && estimate.has_times) {
    associated = associate_trajectories(reference.trajectory, estimate.trajectory,
                                        {options.max_time_difference, options.time_offset});
    association = {{"method", "time"},
                   {"max_time_difference", options.max_time_difference},
                   {"time_offset", options.time_offset},
                   {"pairs", associated.reference.size()}};
  } else {
    if (reference.trajectory.size() != estimate.trajectory.size()) {
      throw std::invalid_argument(fmt::format(
          "without times (KITTI poses and no times file) the trajectories are matched by index "
          "and must have as many poses: reference {} has {}, estimate {} has {}",
          options.reference_file, reference.trajectory.size(), options.estimate_file,
          estimate.trajectory.size()));
    }
    associated = {reference.trajectory, estimate.trajectory};
    association = {{"method", "index"}, {"pairs", associated.reference.size()}};
  }

  const AlignmentMode alignment = parse_alignment_mode(options.alignment);
  const AteResult ate = absolute_trajectory_error(associated.reference, associated.estimate,
                                                  {alignment, options.align_first_n});
  RpeOptions rpe_options;
  rpe_options.delta = options.delta;
  rpe_options.delta_unit = parse_delta_unit(options.delta_unit);
  rpe_options.all_pairs = options.all_pairs;
  rpe_options.alignment = alignment;  // as evo_rpe -a / -s; only a scale changes RPE
  rpe_options.align_first_n = options.align_first_n;
  const RpeResult rpe = relative_pose_error(associated.reference, associated.estimate, rpe_options);

  const double rotation_deg = rad_to_deg(Eigen::AngleAxisd(ate.alignment.rotation).angle());
  const std::string aligned_on =
      options.align_first_n == 0 ? "all poses" : fmt::format("the first {} poses", options.align_first_n);
  std::cout << fmt::format("reference: {} ({} poses, {})\n", options.reference_file,
                           reference.trajectory.size(), reference_format)
            << fmt::format("estimate:  {} ({} poses, {})\n", options.estimate_file,
                           estimate.trajectory.size(), options.format)
            << (reference.has_times && estimate.has_times
                    ? fmt::format("associated {} pose pairs by time (max difference {} s, offset {} s)\n",
                                  associated.reference.size(), options.max_time_difference,
                                  options.time_offset)
                    : fmt::format("matched {} poses by index\n", associated.reference.size()))
            << fmt::format("alignment: {} on {}: rotation {:.6f} deg, translation [{:.6f}, {:.6f}, {:.6f}], "
                           "scale {:.6f}\n",
                           options.alignment, aligned_on, rotation_deg, ate.alignment.translation.x(),
                           ate.alignment.translation.y(), ate.alignment.translation.z(),
                           ate.alignment.scale);
  print_statistics("ATE, translation part (m):", ate.statistics);
  const std::string rpe_title = fmt::format("delta = {} {}, {} pairs", options.delta, options.delta_unit,
                                            options.all_pairs ? "all" : "consecutive");
  print_statistics(fmt::format("RPE, translation part (m), {}:", rpe_title), rpe.translation);
  print_statistics(fmt::format("RPE, rotation angle (deg), {}:", rpe_title), rpe.rotation_deg);

  if (!options.summary_file.empty()) {
    json rotation = json::array();
    for (Eigen::Index r = 0; r < 3; ++r) {
      rotation.push_back({ate.alignment.rotation(r, 0), ate.alignment.rotation(r, 1), ate.alignment.rotation(r, 2)});
    }
    const json summary = {
        {"reference", {{"file", options.reference_file}, {"format", reference_format},
                       {"poses", reference.trajectory.size()}}},
        {"estimate", {{"file", options.estimate_file}, {"format", options.format},
                      {"poses", estimate.trajectory.size()}}},
        {"association", association},
        {"alignment", {{"mode", options.alignment},
                       {"align_first_n", options.align_first_n},
                       {"rotation", rotation},
                       {"translation", {ate.alignment.translation.x(), ate.alignment.translation.y(),
                                        ate.alignment.translation.z()}},
                       {"scale", ate.alignment.scale}}},
        {"ate", {{"pose_relation", "translation part"}, {"unit", "m"}, {"statistics", statistics_json(ate.statistics)}}},
        {"rpe", {{"delta", options.delta},
                 {"delta_unit", options.delta_unit},
                 {"all_pairs", options.all_pairs},
                 {"translation_m", statistics_json(rpe.translation)},
                 {"rotation_deg", statistics_json(rpe.rotation_deg)}}},
    };
    std::ofstream stream(options.summary_file);
    stream << summary.dump(2) << "\n";
    if (!stream) throw std::runtime_error(fmt::format("{}: cannot write the summary", options.summary_file));
    std::cout << "summary written to " << options.summary_file << "\n";
  }
}

}  // namespace

void register_eval_command(CLI::App& app) {
  auto options = std::make_shared<EvalOptions>();
  auto* cmd = app.add_subcommand(
      "eval", "ATE and RPE of an estimated trajectory against ground truth (evo-compatible)");
  const auto formats = CLI::IsMember({"tum", "kitti", "euroc"});
  cmd->add_option("--gt", options->reference_file, "Ground-truth trajectory file")->required();
  cmd->add_option("--est", options->estimate_file, "Estimated trajectory file")->required();
  cmd->add_option("--format", options->format, "Format of the estimate (and of --gt unless --gt-format)")
      ->check(formats)
      ->capture_default_str();
  cmd->add_option("--gt-format", options->reference_format, "Format of the ground truth")->check(formats);
  cmd->add_option("--gt-times", options->reference_times_file, "KITTI times file for the ground truth");
  cmd->add_option("--est-times", options->estimate_times_file, "KITTI times file for the estimate");
  cmd->add_option("--align", options->alignment, "Alignment of the estimate onto the ground truth")
      ->check(CLI::IsMember({"se3", "sim3", "se2", "none"}))
      ->capture_default_str();
  cmd->add_option("--align-first", options->align_first_n, "Align on the first N poses only (0: all)")
      ->capture_default_str();
  cmd->add_option("--delta", options->delta, "RPE pose distance")->capture_default_str();
  cmd->add_option("--delta-unit", options->delta_unit, "Unit of --delta")
      ->check(CLI::IsMember({"frames", "m", "deg", "rad"}))
      ->capture_default_str();
  cmd->add_flag("--all-pairs", options->all_pairs, "RPE over all pairs delta apart, not consecutive ones");
  cmd->add_option("--max-diff", options->max_time_difference, "Max. time difference for association (s)")
      ->capture_default_str();
  cmd->add_option("--offset", options->time_offset, "Time offset added to the estimate (s)")
      ->capture_default_str();
  cmd->add_option("--out", options->summary_file, "Write a JSON summary here");
  cmd->callback([options] { run_eval(*options); });
}

}  // namespace ekfslam::app
