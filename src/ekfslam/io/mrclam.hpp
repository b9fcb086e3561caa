#pragma once
// Reader for the UTIAS Multi-Robot Cooperative Localization and Mapping data set
// (MRCLAM): K. Y. K. Leung, Y. Halpern, T. D. Barfoot, H. H. T. Liu, "The UTIAS
// multi-robot cooperative localization and mapping dataset", IJRR 30(8), 2011.
//
// One data set folder (e.g. MRCLAM_Dataset6) holds, all whitespace separated with '#'
// header lines:
//   Barcodes.dat              subject  barcode      (subjects 1-5 robots, 6-20 landmarks)
//   Landmark_Groundtruth.dat  subject  x  y  sx  sy  (metres; Vicon means and std devs)
//   RobotK_Odometry.dat       time  v  omega        (s, m/s, rad/s), ~67 Hz
//   RobotK_Measurement.dat    time  barcode  range  bearing   (s, m, rad)
//   RobotK_Groundtruth.dat    time  x  y  theta     (s, m, m, rad), Vicon ~100 Hz
// The measurement files' header says "Subject #" but the column holds the BARCODE
// read from the image; Barcodes.dat maps it to the subject. Sightings of the other
// robots (subjects 1-5) are not landmarks, and a few barcodes are in no table (misread
// barcodes): the event stream counts both and, by default, drops them.
//
// Times are the data set's Unix times in seconds (~1.2484e9, millisecond resolution;
// a double resolves them to ~2e-7 s).
//
// Errors: every reader throws std::runtime_error "<file>:<line>: <what>" (1-based
// line) for a malformed row: wrong column count, non-numeric or non-finite field,
// non-integer subject/barcode, a time before the previous row's (equal times are
// accepted: the odometry files repeat a few), non-positive range, negative std dev,
// duplicate subject or barcode; "<file>: cannot open file" for a missing file, and an
// error at line 1 for an empty file (or at the last line for a file of comments only).

#include <Eigen/Core>
#include <cstddef>
#include <filesystem>
#include <limits>
#include <map>
#include <optional>
#include <vector>

namespace ekfslam {

/// Robots are subjects 1..kMrclamRobotCount, with files Robot1_* ... Robot5_*.
inline constexpr int kMrclamRobotCount = 5;

struct MrclamOdometry {
  double time = 0.0;                                   ///< s
  Eigen::Vector2d velocity = Eigen::Vector2d::Zero();  ///< (v [m/s], omega [rad/s])
};

/// One row of RobotK_Measurement.dat, as read (barcode not yet mapped).
struct MrclamMeasurement {
  double time = 0.0;  ///< s
  int barcode = 0;
  Eigen::Vector2d range_bearing = Eigen::Vector2d::Zero();  ///< (m, rad), bearing from the camera axis, left positive
};

struct MrclamPose {
  double time = 0.0;                           ///< s
  Eigen::Vector3d pose = Eigen::Vector3d::Zero();  ///< (x [m], y [m], theta [rad]) in the Vicon frame
};

struct MrclamLandmark {
  int subject = 0;
  Eigen::Vector2d position = Eigen::Vector2d::Zero();  ///< m
  Eigen::Vector2d std_dev = Eigen::Vector2d::Zero();   ///< m, of the Vicon survey
};

/// Barcodes.dat as barcode -> subject. Subjects and barcodes must be unique and >= 0
/// (subjects >= 1).
std::map<int, int> read_mrclam_barcodes(const std::filesystem::path& file);
/// Landmark_Groundtruth.dat, in file order; subjects unique.
std::vector<MrclamLandmark> read_mrclam_landmarks(const std::filesystem::path& file);
/// RobotK_Odometry.dat; times must not decrease.
std::vector<MrclamOdometry> read_mrclam_odometry(const std::filesystem::path& file);
/// RobotK_Measurement.dat; times must not decrease, ranges must be positive.
std::vector<MrclamMeasurement> read_mrclam_measurements(const std::filesystem::path& file);
/// RobotK_Groundtruth.dat; times must not decrease.
std::vector<MrclamPose> read_mrclam_groundtruth(const std::filesystem::path& file);

struct MrclamRobotData {
  int robot = 0;  ///< 1..5
  std::vector<MrclamOdometry> odometry;
  std::vector<MrclamMeasurement> measurements;
  std::vector<MrclamPose> groundtruth;
};

enum class MrclamSubjectKind { kRobot, kLandmark, kUnknown };

struct MrclamDataset {
  std::filesystem::path directory;
  std::map<int, int> barcode_to_subject;
  std::vector<MrclamLandmark> landmarks;
  std::vector<MrclamRobotData> robots;  ///< robots[k - 1] is robot k

