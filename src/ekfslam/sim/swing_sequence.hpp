#pragma once
// Writes a rendered swing sequence in the swing_sample layout (KITTI odometry layout plus
// the swing ground truth), readable by read_kitti_odometry, read_swing_truth and
// read_swing_axis:
//   image_0/NNNNNN.png, image_1/NNNNNN.png   left, right (8-bit grey, rectified)
//   calib.txt    P0, P1 (P1[0][3] = -f B)
//   times.txt    seconds;  poses.txt  left camera in the frame-0 left camera (3x4, KITTI)
//   swing.txt    frame time_s swing_deg (cumulative);  axis.txt  point and unit direction
//                in frame-0 left-camera coordinates (direction: carbody -> house)
//   exposure.txt frame gain mean_grey saturated_fraction supersampled_fraction
//   render.json  every parameter (seed, sun, mount, profile, textures, exposure, noise)

#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <vector>

#include "ekfslam/sim/swing_profile.hpp"
#include "ekfslam/sim/swing_renderer.hpp"

namespace ekfslam::sim {

struct SwingSequenceOptions {
  SwingRenderOptions render;
  SwingProfileKind profile = SwingProfileKind::kFull;
  SwingProfileOptions profile_options;
  /// Non-empty: render these angles (deg, frame k at k / fps) instead of the profile.
  std::vector<double> angles_deg;
  int max_frames = 0;  ///< > 0: at most this many frames
  int png_compression = 1;
  /// Called after each frame: frames done, total, mean render milliseconds per frame.
  std::function<void(int, int, double)> progress;

  /// Render options and profile seed from `seed`.
  static SwingSequenceOptions from_seed(std::uint64_t seed,
                                        SwingProfileKind profile = SwingProfileKind::kFull);
};

struct SwingSequenceSummary {
  int frames = 0;
  double render_ms_per_frame = 0.0;  ///< both cameras, wall clock
  double write_ms_per_frame = 0.0;   ///< PNG encoding and files
  double scene_setup_s = 0.0;        ///< texture generation
  std::vector<double> angles_deg;
};

/// All parameters of a sequence as JSON (what render.json holds).
nlohmann::json swing_render_json(const SwingSequenceOptions& options, const SwingProfile& profile,
                                 const SwingRenderer& renderer);

/// Renders and writes the sequence into `directory` (created if needed).
SwingSequenceSummary write_swing_sequence(const std::filesystem::path& directory,
                                          const SwingSequenceOptions& options);

}  // namespace ekfslam::sim
