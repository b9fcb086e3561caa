#pragma once
// Trajectory files: TUM, KITTI odometry and EuRoC ground truth, read the way evo
// reads them so our ATE/RPE can be checked against evo's published figures.
//
// Every reader rejects a malformed file with std::runtime_error whose message is
// "<file>:<line>: <what is wrong>" (1-based line), so a bad row in a 20 000-line
// ground-truth file can be found at once. Accepted:
//   - blank lines and lines whose first non-blank character is '#';
//   - repeated timestamps (real TUM and EuRoC files contain a few);
//   - quaternions whose norm is within kQuaternionNormTolerance of 1 (normalised:
//     files written with 6-7 digits are off by up to ~2e-4).
// Rejected: non-numeric or non-finite fields, wrong column counts, timestamps that
// go backwards, zero or far-from-unit quaternions, KITTI rotations that are not
// rotations, missing and empty files.

#include <Eigen/Geometry>
#include <filesystem>
#include <string_view>
#include <vector>

namespace ekfslam {

struct StampedPose {
  double time;             ///< seconds
  Eigen::Isometry3d pose;  ///< body (or camera) frame in the world frame
};

using Trajectory = std::vector<StampedPose>;

enum class TrajectoryFormat {
  kTum,    ///< "t tx ty tz qx qy qz qw", whitespace separated
  kKitti,  ///< 3x4 row-major [R | t] per line, no time
  kEuroc,  ///< "#timestamp [ns], p_x, p_y, p_z, q_w, q_x, q_y, q_z, ..." CSV
};

/// A quaternion is normalised when | |q| - 1 | is at most this; beyond it the row is
/// taken as corrupt (wrong column order, lost digits) rather than silently fixed.
inline constexpr double kQuaternionNormTolerance = 1e-2;

/// A KITTI rotation is accepted when max |R^T R - I| is at most this. The matrix is
/// kept as written (as evo does), not re-orthonormalised.
inline constexpr double kRotationOrthonormalityTolerance = 1e-3;

/// "tum", "kitti" or "euroc" (case-sensitive); throws std::invalid_argument otherwise.
TrajectoryFormat parse_trajectory_format(std::string_view name);

/// TUM RGB-D format. Times must not decrease.
Trajectory read_tum_trajectory(const std::filesystem::path& file);

/// KITTI odometry poses; pose i gets time i (the frame index).
Trajectory read_kitti_trajectory(const std::filesystem::path& poses_file);

/// KITTI odometry poses with times from a times file (one number a line, as the
/// KITTI times.txt), which must have one line per pose and not decrease.
Trajectory read_kitti_trajectory(const std::filesystem::path& poses_file,
                                 const std::filesystem::path& times_file);

/// EuRoC / ASL ground-truth CSV: integer nanosecond stamps converted to seconds,
/// quaternion in w x y z order; columns after q_z (velocities, biases) are ignored.
Trajectory read_euroc_trajectory(const std::filesystem::path& file);

/// Dispatches on format; KITTI poses get frame-index times.
Trajectory read_trajectory(const std::filesystem::path& file, TrajectoryFormat format);

/// TUM format, "%.9f" times and positions, quaternions with 17 significant digits
/// (qw >= 0), preceded by a "# timestamp tx ty tz qx qy qz qw" comment line.
void write_tum_trajectory(const std::filesystem::path& file, const Trajectory& trajectory);

/// KITTI format, 12 numbers a line with 17 significant digits (round-trips doubles).
void write_kitti_trajectory(const std::filesystem::path& file, const Trajectory& trajectory);

/// A KITTI times file: one time a line, "%.9f".
void write_kitti_times(const std::filesystem::path& file, const Trajectory& trajectory);

/// One row of a planar path: time, position in the plane, heading about +z.
struct PlanarStampedPose {
  double time;
  double x;
  double y;
  double theta;  ///< radians
};

/// Lifts a planar path into 3D: z = 0, rotation theta about +z.
Trajectory planar_trajectory(const std::vector<PlanarStampedPose>& rows);

}  // namespace ekfslam
