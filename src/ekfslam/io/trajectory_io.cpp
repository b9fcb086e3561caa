#include "ekfslam/io/trajectory_io.hpp"

#include <fmt/format.h>

#include <array>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <stdexcept>
#include <string>
#include <system_error>

namespace ekfslam {
namespace {

namespace fs = std::filesystem;

[[noreturn]] void fail_at(const fs::path& file, std::size_t line, std::string_view what) {
  throw std::runtime_error(fmt::format("{}:{}: {}", file.string(), line, what));
}

/// Reads a text file line by line, counting lines (1-based) and hiding CR of CRLF files.
class LineReader {
 public:
  explicit LineReader(const fs::path& file) : file_(file), stream_(file) {
    if (!stream_) throw std::runtime_error(fmt::format("{}: cannot open file", file.string()));
  }

  /// Next line, or false at the end of the file.
  bool next(std::string_view& line) {
    if (!std::getline(stream_, buffer_)) {
      if (stream_.bad()) fail_at(file_, line_number_ + 1, "read error");
      return false;
    }
    ++line_number_;
    if (!buffer_.empty() && buffer_.back() == '\r') buffer_.pop_back();
    line = buffer_;
    return true;
  }

  std::size_t line_number() const { return line_number_; }
  const fs::path& file() const { return file_; }

  [[noreturn]] void fail(std::string_view what) const { fail_at(file_, line_number_, what); }

  /// For a file that held no data row: names the last line read (line 1 if none).
  [[noreturn]] void fail_empty(std::string_view what) const {
    fail_at(file_, line_number_ == 0 ? 1 : line_number_,
            line_number_ == 0 ? fmt::format("empty file: no {}", what)
                              : fmt::format("no {} in {} line(s) (only comments and blank lines)",
                                            what, line_number_));
  }

 private:
  fs::path file_;
  std::ifstream stream_;
  std::string buffer_;
  std::size_t line_number_ = 0;
};

bool is_blank(char c) { return c == ' ' || c == '\t' || c == '\v' || c == '\f'; }

std::string_view trim(std::string_view text) {
  while (!text.empty() && is_blank(text.front())) text.remove_prefix(1);
  while (!text.empty() && is_blank(text.back())) text.remove_suffix(1);
  return text;
}

/// Blank lines and '#' comments carry no data.
bool is_data_line(std::string_view line) {
  const std::string_view content = trim(line);
  return !content.empty() && content.front() != '#';
}

std::vector<std::string_view> split_on_whitespace(std::string_view line) {
  std::vector<std::string_view> fields;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && is_blank(line[i])) ++i;
    const std::size_t start = i;
    while (i < line.size() && !is_blank(line[i])) ++i;
    if (i > start) fields.push_back(line.substr(start, i - start));
  }
  return fields;
}

