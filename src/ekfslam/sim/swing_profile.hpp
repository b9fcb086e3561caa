#pragma once
// Swing-angle programmes of a rope shovel house for the swing renderer: moves between
// target angles with a trapezoidal rate profile (acceleration- and rate-limited, as a
// swing drive), pauses in between, sampled at the camera frame rate.
//
//   calibration  rest, 0 -> +A -> -A -> 0 (A = 25 deg, the paper's calibration swing), rest
//   revolutions  calibration, then two full revolutions one way and two back
//   dig-dump     calibration, then cycles out to 90-120 deg (alternating sides) and back
//                to the digging position with pauses
//   full         calibration, revolutions, dig-dump (>= 1500 frames at 20 frames/s)
// Rates and angles of the programme part are drawn from the seed within the ranges below.

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace ekfslam::sim {

enum class SwingProfileKind { kCalibration, kRevolutions, kDigDump, kFull };

/// "calibration", "revolutions", "dig-dump", "full"; throws std::invalid_argument otherwise.
SwingProfileKind parse_swing_profile_kind(std::string_view name);
std::string to_string(SwingProfileKind kind);

struct SwingProfileOptions {
  std::uint64_t seed = 1;
  double frames_per_second = 20.0;
  double initial_rest_s = 1.0;  ///< at 0 deg before the calibration swing
  double rest_after_calibration_s = 1.5;
  double calibration_amplitude_deg = 25.0;
  double calibration_rate_deg_s = 16.0;  ///< peak rate of the calibration swing
  double calibration_accel_deg_s2 = 20.0;
  /// Programme moves: peak rate and acceleration drawn per move in these ranges.
  double min_rate_deg_s = 15.0, max_rate_deg_s = 25.0;
  double min_accel_deg_s2 = 15.0, max_accel_deg_s2 = 30.0;
  int revolutions = 2;  ///< each way
  double pause_between_directions_s = 1.5;
  int dig_dump_cycles = 4;
  double min_dump_angle_deg = 90.0, max_dump_angle_deg = 120.0;
  double dig_angle_spread_deg = 10.0;  ///< the digging position varies within +/- this
  double min_pause_s = 1.0, max_pause_s = 2.5;
  double final_rest_s = 1.0;
  int max_frames = 0;  ///< > 0: cut the programme after this many frames
};

/// One piece of the programme, for render.json.
struct SwingMove {
  double start_s = 0.0;
  double duration_s = 0.0;
  double from_deg = 0.0;
  double to_deg = 0.0;
  double peak_rate_deg_s = 0.0;  ///< 0 for a pause
  double accel_deg_s2 = 0.0;
};

struct SwingProfile {
  SwingProfileKind kind = SwingProfileKind::kFull;
  double frames_per_second = 20.0;
  std::vector<SwingMove> moves;
  std::vector<double> angles_deg;  ///< cumulative swing angle per frame (frame k at k / fps)
  double duration_s() const;
  /// Angle at time t (clamped to the programme).
  double angle_at(double t_s) const;
};

SwingProfile make_swing_profile(SwingProfileKind kind, const SwingProfileOptions& options = {});

}  // namespace ekfslam::sim
