#pragma once
// Reader for the Victoria Park data set (J. Guivant, E. Nebot, ACFR, University of
// Sydney; J. Guivant, E. Nebot, "Optimization of the simultaneous localization and
// map-building algorithm for real-time implementation", IEEE Trans. Robotics and
// Automation 17(3), 2001): a utility car driven through a Sydney park, trees seen by a
// SICK laser as landmarks.
//
// Files (plain-text conversions of the original .mat files, values unchanged), in the
// data set folder's txt/:
//   aa3_dr.txt                         time_ms speed steering       (ms, m/s, rad), 40 Hz
//   laser_tree_detections_ningwak.txt  time_ms n  n x (range bearing radius)  (m, rad, m)
//   aa3_gpsx.txt                       time_ms x y                  (ms, m, m)
// Times are converted to seconds (time_ms / 1000).
//
// Speed is the encoder at the rear LEFT wheel, steering the front-wheel angle (positive
// = left turn): the controls of models/ackermann_car.hpp. GPS x, y are the original
// Lo_m, La_m: longitude and latitude in metres (east, north), at the laser position;
// the unit was failing: jumps and long gaps (up to 58 s).
//
// Bearing convention. The tree file gives the scanner bearing 0..pi across the 180
// degree scan, 0 = the scanner's right; the laser looks forward. The body-frame bearing
// (0 = ahead, positive to the left, as models/range_bearing_2d.hpp expects) is therefore
//   bearing = scanner_bearing - pi/2.
// Checked on the data (test VictoriaPark.BearingConventionMakesTreesConsistent): dead
// reckoning the first minute with the car model, trees tracked from scan to scan
// (by range and scanner bearing alone, so the tracks do not depend on the convention)
// map to tight world clusters only with this convention; the mirrored pi/2 - bearing,
// the unrotated bearing and the backward bearing + pi/2 smear them by metres. The
// steering sign (positive = left) is fixed independently by fitting the dead-reckoned
// path to GPS (test VictoriaPark.SteeringSignMatchesGps): without that, "mirrored
// bearing with flipped steering" would be as consistent as the right answer.
//
// Errors: std::runtime_error "<file>:<line>: <what>" (1-based line) for a wrong
// column count (a scan line must hold 2 + 3n fields), a non-numeric or non-finite
// field, a negative or non-integer tree count, a time before the previous row's, a
// non-positive range, a negative radius, a scanner bearing outside
// [-kVictoriaBearingTolerance, pi + kVictoriaBearingTolerance]; "<file>: cannot open
// file" for a missing file; line 1 for an empty file.

#include <Eigen/Core>
#include <filesystem>
#include <numbers>
#include <vector>

namespace ekfslam {

/// Scanner bearings a little outside [0, pi] are accepted: the tree extractor puts a
/// tree's bearing at its segment centre, which at the scan edge can fall half a ray
/// (0.25 degrees) beyond the last ray; the real file peaks at pi + 0.0044.
inline constexpr double kVictoriaBearingTolerance = std::numbers::pi / 180.0;  // 1 degree

/// Body-frame bearing (0 = ahead, left positive) of a scanner bearing (0 = right,
/// pi = left, pi/2 = ahead): scanner_bearing - pi/2. See the header comment.
constexpr double victoria_body_bearing(double scanner_bearing) {
  return scanner_bearing - std::numbers::pi / 2.0;
}

struct VictoriaDeadReckoning {
  double time = 0.0;      ///< s
  double speed = 0.0;     ///< m/s at the rear left wheel encoder
  double steering = 0.0;  ///< rad, front wheels, positive = left
};

struct VictoriaTreeDetection {
  double range = 0.0;            ///< m, from the laser
  double scanner_bearing = 0.0;  ///< rad as in the file: 0 = right, pi = left
  double bearing = 0.0;          ///< rad in the body frame: victoria_body_bearing(scanner_bearing)
  double radius = 0.0;           ///< m, estimated trunk radius
};

struct VictoriaLaserScan {
  double time = 0.0;  ///< s
  std::vector<VictoriaTreeDetection> trees;
};

struct VictoriaGpsFix {
  double time = 0.0;                                   ///< s
  Eigen::Vector2d position = Eigen::Vector2d::Zero();  ///< (east, north) m
};

std::vector<VictoriaDeadReckoning> read_victoria_dead_reckoning(const std::filesystem::path& file);
std::vector<VictoriaLaserScan> read_victoria_tree_detections(const std::filesystem::path& file);
std::vector<VictoriaGpsFix> read_victoria_gps(const std::filesystem::path& file);

struct VictoriaParkData {
  std::vector<VictoriaDeadReckoning> dead_reckoning;
  std::vector<VictoriaLaserScan> scans;
  std::vector<VictoriaGpsFix> gps;
};

/// Reads txt/aa3_dr.txt, txt/laser_tree_detections_ningwak.txt and txt/aa3_gpsx.txt
/// of the data set folder.
VictoriaParkData read_victoria_park(const std::filesystem::path& directory);

/// One event of the merged stream. Odometry: `odometry` = (speed, steering), held
/// from `time` until the next odometry event. Scan: the trees of one laser scan (may be
/// empty). GPS: `gps` = position.
struct VictoriaEvent {
  enum class Kind { kOdometry, kScan, kGps };
  double time = 0.0;
  Kind kind = Kind::kOdometry;
  Eigen::Vector2d odometry = Eigen::Vector2d::Zero();
  std::vector<VictoriaTreeDetection> scan;
  Eigen::Vector2d gps = Eigen::Vector2d::Zero();
};

/// All events in time order; at equal times odometry first, then the scan, then GPS
/// (so a pipeline has integrated up to the scan time before it sees the scan).
std::vector<VictoriaEvent> victoria_event_stream(const VictoriaParkData& data);

}  // namespace ekfslam
