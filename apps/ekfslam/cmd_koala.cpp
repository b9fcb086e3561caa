// `ekfslam koala`: the KOALA robot's waypoint mapping with Shi-Tomasi windows, affine KLT
// and midpoint triangulation (KOALA paper, chapter 8, Algorithm 8.1), on the built-in
// arena simulator (--sim SEED) or on a recorded sequence (--sequence DIR, layout in
// src/ekfslam/pipelines/koala/koala_sources.hpp).

#include <fmt/format.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <optional>
#include <stdexcept>
#include <string>

#include "commands.hpp"
#include "ekfslam/eval/trajectory_metrics.hpp"
#include "ekfslam/io/trajectory_io.hpp"
#include "ekfslam/pipelines/koala/koala_evaluation.hpp"
#include "ekfslam/pipelines/koala/koala_sources.hpp"
#include "ekfslam/plot/svg_figure.hpp"

namespace ekfslam::app {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

struct KoalaOptions {
  std::optional<std::uint64_t> sim_seed;
  std::string sequence;
  std::string write_sequence;
  std::string out = "out/koala";
  std::size_t max_steps = 0;
  double image_noise = 1.0;
  int supersample = 1;
};

void write_map_csv(const fs::path& file, const std::vector<pipelines::KoalaLandmarkEstimate>& map) {
  std::ofstream out(file);
  if (!out) throw std::runtime_error(fmt::format("{}: cannot write", file.string()));
  out << "id,x,y,z,cov_xx,cov_xy,cov_xz,cov_yy,cov_yz,cov_zz,true_x,true_y,true_z,observations,"
         "first_step\n";
  for (const auto& l : map) {
    const Eigen::Matrix3d& P = l.covariance;
    out << fmt::format("{},{:.6f},{:.6f},{:.6f},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e}", l.id,
                       l.mean.x(), l.mean.y(), l.mean.z(), P(0, 0), P(0, 1), P(0, 2), P(1, 1),
                       P(1, 2), P(2, 2));
    if (l.truth) {
      out << fmt::format(",{:.6f},{:.6f},{:.6f}", l.truth->x(), l.truth->y(), l.truth->z());
    } else {
      out << ",,,";
    }
    out << fmt::format(",{},{}\n", l.observations, l.first_step);
  }
}

Trajectory to_trajectory(const std::vector<double>& times,
                         const std::vector<Eigen::Vector3d>& poses) {
  std::vector<PlanarStampedPose> rows;
  for (std::size_t k = 0; k < poses.size(); ++k) {
    rows.push_back({times[k], poses[k].x(), poses[k].y(), poses[k].z()});
  }
  return planar_trajectory(rows);
}

// Fig. 8.5 style: top view over the 20 cm grid, the ideal path through the waypoints, the
// start pose, estimated landmarks as crosses with 3-sigma ellipses and the true positions.
plot::Figure map_figure(const pipelines::KoalaResult& result, const sim::KoalaArena* arena,
                        const std::string& title) {
  plot::Figure figure(1000, 900);
  plot::Axes& ax = figure.axes();
  ax.set_title(title).set_xlabel("x [m]").set_ylabel("y [m]").set_equal_aspect().set_grid(false);
  ax.set_legend(plot::LegendLocation::kOutsideRight);
  const plot::Color grid_colour{200, 200, 200};
  for (int i = -5; i <= 5; ++i) {
    const double g = 0.2 * i;
    const std::vector<double> along{-1.0, 1.0}, fixed{g, g};
    ax.line(along, fixed, {.color = grid_colour, .stroke_width = 0.8});
    ax.line(fixed, along, {.color = grid_colour, .stroke_width = 0.8});
  }
  if (arena != nullptr) {
    for (const sim::ArenaBox& box : arena->boxes()) {
      std::vector<Eigen::Vector2d> outline;
      const double c = std::cos(box.yaw), s = std::sin(box.yaw);
      for (const auto& [sx, sy] : {std::pair{-1, -1}, {1, -1}, {1, 1}, {-1, 1}, {-1, -1}}) {
        const double x = 0.5 * sx * box.size.x(), y = 0.5 * sy * box.size.y();
        outline.emplace_back(box.centre.x() + c * x - s * y, box.centre.y() + s * x + c * y);
      }
      ax.line(outline, {.color = plot::Color{140, 110, 70}, .stroke_width = 1.2});
    }
  }
  std::vector<Eigen::Vector2d> ideal{result.poses.front().head<2>()};
  for (const auto& w : result.waypoints) ideal.push_back(w);
  ax.line(
      ideal,
      {.color = plot::Color{0, 170, 0}, .stroke_width = 2.0, .label = "ideal path (waypoints)"});
  ax.scatter(std::span<const Eigen::Vector2d>(ideal).subspan(1), {.color = plot::Color{0, 170, 0},
                                                                  .label = "waypoints",
                                                                  .marker = plot::Marker::kSquare,
                                                                  .marker_size = 8.0});
  if (!result.true_poses.empty()) {
    std::vector<Eigen::Vector2d> path;
    for (const auto& p : result.true_poses) path.push_back(p.head<2>());
    ax.line(path, {.color = plot::Color{90, 90, 90},
                   .stroke_width = 1.2,
                   .dash = "5,3",
                   .label = "true path"});
  }
  std::vector<Eigen::Vector2d> estimate;
  for (const auto& p : result.poses) estimate.push_back(p.head<2>());
  ax.line(estimate,
          {.color = plot::Color{31, 119, 180}, .stroke_width = 1.5, .label = "estimated path"});
  ax.scatter(std::span<const Eigen::Vector2d>(estimate).first(1),
             {.color = plot::Color{80, 200, 230},
              .label = "start pose",
              .marker = plot::Marker::kTriangle,
              .marker_size = 12.0});
  std::vector<Eigen::Vector2d> means, truths;
  std::vector<Eigen::Matrix2d> covariances;
  for (const auto& l : result.landmarks) {
    means.push_back(l.mean.head<2>());
    covariances.push_back(l.covariance.topLeftCorner<2, 2>());
    if (l.truth) truths.push_back(l.truth->head<2>());
  }
  if (!truths.empty()) {
    ax.scatter(truths, {.color = plot::Color{0, 0, 0},
                        .label = "true landmark",
                        .marker = plot::Marker::kCircle,
                        .marker_size = 6.0,
                        .marker_filled = false});
  }
  ax.ellipses(means, covariances, 3.0,
              {.color = plot::Color{214, 39, 40}, .stroke_width = 0.8, .label = "3-sigma"});
  ax.scatter(means, {.color = plot::Color{214, 39, 40},
                     .label = "estimated landmark",
                     .marker = plot::Marker::kCross,
                     .marker_size = 7.0});
  ax.set_xlim(-1.6, 1.6).set_ylim(-1.6, 1.6);
  return figure;
}

void run_koala(const KoalaOptions& options) {
  // One core: OpenCV's worker threads would do part of the pyramids and corner measures
  // off the thread whose CPU time the real-time factor is measured on.
  cv::setNumThreads(1);
  std::unique_ptr<pipelines::KoalaSource> source;
  pipelines::KoalaSimSource* sim_source = nullptr;
  std::string name;
  if (options.sim_seed.has_value() == !options.sequence.empty()) {
    throw std::invalid_argument("koala: give exactly one of --sim SEED and --sequence DIR");
  }
  if (options.sim_seed) {
    pipelines::KoalaSimConfig config;
    config.seed = *options.sim_seed;
    config.max_steps = options.max_steps;
    config.head.image_noise_sigma = options.image_noise;
    config.head.supersample = options.supersample;
    auto s = std::make_unique<pipelines::KoalaSimSource>(config);
    sim_source = s.get();
    source = std::move(s);
    name = fmt::format("sim seed {}", *options.sim_seed);
    if (!options.write_sequence.empty()) {
      fmt::print(stderr, "koala: writing the sequence to {} ...\n", options.write_sequence);
      pipelines::write_koala_sequence(*sim_source, options.write_sequence);
    }
  } else {
    if (!options.write_sequence.empty()) {
      throw std::invalid_argument("koala: --write-sequence needs --sim");
    }
    source = std::make_unique<pipelines::KoalaSequenceSource>(options.sequence);
    name = fmt::format("sequence {}", options.sequence);
  }
  const vision::ActiveHead head =
      sim_source != nullptr ? sim_source->head()
                            : dynamic_cast<pipelines::KoalaSequenceSource&>(*source).head();
  pipelines::KoalaSlamConfig config;
  const std::size_t total = std::min(
      source->step_count(), options.max_steps > 0 ? options.max_steps : source->step_count());
  fmt::print(stderr, "koala: {}, {} steps x {} views\n", name, total, 3);
  const auto progress = [](std::size_t k, std::size_t count, const pipelines::KoalaStepStats& s) {
    fmt::print(stderr,
               "koala: step {:3d}/{}: {:2d} re-observed of {:2d} predicted ({} gated out), "
               "{:2d} new of {:2d} windows, {:.1f} ms CPU\n",
               k + 1, count, s.reobserved, s.predicted_visible, s.gated_out, s.initialised,
               s.candidates, 1e3 * s.cpu_seconds);
  };
  struct Limited : pipelines::KoalaSource {
    pipelines::KoalaSource& inner;
    std::size_t count;
    Limited(pipelines::KoalaSource& s, std::size_t n) : inner(s), count(n) {}
    std::size_t step_count() const override { return count; }
    Eigen::Vector3d initial_pose() const override { return inner.initial_pose(); }
    std::vector<Eigen::Vector2d> waypoints() const override { return inner.waypoints(); }
    pipelines::KoalaStepInput step(std::size_t k) override { return inner.step(k); }
    std::optional<Eigen::Vector3d> true_pose(std::size_t k) const override {
      return inner.true_pose(k);
    }
    std::optional<Eigen::Vector3d> surface_point(std::size_t k, std::size_t v,
                                                 const Eigen::Vector2d& p) const override {
      return inner.surface_point(k, v, p);
    }
  } limited(*source, total);
  const pipelines::KoalaResult result = pipelines::run_koala_slam(limited, head, config, progress);
  const pipelines::KoalaEvaluation evaluation = pipelines::evaluate_koala(result);

  const fs::path out(options.out);
  fs::create_directories(out);
  write_map_csv(out / "map.csv", result.landmarks);
  write_tum_trajectory(out / "trajectory.tum", to_trajectory(result.times, result.poses));
  if (!result.true_poses.empty()) {
    write_tum_trajectory(out / "groundtruth.tum", to_trajectory(result.times, result.true_poses));
  }
  const plot::Figure figure = map_figure(
      result, sim_source != nullptr ? &sim_source->arena() : nullptr,
      fmt::format("KOALA stereo-KLT EKF-SLAM, {}: {} landmarks", name, result.landmarks.size()));
  figure.save((out / "map.svg").string());
  bool png = false;
  try {
    figure.save_png((out / "map.png").string());
    png = true;
  } catch (const std::runtime_error&) {
    // No ImageMagick: the SVG is the plot.
  }

  json summary = pipelines::koala_summary_json(result, evaluation);
  summary["command"] = "koala";
  summary["source"] = name;
  if (sim_source != nullptr) summary["render_seconds"] = sim_source->render_seconds();
  std::ofstream(out / "summary.json") << summary.dump(2) << "\n";

  fmt::print("koala: {}, {} steps, {} landmarks ({} with truth)\n", name, result.steps.size(),
             result.landmarks.size(), evaluation.landmarks_with_truth);
  if (evaluation.landmarks_with_truth > 0) {
    fmt::print("  landmark RMSE     {:.4f} m 3D, {:.4f} m in x-y (filter sigma RMS {:.4f} m)\n",
               evaluation.landmark_rmse, evaluation.landmark_rmse_xy,
               evaluation.landmark_sigma_rms);
  }
  if (evaluation.has_truth) {
    fmt::print("  path ATE RMSE     {:.4f} m (no alignment; filter sigma RMS {:.4f} m)\n",
               evaluation.ate_rmse, evaluation.position_sigma_rms);
  }
  fmt::print(
      "  re-observations   {} updates, {} gated out; new windows {}, cross-check passed {} "
      "({:.1f} %)\n",
      evaluation.reobserved, evaluation.gated_out, evaluation.candidates,
      evaluation.cross_check_passed, 100.0 * evaluation.cross_check_share);
  fmt::print(
      "  stereo failures   {} dissimilar, {} round trip, {} ambiguous, {} centre check, {} "
      "other; {} bad triangulations\n",
      evaluation.stereo_dissimilar, evaluation.stereo_round_trip, evaluation.stereo_ambiguous,
      evaluation.centre_check_failed, evaluation.stereo_other, evaluation.bad_triangulation);
  fmt::print(
      "  pipeline          {:.1f} ms CPU per step ({:.1f} ms max; wall {:.1f} ms), robot motion "
      "{:.2f} s per step: {:.1f}x real time on one core (wall: {:.1f}x)\n",
      1e3 * evaluation.cpu_seconds_per_step, 1e3 * evaluation.max_cpu_seconds_per_step,
      1e3 * evaluation.seconds_per_step, evaluation.motion_seconds_per_step,
      evaluation.real_time_factor, evaluation.wall_real_time_factor);
  fmt::print("  wrote {}/{{map.csv, trajectory.tum{}, summary.json, map.svg{}}}\n", options.out,
             result.true_poses.empty() ? "" : ", groundtruth.tum", png ? ", map.png" : "");
}

}  // namespace

void register_koala_command(CLI::App& app) {
  auto options = std::make_shared<KoalaOptions>();
  auto* cmd = app.add_subcommand("koala", "KOALA stereo-KLT EKF-SLAM (Algorithm 8.1)");
  cmd->add_option_function<std::uint64_t>(
      "--sim", [options](std::uint64_t seed) { options->sim_seed = seed; },
      "Run on the built-in arena simulator with this seed");
  cmd->add_option("--sequence", options->sequence, "Run on a recorded sequence folder");
  cmd->add_option("--write-sequence", options->write_sequence,
                  "With --sim: also write the simulated run as a sequence folder");
  cmd->add_option("--out", options->out, "Output folder")->capture_default_str();
  cmd->add_option("--steps", options->max_steps, "Stop after this many moves (0: all)")
      ->capture_default_str();
  cmd->add_option("--image-noise", options->image_noise, "Simulated sensor noise [grey levels]")
      ->capture_default_str();
  cmd->add_option("--supersample", options->supersample, "Simulated rays per pixel side")
      ->capture_default_str()
      ->check(CLI::Range(1, 4));
  cmd->callback([options] { run_koala(*options); });
}

}  // namespace ekfslam::app