std::vector<std::string_view> split_on_commas(std::string_view line) {
  std::vector<std::string_view> fields;
  std::size_t start = 0;
  while (true) {
    const std::size_t comma = line.find(',', start);
    fields.push_back(trim(line.substr(start, comma - start)));
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
  return fields;
}

/// A finite decimal number filling the whole field.
double parse_number(const LineReader& reader, std::string_view field, std::size_t column,
                    std::string_view column_name) {
  std::string_view digits = field;
  if (!digits.empty() && digits.front() == '+') digits.remove_prefix(1);  // from_chars refuses '+'
  double value = 0.0;
  const auto [end, error] = std::from_chars(digits.data(), digits.data() + digits.size(), value);
  if (error != std::errc{} || end != digits.data() + digits.size() || digits.empty()) {
    reader.fail(fmt::format("column {} ({}): '{}' is not a number", column, column_name, field));
  }
  if (!std::isfinite(value)) {
    reader.fail(fmt::format("column {} ({}): non-finite value '{}'", column, column_name, field));
  }
  return value;
}

void require_field_count(const LineReader& reader, const std::vector<std::string_view>& fields,
                         std::size_t expected, std::string_view layout) {
  if (fields.size() != expected) {
    reader.fail(fmt::format("expected {} fields ({}), found {}", expected, layout, fields.size()));
  }
}

void require_time_not_decreasing(const LineReader& reader, const Trajectory& trajectory,
                                 double time) {
  if (!trajectory.empty() && time < trajectory.back().time) {
    reader.fail(fmt::format("timestamp {:.9f} goes backwards (previous {:.9f})", time,
                            trajectory.back().time));
  }
}

/// A unit rotation from a quaternion read from a file, normalised if it is close to unit.
Eigen::Matrix3d rotation_from_quaternion(const LineReader& reader, double w, double x, double y,
                                         double z) {
  const Eigen::Quaterniond q(w, x, y, z);
  const double norm = q.norm();
  if (norm == 0.0) reader.fail("zero quaternion");
  if (std::abs(norm - 1.0) > kQuaternionNormTolerance) {
    reader.fail(fmt::format("quaternion norm {:.6g} is not close to 1 (tolerance {})", norm,
                            kQuaternionNormTolerance));
  }
  return q.normalized().toRotationMatrix();
}

Eigen::Isometry3d make_pose(const Eigen::Matrix3d& rotation, const Eigen::Vector3d& position) {
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = rotation;
  pose.translation() = position;
  return pose;
}

std::vector<double> read_kitti_times(const fs::path& times_file) {
  LineReader reader(times_file);
  std::vector<double> times;
  std::string_view line;
  while (reader.next(line)) {
    if (!is_data_line(line)) continue;
    const auto fields = split_on_whitespace(line);
    require_field_count(reader, fields, 1, "one time in seconds");
    const double time = parse_number(reader, fields[0], 1, "time");
    if (!times.empty() && time < times.back()) {
      reader.fail(fmt::format("time {:.9f} goes backwards (previous {:.9f})", time, times.back()));
    }
    times.push_back(time);
  }
  if (times.empty()) reader.fail_empty("times");
  return times;
}

/// `times` empty means frame-index times.
Trajectory read_kitti_poses(const fs::path& poses_file, const std::vector<double>& times,
                            const fs::path& times_file) {
  static constexpr std::array<std::string_view, 12> kNames = {
      "r11", "r12", "r13", "tx", "r21", "r22", "r23", "ty", "r31", "r32", "r33", "tz"};
  LineReader reader(poses_file);
  Trajectory trajectory;
  std::string_view line;
  while (reader.next(line)) {
    if (!is_data_line(line)) continue;
    const auto fields = split_on_whitespace(line);
    require_field_count(reader, fields, 12, "3x4 row-major [R|t]");
    Eigen::Matrix<double, 3, 4> matrix;
    for (std::size_t k = 0; k < 12; ++k) {
      matrix(static_cast<Eigen::Index>(k / 4), static_cast<Eigen::Index>(k % 4)) =
          parse_number(reader, fields[k], k + 1, kNames[k]);
    }
    const Eigen::Matrix3d rotation = matrix.leftCols<3>();
    const double orthonormality_error =
        (rotation.transpose() * rotation - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
    if (orthonormality_error > kRotationOrthonormalityTolerance) {
      reader.fail(fmt::format("rotation part is not orthonormal (max |R^T R - I| = {:.3g})",
                              orthonormality_error));
    }
    if (rotation.determinant() <= 0.0) reader.fail("rotation part has a non-positive determinant");

    double time = static_cast<double>(trajectory.size());
    if (!times.empty()) {
      if (trajectory.size() >= times.size()) {
        reader.fail(fmt::format("no time for this pose: {} has only {} time(s)",
                                times_file.string(), times.size()));
      }
      time = times[trajectory.size()];
    }
    trajectory.push_back({time, make_pose(rotation, matrix.col(3))});
  }
  if (trajectory.empty()) reader.fail_empty("poses");
  if (!times.empty() && times.size() != trajectory.size()) {
    // Name the first surplus line of the times file.
    LineReader times_reader(times_file);
    std::size_t data_lines = 0;
    while (times_reader.next(line)) {
      if (is_data_line(line) && ++data_lines > trajectory.size()) break;
    }
    times_reader.fail(fmt::format("more times than poses: {} has {} pose(s)",
                                  poses_file.string(), trajectory.size()));
  }
  return trajectory;
}

std::ofstream open_for_writing(const fs::path& file) {
  std::ofstream stream(file);
  if (!stream) throw std::runtime_error(fmt::format("{}: cannot open file for writing", file.string()));
  return stream;
}

void finish_writing(std::ofstream& stream, const fs::path& file) {
  stream.flush();
  if (!stream) throw std::runtime_error(fmt::format("{}: write failed", file.string()));
}

}  // namespace

TrajectoryFormat parse_trajectory_format(std::string_view name) {
  if (name == "tum") return TrajectoryFormat::kTum;
  if (name == "kitti") return TrajectoryFormat::kKitti;
  if (name == "euroc") return TrajectoryFormat::kEuroc;
  throw std::invalid_argument(
      fmt::format("unknown trajectory format '{}' (expected tum, kitti or euroc)", name));
}

Trajectory read_tum_trajectory(const fs::path& file) {
  static constexpr std::array<std::string_view, 8> kNames = {"timestamp", "tx", "ty", "tz",
                                                             "qx",        "qy", "qz", "qw"};
  LineReader reader(file);
  Trajectory trajectory;
  std::string_view line;
  while (reader.next(line)) {
    if (!is_data_line(line)) continue;
    const auto fields = split_on_whitespace(line);
    require_field_count(reader, fields, 8, "t tx ty tz qx qy qz qw");
    std::array<double, 8> values{};
    for (std::size_t k = 0; k < 8; ++k) values[k] = parse_number(reader, fields[k], k + 1, kNames[k]);
    require_time_not_decreasing(reader, trajectory, values[0]);
    const Eigen::Matrix3d rotation =
        rotation_from_quaternion(reader, values[7], values[4], values[5], values[6]);
    trajectory.push_back(
        {values[0], make_pose(rotation, Eigen::Vector3d(values[1], values[2], values[3]))});
  }
  if (trajectory.empty()) reader.fail_empty("poses");
  return trajectory;
}

Trajectory read_kitti_trajectory(const fs::path& poses_file) {
  return read_kitti_poses(poses_file, {}, {});
}

Trajectory read_kitti_trajectory(const fs::path& poses_file, const fs::path& times_file) {
  return read_kitti_poses(poses_file, read_kitti_times(times_file), times_file);
}

Trajectory read_euroc_trajectory(const fs::path& file) {
  static constexpr std::array<std::string_view, 8> kNames = {
      "timestamp [ns]", "p_x", "p_y", "p_z", "q_w", "q_x", "q_y", "q_z"};
  LineReader reader(file);
  Trajectory trajectory;
  std::string_view line;
  while (reader.next(line)) {
    if (!is_data_line(line)) continue;
    const auto fields = split_on_commas(line);
    if (fields.size() < 8) {
      reader.fail(fmt::format(
          "expected at least 8 comma-separated fields (timestamp [ns], p_x, p_y, p_z, q_w, q_x, "
          "q_y, q_z), found {}",
          fields.size()));
    }
    std::int64_t nanoseconds = 0;
    const std::string_view stamp = fields[0];
    const auto [end, error] =
        std::from_chars(stamp.data(), stamp.data() + stamp.size(), nanoseconds);
    if (error != std::errc{} || end != stamp.data() + stamp.size() || stamp.empty()) {
      reader.fail(fmt::format("column 1 ({}): '{}' is not an integer number of nanoseconds",
                              kNames[0], stamp));
    }
    // Whole seconds and the remainder separately, so no digit is lost before the
    // one unavoidable rounding to double.
    constexpr std::int64_t kNanosecondsPerSecond = 1'000'000'000;
    const double time =
        static_cast<double>(nanoseconds / kNanosecondsPerSecond) +
        static_cast<double>(nanoseconds % kNanosecondsPerSecond) * 1e-9;
    std::array<double, 8> values{};
    for (std::size_t k = 1; k < 8; ++k) values[k] = parse_number(reader, fields[k], k + 1, kNames[k]);
    require_time_not_decreasing(reader, trajectory, time);
    const Eigen::Matrix3d rotation =
        rotation_from_quaternion(reader, values[4], values[5], values[6], values[7]);
    trajectory.push_back(
        {time, make_pose(rotation, Eigen::Vector3d(values[1], values[2], values[3]))});
  }
  if (trajectory.empty()) reader.fail_empty("poses");
  return trajectory;
}

Trajectory read_trajectory(const fs::path& file, TrajectoryFormat format) {
  switch (format) {
    case TrajectoryFormat::kTum:
      return read_tum_trajectory(file);
    case TrajectoryFormat::kKitti:
      return read_kitti_trajectory(file);
    case TrajectoryFormat::kEuroc:
      return read_euroc_trajectory(file);
  }
  throw std::invalid_argument("read_trajectory: unknown format");
}

void write_tum_trajectory(const fs::path& file, const Trajectory& trajectory) {
  std::ofstream stream = open_for_writing(file);
  stream << "# timestamp tx ty tz qx qy qz qw\n";
  for (const StampedPose& stamped : trajectory) {
    Eigen::Quaterniond q(stamped.pose.rotation());
    if (q.w() < 0.0) q.coeffs() = -q.coeffs();  // one canonical sign of the double cover
    const Eigen::Vector3d& p = stamped.pose.translation();
    stream << fmt::format("{:.9f} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g}\n",
                          stamped.time, p.x(), p.y(), p.z(), q.x(), q.y(), q.z(), q.w());
  }
  finish_writing(stream, file);
}

void write_kitti_trajectory(const fs::path& file, const Trajectory& trajectory) {
  std::ofstream stream = open_for_writing(file);
  for (const StampedPose& stamped : trajectory) {
    const Eigen::Matrix4d& m = stamped.pose.matrix();
    stream << fmt::format(
        "{:.17g} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g} "
        "{:.17g}\n",
        m(0, 0), m(0, 1), m(0, 2), m(0, 3), m(1, 0), m(1, 1), m(1, 2), m(1, 3), m(2, 0), m(2, 1),
        m(2, 2), m(2, 3));
  }
  finish_writing(stream, file);
}

void write_kitti_times(const fs::path& file, const Trajectory& trajectory) {
  std::ofstream stream = open_for_writing(file);
  for (const StampedPose& stamped : trajectory) stream << fmt::format("{:.9f}\n", stamped.time);
  finish_writing(stream, file);
}

Trajectory planar_trajectory(const std::vector<PlanarStampedPose>& rows) {
  Trajectory trajectory;
  trajectory.reserve(rows.size());
  for (const PlanarStampedPose& row : rows) {
    const Eigen::Matrix3d rotation =
        Eigen::AngleAxisd(row.theta, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    trajectory.push_back({row.time, make_pose(rotation, Eigen::Vector3d(row.x, row.y, 0.0))});
  }
  return trajectory;
}

}  // namespace ekfslam
