#include "ekfslam/io/mrclam.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <stdexcept>
#include <string>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/io/data_file_reader.hpp"

namespace ekfslam {
namespace {

namespace fs = std::filesystem;

int read_int_field(const DataFileReader& reader, std::size_t index, std::string_view name) {
  const std::int64_t value = reader.integer(index, name);
  if (value < 0 || value > std::numeric_limits<int>::max()) {
    reader.fail(fmt::format("column {} ({}): {} is out of range (expected 0..{})", index + 1, name,
                            value, std::numeric_limits<int>::max()));
  }
  return static_cast<int>(value);
}

/// Landmarks with the line each came from, for cross-file checks.
std::vector<MrclamLandmark> read_landmarks_with_lines(const fs::path& file,
                                                      std::vector<std::size_t>* lines) {
  DataFileReader reader(file);
  std::vector<MrclamLandmark> landmarks;
  std::set<int> subjects;
  while (reader.next_row()) {
    reader.require_field_count(5, "subject x y x_std_dev y_std_dev");
    MrclamLandmark landmark;
    landmark.subject = read_int_field(reader, 0, "subject");
    landmark.position = {reader.number(1, "x"), reader.number(2, "y")};
    landmark.std_dev = {reader.number(3, "x std dev"), reader.number(4, "y std dev")};
    if (landmark.std_dev.minCoeff() < 0.0) reader.fail("negative standard deviation");
    if (!subjects.insert(landmark.subject).second) {
      reader.fail(fmt::format("duplicate landmark subject {}", landmark.subject));
    }
    landmarks.push_back(landmark);
    if (lines) lines->push_back(reader.line_number());
  }
  if (landmarks.empty()) reader.fail_empty("landmarks");
  return landmarks;
}

fs::path robot_file(const fs::path& directory, int robot, std::string_view kind) {
  return directory / fmt::format("Robot{}_{}.dat", robot, kind);
}

}  // namespace

std::map<int, int> read_mrclam_barcodes(const fs::path& file) {
  DataFileReader reader(file);
  std::map<int, int> barcode_to_subject;
  std::set<int> subjects;
  while (reader.next_row()) {
    reader.require_field_count(2, "subject barcode");
    const int subject = read_int_field(reader, 0, "subject");
    const int barcode = read_int_field(reader, 1, "barcode");
    if (subject < 1) reader.fail(fmt::format("subject {} is not positive", subject));
    if (!subjects.insert(subject).second) reader.fail(fmt::format("duplicate subject {}", subject));
    if (!barcode_to_subject.emplace(barcode, subject).second) {
      reader.fail(fmt::format("duplicate barcode {} (already subject {})", barcode,
                              barcode_to_subject.at(barcode)));
    }
  }
  if (barcode_to_subject.empty()) reader.fail_empty("barcodes");
  return barcode_to_subject;
}

std::vector<MrclamLandmark> read_mrclam_landmarks(const fs::path& file) {
  return read_landmarks_with_lines(file, nullptr);
}

std::vector<MrclamOdometry> read_mrclam_odometry(const fs::path& file) {
  DataFileReader reader(file);
  std::vector<MrclamOdometry> rows;
  while (reader.next_row()) {
    reader.require_field_count(3, "time forward_velocity angular_velocity");
    MrclamOdometry row;
    row.time = reader.number(0, "time");
    row.velocity = {reader.number(1, "forward velocity"), reader.number(2, "angular velocity")};
    if (!rows.empty()) reader.require_not_before(row.time, rows.back().time);
    rows.push_back(row);
  }
  if (rows.empty()) reader.fail_empty("odometry rows");
  return rows;
}

std::vector<MrclamMeasurement> read_mrclam_measurements(const fs::path& file) {
  DataFileReader reader(file);
  std::vector<MrclamMeasurement> rows;
  while (reader.next_row()) {
    reader.require_field_count(4, "time barcode range bearing");
    MrclamMeasurement row;
    row.time = reader.number(0, "time");
    row.barcode = read_int_field(reader, 1, "barcode");
    row.range_bearing = {reader.number(2, "range"), reader.number(3, "bearing")};
    if (!(row.range_bearing(0) > 0.0)) {
      reader.fail(fmt::format("range {} is not positive", row.range_bearing(0)));
    }
    if (!rows.empty()) reader.require_not_before(row.time, rows.back().time);
    rows.push_back(row);
  }
  if (rows.empty()) reader.fail_empty("measurement rows");
  return rows;
}

std::vector<MrclamPose> read_mrclam_groundtruth(const fs::path& file) {
  DataFileReader reader(file);
  std::vector<MrclamPose> rows;
  while (reader.next_row()) {
    reader.require_field_count(4, "time x y orientation");
    MrclamPose row;
    row.time = reader.number(0, "time");
    row.pose = {reader.number(1, "x"), reader.number(2, "y"), reader.number(3, "orientation")};
    if (!rows.empty()) reader.require_not_before(row.time, rows.back().time);
    rows.push_back(row);
  }
  if (rows.empty()) reader.fail_empty("ground-truth poses");
  return rows;
}

const MrclamRobotData& MrclamDataset::robot(int id) const {
  if (id < 1 || static_cast<std::size_t>(id) > robots.size()) {
    throw std::out_of_range(fmt::format("MRCLAM robot {} not in the data set (1..{})", id, robots.size()));
  }
  return robots[static_cast<std::size_t>(id - 1)];
}

MrclamSubjectKind MrclamDataset::classify_barcode(int barcode, int* subject) const {
  const auto found = barcode_to_subject.find(barcode);
  if (found != barcode_to_subject.end()) {
    const int s = found->second;
    if (s >= 1 && s <= kMrclamRobotCount) {
      if (subject) *subject = s;
      return MrclamSubjectKind::kRobot;
    }
    if (landmark(s) != nullptr) {
      if (subject) *subject = s;
      return MrclamSubjectKind::kLandmark;
    }
  }
  if (subject) *subject = -1;
  return MrclamSubjectKind::kUnknown;
}

const MrclamLandmark* MrclamDataset::landmark(int subject) const {
  const auto found = std::find_if(landmarks.begin(), landmarks.end(),
                                  [subject](const MrclamLandmark& l) { return l.subject == subject; });
  return found == landmarks.end() ? nullptr : &*found;
}

MrclamDataset read_mrclam_dataset(const fs::path& directory) {
  MrclamDataset dataset;
  dataset.directory = directory;
  dataset.barcode_to_subject = read_mrclam_barcodes(directory / "Barcodes.dat");
  const fs::path landmark_file = directory / "Landmark_Groundtruth.dat";
  std::vector<std::size_t> lines;
  dataset.landmarks = read_landmarks_with_lines(landmark_file, &lines);
  std::set<int> subjects_with_barcodes;
  for (const auto& [barcode, subject] : dataset.barcode_to_subject) subjects_with_barcodes.insert(subject);
  for (std::size_t i = 0; i < dataset.landmarks.size(); ++i) {
    const int subject = dataset.landmarks[i].subject;
    if (subject >= 1 && subject <= kMrclamRobotCount) {
      throw std::runtime_error(fmt::format("{}:{}: landmark subject {} is a robot (subjects 1..{})",
                                           landmark_file.string(), lines[i], subject,
                                           kMrclamRobotCount));
    }
    if (subjects_with_barcodes.count(subject) == 0) {
      throw std::runtime_error(fmt::format("{}:{}: landmark subject {} has no barcode in {}",
                                           landmark_file.string(), lines[i], subject,
                                           (directory / "Barcodes.dat").string()));
    }
  }
  for (int robot = 1; robot <= kMrclamRobotCount; ++robot) {
    MrclamRobotData data;
    data.robot = robot;
    data.odometry = read_mrclam_odometry(robot_file(directory, robot, "Odometry"));
    data.measurements = read_mrclam_measurements(robot_file(directory, robot, "Measurement"));
    data.groundtruth = read_mrclam_groundtruth(robot_file(directory, robot, "Groundtruth"));
    dataset.robots.push_back(std::move(data));
  }
  return dataset;
}

MrclamEventStream mrclam_event_stream(const MrclamDataset& dataset, int robot,
                                      const MrclamStreamOptions& options) {
  const MrclamRobotData& data = dataset.robot(robot);
  MrclamEventStream stream;
  MrclamStreamCounts& counts = stream.counts;
  counts.odometry = data.odometry.size();
  counts.measurement_rows = data.measurements.size();

  // Scans first (grouping equal timestamps), then a merge with the odometry.
  std::vector<MrclamEvent> scans;
  const auto& rows = data.measurements;
  for (std::size_t begin = 0; begin < rows.size();) {
    std::size_t end = begin;
    while (end < rows.size() && rows[end].time == rows[begin].time) ++end;
    ++counts.images;
    MrclamEvent scan;
    scan.time = rows[begin].time;
    scan.kind = MrclamEvent::Kind::kScan;
    for (std::size_t i = begin; i < end; ++i) {
      int subject = -1;
      switch (dataset.classify_barcode(rows[i].barcode, &subject)) {
        case MrclamSubjectKind::kLandmark:
          ++counts.landmark_sightings;
          scan.scan.push_back({subject, false, rows[i].range_bearing});
          break;
        case MrclamSubjectKind::kRobot:
          ++counts.robot_sightings;
          if (options.keep_robot_sightings) scan.scan.push_back({subject, true, rows[i].range_bearing});
          break;
        case MrclamSubjectKind::kUnknown:
          ++counts.unknown_sightings;
          ++counts.unknown_barcodes[rows[i].barcode];
          break;
      }
    }
    if (scan.scan.empty()) {
      ++counts.empty_scans_dropped;
    } else {
      scans.push_back(std::move(scan));
    }
    begin = end;
  }
  counts.scans = scans.size();

  stream.events.reserve(data.odometry.size() + scans.size());
  std::size_t next_scan = 0;
  for (const MrclamOdometry& odometry : data.odometry) {
    // Scans strictly before this odometry row; at equal times odometry goes first.
    while (next_scan < scans.size() && scans[next_scan].time < odometry.time) {
      stream.events.push_back(std::move(scans[next_scan++]));
    }
    MrclamEvent event;
    event.time = odometry.time;
    event.kind = MrclamEvent::Kind::kOdometry;
    event.odometry = odometry.velocity;
    stream.events.push_back(std::move(event));
  }
  while (next_scan < scans.size()) stream.events.push_back(std::move(scans[next_scan++]));
  return stream;
}

PlanarPoseInterpolator::PlanarPoseInterpolator(std::vector<MrclamPose> samples, double max_gap)
    : samples_(std::move(samples)), max_gap_(max_gap) {
  if (samples_.empty()) throw std::invalid_argument("PlanarPoseInterpolator: no samples");
  if (!(max_gap_ > 0.0)) throw std::invalid_argument("PlanarPoseInterpolator: max_gap must be positive");
  for (std::size_t i = 0; i < samples_.size(); ++i) {
    if (!std::isfinite(samples_[i].time) || !samples_[i].pose.allFinite()) {
      throw std::invalid_argument(fmt::format("PlanarPoseInterpolator: sample {} is not finite", i));
    }
    if (i > 0 && samples_[i].time < samples_[i - 1].time) {
      throw std::invalid_argument(
          fmt::format("PlanarPoseInterpolator: sample {} goes back in time", i));
    }
  }
  const std::size_t buckets = samples_.size();
  const double span = end_time() - start_time();
  const double per_second = static_cast<double>(buckets) / span;
  if (span > 0.0 && std::isfinite(span) && std::isfinite(per_second)) {
    buckets_per_second_ = per_second;
  }
  bucket_first_.assign(buckets + 1, samples_.size());
  std::size_t next_bucket = 0;
  for (std::size_t i = 0; i < samples_.size(); ++i) {
    const std::size_t bucket = bucket_of(samples_[i].time);
    while (next_bucket <= bucket) bucket_first_[next_bucket++] = i;
  }
}

std::size_t PlanarPoseInterpolator::bucket_of(double time) const {
  // A rounded subtraction, a rounded product by a positive constant, truncation of a
  // non-negative value and a clamp: each is monotone, so the cell never decreases with time.
  if (buckets_per_second_ == 0.0) return 0;
  const std::size_t last = bucket_first_.size() - 2;
  const double cell = (time - start_time()) * buckets_per_second_;
  return cell < static_cast<double>(last) ? static_cast<std::size_t>(cell) : last;
}

std::optional<Eigen::Vector3d> PlanarPoseInterpolator::at(double time) const {
  if (!(time >= start_time() && time <= end_time())) return std::nullopt;  // also NaN
  // First sample after `time`; the one before it is at or before `time`. Samples in
  // earlier cells are before `time` and samples in later cells after it (bucket_of is
  // monotone), so that sample lies in [first of this cell, first of the next cell]: the
  // same one a search over all samples finds.
  const std::size_t bucket = bucket_of(time);
  const auto first = samples_.begin() + static_cast<std::ptrdiff_t>(bucket_first_[bucket]);
  const auto last = samples_.begin() + static_cast<std::ptrdiff_t>(bucket_first_[bucket + 1]);
  const auto after = std::upper_bound(first, last, time,
                                      [](double t, const MrclamPose& s) { return t < s.time; });
  const MrclamPose& before = *(after - 1);
  const auto wrapped = [](const Eigen::Vector3d& p) {
    return Eigen::Vector3d(p(0), p(1), wrap_angle(p(2)));
  };
  if (before.time == time || after == samples_.end()) return wrapped(before.pose);
  const double span = after->time - before.time;
  if (span > max_gap_) return std::nullopt;
  const double s = (time - before.time) / span;
  const Eigen::Vector3d& a = before.pose;
  const Eigen::Vector3d& b = after->pose;
  return Eigen::Vector3d(a(0) + s * (b(0) - a(0)), a(1) + s * (b(1) - a(1)),
                         wrap_angle(a(2) + s * wrap_angle(b(2) - a(2))));
}

}  // namespace ekfslam
