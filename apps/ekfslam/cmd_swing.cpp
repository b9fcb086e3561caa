// `ekfslam swing`: the stereo swing-angle sensor of a rope shovel (EKF-SLAM with
// feature-cluster landmarks) on a sequence in the swing_sample layout.

#include <fmt/format.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <numbers>
#include <optional>
#include <stdexcept>
#include <string>

#include "commands.hpp"
#include "ekfslam/io/swing_truth.hpp"
#include "ekfslam/pipelines/swing/swing_report.hpp"
#include "ekfslam/pipelines/swing/swing_slam.hpp"

namespace ekfslam::app {
namespace {

namespace fs = std::filesystem;
namespace sw = pipelines::swing;

struct SwingCommandOptions {
  std::string sequence = std::string(EKFSLAM_DATASETS_DIR) + "/swing_sample";
  std::string out = "out/swing";
  bool quiet_warnings = false;
  sw::SwingSlamOptions slam;
};

void run_swing(SwingCommandOptions options) {
  const sw::SwingSequence sequence = sw::read_swing_sequence(options.sequence);
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  options.slam.progress = [start](int done, int total) {
    if (done % 10 != 0 && done != total) return;
    const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
    fmt::print(stderr, "\rswing: frame {}/{}  {:.1f} frames/s", done, total,
               seconds > 0.0 ? done / seconds : 0.0);
    if (done == total) fmt::print(stderr, "\n");
  };
  if (!options.quiet_warnings) {
    options.slam.warn = [](const std::string& w) {
      fmt::print(stderr, "\nswing: warning: {}\n", w);
    };
  }
  const sw::SwingSlamResult result = sw::run_swing_slam(sequence, options.slam);

  const fs::path out(options.out);
  fs::create_directories(out);
  std::vector<io::SwingTruthSample> truth;
  std::optional<io::SwingAxis> true_axis;
  if (fs::exists(sequence.directory / "swing.txt")) {
    truth = io::read_swing_truth(sequence.directory / "swing.txt");
  }
  if (fs::exists(sequence.directory / "axis.txt")) {
    true_axis = io::read_swing_axis(sequence.directory / "axis.txt");
  }
  const std::optional<sw::SwingErrorSummary> errors =
      sw::evaluate_swing_result(result, truth, true_axis);
  sw::write_swing_csv(out / "swing.csv", result);
  sw::write_swing_trajectory(out / "trajectory.tum", result);
  sw::write_swing_map_ply(out / "map.ply", result);
  nlohmann::json summary = sw::swing_summary_json(result, errors);
  summary["sequence"] = options.sequence;
  if (true_axis && result.calibrated) {
    // The filter's axis at the end, against the truth (the calibration's is in evaluation).
    const Eigen::Vector3d a = true_axis->direction.normalized();
    const double cosine = std::clamp(std::abs(a.dot(result.axis)), 0.0, 1.0);
    const Eigen::Vector3d d = result.centre - true_axis->point;
    summary["final_axis"]["axis_error_deg"] = std::acos(cosine) * 180.0 / std::numbers::pi;
    summary["final_axis"]["centre_error_m"] = (d - a.dot(d) * a).norm();
  }
  std::ofstream(out / "summary.json") << summary.dump(2) << "\n";
  const std::vector<fs::path> plots = sw::write_swing_plot(out / "swing", result, truth);

  int measured = 0;
  for (const auto& f : result.frames) measured += f.measured ? 1 : 0;
  fmt::print(
      "swing: {} frames ({} measured), {} cluster landmarks, {:.1f} frames/s ({:.2f} s)\n",
      result.frames.size(), measured, result.landmarks.size(),
      result.seconds > 0.0 ? static_cast<double>(result.frames.size()) / result.seconds : 0.0,
      result.seconds);
  if (result.calibrated) {
    fmt::print("  calibration: frames 0-{}, span {:.1f} deg, radius {:.3f} m, arc rms {:.4f} m\n",
               result.calibration_end_frame, result.fit.span_rad * 180.0 / std::numbers::pi,
               result.fit.radius, result.fit.rms_residual_m);
  }
  if (errors) {
    fmt::print(
        "  swing error: max |e| {:.3f} deg before / {:.3f} deg after the first loop closure "
        "(frame {}), rms {:.3f} deg, final {:+.3f} deg\n",
        errors->max_abs_error_before_deg, errors->max_abs_error_after_deg,
        errors->first_loop_closure_frame, errors->rms_error_deg, errors->final_error_deg);
    if (errors->has_axis) {
      fmt::print("  calibration axis error {:.3f} deg, centre error {:.4f} m\n",
                 errors->axis_error_deg, errors->centre_error_m);
    }
  }
  fmt::print("  wrote {}/{{swing.csv, trajectory.tum, map.ply, summary.json", options.out);
  for (const fs::path& p : plots) fmt::print(", {}", p.filename().string());
  fmt::print("}}\n");
  if (!result.failure.empty()) throw std::runtime_error(fmt::format("swing: {}", result.failure));
}

}  // namespace

void register_swing_command(CLI::App& app) {
  auto options = std::make_shared<SwingCommandOptions>();
  auto* cmd = app.add_subcommand(
      "swing", "Stereo swing-angle sensor (feature-cluster EKF-SLAM) on a swing_sample sequence");
  cmd->add_option("--sequence", options->sequence, "Sequence folder (KITTI odometry layout)")
      ->capture_default_str();
  cmd->add_option("--out", options->out, "Output folder")->capture_default_str();
  auto& s = options->slam;
  cmd->add_option("--max-frames", s.max_frames, "Stop after this many frames (0: all)")
      ->capture_default_str();
  cmd->add_option("--calibration-end-frame", s.calibration_end_frame,
                  "End the calibration at this frame (-1: detect the return to rest)")
      ->capture_default_str();
  cmd->add_option("--calibration-min-span", s.calibration_min_span_deg,
                  "Calibration swing span before the return to rest ends it [deg]")
      ->capture_default_str();
  cmd->add_option("--well-tracked-inliers", s.well_tracked_min_inliers,
                  "A cluster is well tracked with at least this many inliers...")
      ->capture_default_str();
  cmd->add_option("--well-tracked-fraction", s.well_tracked_fraction,
                  "...and at least this fraction of its features")
      ->capture_default_str();
  cmd->add_option("--window", s.clusters.window_radius_px, "Active-matching window radius [px]")
      ->capture_default_str();
  cmd->add_option("--calibration-window", s.calibration_window_radius_px,
                  "Active-matching window radius during the calibration [px]")
      ->capture_default_str();
  cmd->add_option("--rate-psd", s.process_noise.swing_rate_psd,
                  "Swing-rate random walk density [rad^2/s^3]")
      ->capture_default_str();
  cmd->add_option("--camera-position-psd", s.process_noise.camera_position_psd,
                  "Camera position random walk density (mount vibration) [m^2/s]")
      ->capture_default_str();
  cmd->add_option("--camera-rotation-psd", s.process_noise.camera_rotation_psd,
                  "Camera rotation random walk density (mount vibration) [rad^2/s]")
      ->capture_default_str();
  cmd->add_option("--axis-psd", s.process_noise.axis_angle_psd,
                  "Axis inclination / azimuth random walk density [rad^2/s]")
      ->capture_default_str();
  cmd->add_option("--axis-std-floor", s.axis_fit.min_axis_std_rad,
                  "Floor on the calibrated axis angles' standard deviation [rad]")
      ->capture_default_str();
  cmd->add_option("--centre-std-floor", s.axis_fit.min_centre_std_m,
                  "Floor on the calibrated rotation centre's standard deviation [m]")
      ->capture_default_str();
  cmd->add_flag("!--unweighted-calibration", s.weight_calibration_poses,
                "Axis fit: every calibration pose with equal weight (default: by its variance)");
  cmd->add_option("--structure-refinement", s.structure_refinement_deg,
                  "Fuse cluster views this far apart into the cluster's points [deg] (0: off)")
      ->capture_default_str();
  cmd->add_option("--outlier-factor", s.pose.outlier_factor,
                  "Geometric verification: discard residuals above this times the mean")
      ->capture_default_str();
  cmd->add_option("--min-rejection-residual", s.pose.min_rejection_residual_m,
                  "Geometric verification: never discard residuals below this [m]")
      ->capture_default_str();
  cmd->add_option("--ratio", s.clusters.ratio.max_ratio, "Descriptor ratio test")
      ->capture_default_str();
  cmd->add_option("--max-descriptor-angle", s.clusters.ratio.max_angle,
                  "Reject descriptor matches beyond this angle [rad]")
      ->capture_default_str();
  cmd->add_option("--corners", s.front_end.corners,
                  "Corner selection for detection and cluster features (paper IV-B)")
      ->transform(CLI::CheckedTransformer(
          std::map<std::string, sw::CornerSelection>{
              {"locally-maximal", sw::CornerSelection::kLocallyMaximal},
              {"percent-threshold", sw::CornerSelection::kPercentThreshold}},
          CLI::ignore_case))
      ->default_str("locally-maximal");
  cmd->add_flag("!--no-geometric-verification", s.geometric_verification,
                "Cluster pose by one least-squares fit of all matches (ablation, paper IV-B)");
  cmd->add_flag("--quiet-warnings", options->quiet_warnings, "Do not print per-frame warnings");
  cmd->callback([options] { run_swing(*options); });
}

}  // namespace ekfslam::app
