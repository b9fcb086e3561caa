#include "ekfslam/pipelines/swing/swing_report.hpp"

#include <fmt/format.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <fstream>
#include <numbers>
#include <stdexcept>
#include <unordered_map>

#include "ekfslam/io/trajectory_io.hpp"
#include "ekfslam/plot/svg_figure.hpp"

namespace ekfslam::pipelines::swing {
namespace fs = std::filesystem;

namespace {

constexpr double kRadToDeg = 180.0 / std::numbers::pi;

// Standard deviations of (centre, inclination, azimuth): the centre's largest (m) and the
// axis direction's tilt across each angle (deg; azimuth scaled by sin(inclination)).
nlohmann::json axis_std_json(const Eigen::Matrix<double, 5, 5>& covariance, double inclination) {
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> centre(covariance.topLeftCorner<3, 3>());
  return {{"centre_max_m", std::sqrt(std::max(0.0, centre.eigenvalues()(2)))},
          {"inclination_deg", std::sqrt(std::max(0.0, covariance(3, 3))) * kRadToDeg},
          {"azimuth_tilt_deg", std::sqrt(std::max(0.0, covariance(4, 4))) *
                                   std::abs(std::sin(inclination)) * kRadToDeg}};
}

std::ofstream open_output(const fs::path& file) {
  std::ofstream out(file);
  if (!out) throw std::runtime_error(fmt::format("{}: cannot write", file.string()));
  return out;
}

}  // namespace

void write_swing_csv(const fs::path& file, const SwingSlamResult& result) {
  std::ofstream out = open_output(file);
  out << "frame,time_s,swing_deg,swing_std_deg,landmarks,matches\n";
  for (const SwingFrameResult& f : result.frames) {
    out << fmt::format("{},{:.6f},{:.6f},{:.6f},{},{}\n", f.frame, f.time, f.swing_rad * kRadToDeg,
                       f.swing_std_rad * kRadToDeg, f.landmarks, f.matches);
  }
}

void write_swing_map_ply(const fs::path& file, const SwingSlamResult& result) {
  std::size_t vertices = 0;
  for (const SwingLandmarkResult& l : result.landmarks) vertices += 1 + l.world_features.size();
  std::ofstream out = open_output(file);
  out << "ply\nformat ascii 1.0\n"
      << "comment ekfslam swing: cluster landmark origins (red) and their features (grey), "
         "world = frame-0 left camera, metres\n"
      << "element vertex " << vertices << "\n"
      << "property float x\nproperty float y\nproperty float z\n"
      << "property uchar red\nproperty uchar green\nproperty uchar blue\n"
      << "property int cluster\nend_header\n";
  for (const SwingLandmarkResult& l : result.landmarks) {
    out << fmt::format("{:.5f} {:.5f} {:.5f} 255 0 0 {}\n", l.origin.x(), l.origin.y(),
                       l.origin.z(), l.id);
    for (const Eigen::Vector3d& p : l.world_features) {
      out << fmt::format("{:.5f} {:.5f} {:.5f} 160 160 160 {}\n", p.x(), p.y(), p.z(), l.id);
    }
  }
}

void write_swing_trajectory(const fs::path& file, const SwingSlamResult& result) {
  Trajectory trajectory;
  for (const SwingFrameResult& f : result.frames) {
    Eigen::Isometry3d pose = f.pose;
    // Orthonormalise (the stored rotation comes from exp() or a chained product).
    const Eigen::Quaterniond q(pose.linear());
    pose.linear() = q.normalized().toRotationMatrix();
    trajectory.push_back({f.time, pose});
  }
  write_tum_trajectory(file, trajectory);
}

std::optional<SwingErrorSummary> evaluate_swing_result(
    const SwingSlamResult& result, const std::vector<io::SwingTruthSample>& truth,
    const std::optional<io::SwingAxis>& true_axis) {
  if (truth.empty() || result.frames.empty()) return std::nullopt;
  std::vector<int> frames;
  std::vector<double> degrees;
  for (const SwingFrameResult& f : result.frames) {
    frames.push_back(f.frame);
    degrees.push_back(f.swing_rad * kRadToDeg);
  }
  std::optional<io::SwingAxis> estimated;
  if (result.calibrated) estimated = io::SwingAxis{result.fit.centre, result.fit.direction};
  return evaluate_swing(frames, degrees, truth, true_axis, estimated);
}

std::vector<fs::path> write_swing_plot(const fs::path& stem, const SwingSlamResult& result,
                                       const std::vector<io::SwingTruthSample>& truth) {
  std::unordered_map<int, double> truth_by_frame;
  for (const io::SwingTruthSample& s : truth) truth_by_frame[s.frame] = s.swing_deg;
  std::vector<double> frame, estimate, true_deg, error, lower, upper;
  for (const SwingFrameResult& f : result.frames) {
    frame.push_back(f.frame);
    estimate.push_back(f.swing_rad * kRadToDeg);
    const auto it = truth_by_frame.find(f.frame);
    const double t = it == truth_by_frame.end() ? std::nan("") : it->second;
    true_deg.push_back(t);
    error.push_back(estimate.back() - t);
    lower.push_back(-3.0 * f.swing_std_rad * kRadToDeg);
    upper.push_back(3.0 * f.swing_std_rad * kRadToDeg);
  }
  const bool with_truth = !truth_by_frame.empty();
  plot::Figure figure(1000, with_truth ? 700 : 420, with_truth ? 2 : 1);
  figure.set_title("Swing angle (stereo feature-cluster EKF-SLAM)");
  figure.set_xlabel("frame");
  plot::Axes& top = figure.axes(0);
  top.set_ylabel("swing [deg]");
  if (with_truth) top.line(frame, true_deg, {.color = plot::tab10(7), .label = "truth"});
  top.line(frame, estimate, {.color = plot::tab10(0), .stroke_width = 1.2, .label = "estimate"});
  if (result.calibration_end_frame >= 0) {
    top.vline(result.calibration_end_frame, {.dash = "4,3", .label = "calibration end"});
  }
  if (with_truth) {
    plot::Axes& bottom = figure.axes(1);
    bottom.set_ylabel("error [deg]");
    bottom.band(frame, lower, upper, {.color = plot::tab10(0), .label = "3 sigma"});
    bottom.line(frame, error, {.color = plot::tab10(3), .label = "estimate - truth"});
    bottom.hline(0.0, {.dash = "2,2"});
  }
  std::vector<fs::path> written;
  const fs::path svg = fs::path(stem.string() + ".svg");
  figure.save(svg.string());
  written.push_back(svg);
  try {
    const fs::path png = fs::path(stem.string() + ".png");
    figure.save_png(png.string());
    written.push_back(png);
  } catch (const std::runtime_error&) {
    // No ImageMagick: the SVG is the plot.
  }
  return written;
}

nlohmann::json swing_summary_json(const SwingSlamResult& result,
                                  const std::optional<SwingErrorSummary>& errors) {
  int measured = 0, matches = 0, bad = 0;
  for (const SwingFrameResult& f : result.frames) {
    if (f.measured) ++measured;
    matches += f.matches;
    if (f.quality != FrameQuality::kGood) ++bad;
  }
  const double frames = static_cast<double>(std::max<std::size_t>(1, result.frames.size()));
  auto vec = [](const Eigen::Vector3d& v) { return nlohmann::json::array({v.x(), v.y(), v.z()}); };
  nlohmann::json summary = {
      {"command", "swing"},
      {"frames", result.frames.size()},
      {"frames_measured", measured},
      {"frames_bad", bad},
      {"frame_rate_hz", result.seconds > 0.0 ? frames / result.seconds : 0.0},
      {"seconds", result.seconds},
      {"cpu_seconds", result.cpu_seconds},
      {"landmarks", result.landmarks.size()},
      {"mean_matches_per_frame", matches / frames},
      {"updates", result.updates},
      {"rejected_updates", result.rejected_updates},
      {"features_dropped", result.features_dropped},
      {"calibrated", result.calibrated},
      {"calibration_end_frame", result.calibration_end_frame},
      {"failure", result.failure},
      {"warnings", result.warnings.size()},
      {"final_swing_deg", result.frames.empty() ? 0.0 : result.frames.back().swing_rad * kRadToDeg},
  };
  {
    // How far (swing degrees) each cluster stays tracked from its creation (paper IV-B).
    std::vector<double> spans;
    for (const SwingLandmarkResult& l : result.landmarks) spans.push_back(l.tracked_span_rad);
    std::sort(spans.begin(), spans.end());
    const std::size_t n = spans.size();
    const double median =
        n == 0 ? 0.0 : (n % 2 == 1 ? spans[n / 2] : 0.5 * (spans[n / 2 - 1] + spans[n / 2]));
    summary["cluster_tracked_span_deg"] = {{"median", median * kRadToDeg},
                                           {"max", n == 0 ? 0.0 : spans.back() * kRadToDeg}};
  }
  if (result.calibrated) {
    summary["calibration"] = {
        {"centre", vec(result.fit.centre)},
        {"direction", vec(result.fit.direction)},
        {"inclination_deg", result.fit.inclination * kRadToDeg},
        {"azimuth_deg", result.fit.azimuth * kRadToDeg},
        {"radius_m", result.fit.radius},
        {"span_deg", result.fit.span_rad * kRadToDeg},
        {"rms_residual_m", result.fit.rms_residual_m},
        {"std", axis_std_json(result.fit.covariance, result.fit.inclination)},
    };
    summary["final_axis"] = {
        {"centre", vec(result.centre)},
        {"direction", vec(result.axis)},
        {"swing_rate_deg_per_s", result.swing_rate * kRadToDeg},
        {"std", axis_std_json(result.axis_covariance, result.inclination)},
    };
  }
  if (errors) {
    summary["evaluation"] = {
        {"frames", errors->frames},
        {"missing_frames", errors->missing_frames},
        {"first_loop_closure_frame", errors->first_loop_closure_frame},
        {"max_abs_error_before_deg", errors->max_abs_error_before_deg},
        {"max_abs_error_after_deg", errors->max_abs_error_after_deg},
        {"rms_error_deg", errors->rms_error_deg},
        {"final_error_deg", errors->final_error_deg},
    };
    if (errors->has_axis) {
      summary["evaluation"]["calibration_axis_error_deg"] = errors->axis_error_deg;
      summary["evaluation"]["calibration_centre_error_m"] = errors->centre_error_m;
    }
  }
  return summary;
}

}  // namespace ekfslam::pipelines::swing
