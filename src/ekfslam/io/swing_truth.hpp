#pragma once
// Ground truth of a swing sequence (swing_sample layout, docs/swing_renderer.md):
//   swing.txt  "frame time_s swing_deg" a line: cumulative swing angle of the house,
//              positive right-handed about the axis direction of axis.txt.
//   axis.txt   one line "px py pz dx dy dz": a point on the swing axis and its direction
//              (unit, pointing from the carbody towards the house), both in frame-0
//              left-camera coordinates (metres).
// Both files accept '#' comment lines and blank lines. Errors: std::runtime_error
// "<file>:<line>: <what>" (missing file, non-numeric or non-finite field, wrong field
// count, frames not increasing, times going backwards, zero direction, empty file).

#include <Eigen/Core>
#include <filesystem>
#include <vector>

namespace ekfslam::io {

struct SwingTruthSample {
  int frame = 0;
  double time_s = 0.0;
  double swing_deg = 0.0;  ///< cumulative (not wrapped)
};

/// Reads swing.txt; frames must strictly increase and times must not decrease.
std::vector<SwingTruthSample> read_swing_truth(const std::filesystem::path& swing_txt);

/// Writes swing.txt with a "# frame time_s swing_deg" header; times with 6 decimals,
/// angles with 9 (round trip within 5e-7 s and 5e-10 deg). Throws std::invalid_argument
/// when the samples would not read back (frames not increasing, times backwards,
/// non-finite values).
void write_swing_truth(const std::filesystem::path& swing_txt,
                       const std::vector<SwingTruthSample>& samples);

struct SwingAxis {
  Eigen::Vector3d point = Eigen::Vector3d::Zero();       ///< on the axis
  Eigen::Vector3d direction = Eigen::Vector3d::UnitZ();  ///< unit
};

/// Reads axis.txt (exactly one data line of six numbers); the direction is returned
/// normalised and must not be zero (norm below 1e-9).
SwingAxis read_swing_axis(const std::filesystem::path& axis_txt);

/// Writes axis.txt with a comment header, 17 significant digits; the direction is
/// normalised before writing. Throws std::invalid_argument for a zero or non-finite axis.
void write_swing_axis(const std::filesystem::path& axis_txt, const SwingAxis& axis);

}  // namespace ekfslam::io
