// `ekfslam render-swing`: renders a stereo swing sequence of the rope-shovel scene with
// its ground truth in the swing_sample layout (src/ekfslam/sim/swing_sequence.hpp,
// docs/swing_renderer.md).

#include <fmt/format.h>

#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include "commands.hpp"
#include "ekfslam/sim/swing_sequence.hpp"

namespace ekfslam::app {
namespace {

struct RenderSwingOptions {
  std::uint64_t seed = 1;
  std::string out;
  std::string profile = "full";
  int frames = 0;
  int threads = 1;
  std::optional<double> sun_elevation_deg, sun_azimuth_deg;
  bool quiet = false;
};

void run_render_swing(const RenderSwingOptions& options) {
  sim::SwingSequenceOptions sequence = sim::SwingSequenceOptions::from_seed(
      options.seed, sim::parse_swing_profile_kind(options.profile));
  sequence.max_frames = options.frames;
  sequence.render.threads = options.threads;
  if (options.sun_elevation_deg)
    sequence.render.lighting.sun_elevation_deg = *options.sun_elevation_deg;
  if (options.sun_azimuth_deg) sequence.render.lighting.sun_azimuth_deg = *options.sun_azimuth_deg;
  if (!options.quiet) {
    sequence.progress = [](int done, int total, double ms) {
      if (done % 20 != 0 && done != total) return;
      fmt::print(stderr, "\rrender-swing: frame {}/{} ({:.1f} ms per stereo frame)", done, total,
                 ms);
      if (done == total) fmt::print(stderr, "\n");
    };
  }
  const sim::SwingSequenceSummary summary = sim::write_swing_sequence(options.out, sequence);
  double lo = 0.0, hi = 0.0;
  for (double a : summary.angles_deg) {
    lo = std::min(lo, a);
    hi = std::max(hi, a);
  }
  fmt::print(
      "render-swing: {} frames ({} profile, seed {}), swing {:.1f}..{:.1f} deg, scene setup {:.2f} "
      "s, "
      "render {:.1f} ms/frame, write {:.1f} ms/frame ({} thread(s))\n  wrote {}/{{image_0, "
      "image_1, "
      "calib.txt, times.txt, poses.txt, swing.txt, axis.txt, exposure.txt, render.json}}\n",
      summary.frames, options.profile, options.seed, lo, hi, summary.scene_setup_s,
      summary.render_ms_per_frame, summary.write_ms_per_frame, options.threads, options.out);
}

}  // namespace

void register_render_swing_command(CLI::App& app) {
  auto options = std::make_shared<RenderSwingOptions>();
  auto* cmd = app.add_subcommand(
      "render-swing",
      "Render a stereo rope-shovel swing sequence with ground truth (swing_sample layout)");
  cmd->add_option("--seed", options->seed, "Seed of the scene, mount, sun, noise and profile")
      ->capture_default_str();
  cmd->add_option("--out", options->out, "Output folder")->required();
  cmd->add_option("--profile", options->profile, "Swing programme")
      ->check(CLI::IsMember({"calibration", "revolutions", "dig-dump", "full"}))
      ->capture_default_str();
  cmd->add_option("--frames", options->frames,
                  "Render at most this many frames (0: whole programme)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--threads", options->threads, "Rendering threads")
      ->check(CLI::Range(1, 64))
      ->capture_default_str();
  cmd->add_option("--sun-elevation", options->sun_elevation_deg,
                  "Override the sun elevation [deg] (default: from the seed)")
      ->check(CLI::Range(1.0, 90.0));
  cmd->add_option("--sun-azimuth", options->sun_azimuth_deg,
                  "Override the sun azimuth in the carbody frame [deg] (default: from the seed)");
  cmd->add_flag("--quiet", options->quiet, "No progress on stderr");
  cmd->callback([options] { run_render_swing(*options); });
}

}  // namespace ekfslam::app