  /// Robot k (1..robots.size()); throws std::out_of_range otherwise.
  const MrclamRobotData& robot(int id) const;
  /// What a barcode is: a robot (subject 1..5), a landmark (a subject with ground
  /// truth) or unknown (in no table). `subject` gets the subject, or -1 if unknown.
  MrclamSubjectKind classify_barcode(int barcode, int* subject = nullptr) const;
  /// The landmark with this subject, or nullptr.
  const MrclamLandmark* landmark(int subject) const;
};

/// Reads all 17 files of one data set folder. Besides the per-file checks, a landmark
/// subject that is a robot (1..5) or has no barcode is an error naming
/// Landmark_Groundtruth.dat and its line.
MrclamDataset read_mrclam_dataset(const std::filesystem::path& directory);

// ---- Merged event stream ---------------------------------------------------------

struct MrclamSighting {
  int subject = 0;         ///< landmark subject (6..20), or a robot (1..5) if kept
  bool is_robot = false;   ///< true for a sighting of another robot (never a landmark)
  Eigen::Vector2d range_bearing = Eigen::Vector2d::Zero();  ///< (m, rad)
};

/// One event of a robot's time line. Odometry: `odometry` = (v, omega) holds from
/// `time` until the next odometry event (the readings are velocities, so a pipeline
/// integrates the latest one up to each event). Scan: all measurement rows with the
/// same timestamp (one camera image), in file order.
struct MrclamEvent {
  enum class Kind { kOdometry, kScan };
  double time = 0.0;
  Kind kind = Kind::kOdometry;
  Eigen::Vector2d odometry = Eigen::Vector2d::Zero();
  std::vector<MrclamSighting> scan;
};

struct MrclamStreamOptions {
  /// Keep sightings of other robots in the scans, flagged is_robot. Off by default:
  /// they are not landmarks (they move).
  bool keep_robot_sightings = false;
};

/// What went into a stream and what was left out.
struct MrclamStreamCounts {
  std::size_t odometry = 0;            ///< odometry events (= odometry rows)
  std::size_t measurement_rows = 0;
  std::size_t images = 0;              ///< distinct measurement timestamps
  std::size_t scans = 0;               ///< scan events emitted
  std::size_t empty_scans_dropped = 0; ///< images with nothing left to emit
  std::size_t landmark_sightings = 0;
  std::size_t robot_sightings = 0;     ///< counted whether kept or not
  std::size_t unknown_sightings = 0;   ///< barcodes in no table, always dropped
  std::map<int, std::size_t> unknown_barcodes;  ///< barcode -> rows
};

struct MrclamEventStream {
  std::vector<MrclamEvent> events;  ///< time-ordered; at equal times odometry comes first
  MrclamStreamCounts counts;
};

/// The merged, time-ordered stream of robot `robot` (1..5). Throws std::out_of_range
/// for a robot the data set does not hold.
MrclamEventStream mrclam_event_stream(const MrclamDataset& dataset, int robot,
                                      const MrclamStreamOptions& options = {});

// ---- Ground truth at arbitrary times ---------------------------------------------

/// Interpolates a sampled planar path: linear in x and y, along the shorter arc in
/// theta (so 3.1 -> -3.1 passes through pi, not 0), result wrapped to (-pi, pi].
class PlanarPoseInterpolator {
 public:
  /// `samples` must be non-empty, finite and not decreasing in time. Between two
  /// samples more than `max_gap` seconds apart there is no answer (the Vicon lost the
  /// robot). Throws std::invalid_argument otherwise.
  explicit PlanarPoseInterpolator(std::vector<MrclamPose> samples,
                                  double max_gap = std::numeric_limits<double>::infinity());

  /// The pose at `time`, or nullopt outside [start_time(), end_time()] or inside a
  /// gap longer than max_gap. At a repeated timestamp the later sample wins. O(1) for
  /// evenly spaced samples (a uniform time grid narrows the search), any query order.
  /// The object is immutable after construction: concurrent const calls are safe.
  std::optional<Eigen::Vector3d> at(double time) const;

  double start_time() const { return samples_.front().time; }
  double end_time() const { return samples_.back().time; }
  const std::vector<MrclamPose>& samples() const { return samples_; }

 private:
  /// The grid cell of a time in [start_time(), end_time()]; never decreases with time.
  std::size_t bucket_of(double time) const;

  std::vector<MrclamPose> samples_;
  double max_gap_;
  // Uniform grid over [start_time(), end_time()], one cell per sample: bucket_first_[b]
  // is the first sample whose cell is >= b (bucket_first_.back() = samples_.size()).
  double buckets_per_second_ = 0.0;  ///< 0: a single cell (no time span)
  std::vector<std::size_t> bucket_first_;
};

}  // namespace ekfslam
