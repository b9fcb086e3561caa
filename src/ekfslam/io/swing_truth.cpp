#include "ekfslam/io/swing_truth.hpp"

#include <fmt/format.h>

#include <cmath>
#include <fstream>
#include <limits>
#include <optional>
#include <stdexcept>

#include "ekfslam/io/data_file_reader.hpp"

namespace ekfslam::io {
namespace {

namespace fs = std::filesystem;

constexpr double kMinDirectionNorm = 1e-9;

std::ofstream open_for_writing(const fs::path& file) {
  std::ofstream stream(file);
  if (!stream) {
    throw std::runtime_error(fmt::format("{}: cannot open file for writing", file.string()));
  }
  return stream;
}

void finish_writing(std::ofstream& stream, const fs::path& file) {
  stream.flush();
  if (!stream) throw std::runtime_error(fmt::format("{}: write failed", file.string()));
}

}  // namespace

std::vector<SwingTruthSample> read_swing_truth(const fs::path& swing_txt) {
  DataFileReader reader(swing_txt);
  std::vector<SwingTruthSample> samples;
  while (reader.next_row()) {
    reader.require_field_count(3, "frame time_s swing_deg");
    const std::int64_t frame = reader.integer(0, "frame");
    if (frame < 0 || frame > std::numeric_limits<int>::max()) {
      reader.fail(fmt::format("column 1 (frame): {} is out of range (expected 0..{})", frame,
                              std::numeric_limits<int>::max()));
    }
    SwingTruthSample sample;
    sample.frame = static_cast<int>(frame);
    sample.time_s = reader.number(1, "time_s");
    sample.swing_deg = reader.number(2, "swing_deg");
    if (!samples.empty()) {
      if (sample.frame <= samples.back().frame) {
        reader.fail(fmt::format("frame {} does not increase (previous {})", sample.frame,
                                samples.back().frame));
      }
      reader.require_not_before(sample.time_s, samples.back().time_s, "time");
    }
    samples.push_back(sample);
  }
  if (samples.empty()) reader.fail_empty("swing samples");
  return samples;
}

void write_swing_truth(const fs::path& swing_txt, const std::vector<SwingTruthSample>& samples) {
  for (std::size_t i = 0; i < samples.size(); ++i) {
    const SwingTruthSample& s = samples[i];
    if (s.frame < 0 || !std::isfinite(s.time_s) || !std::isfinite(s.swing_deg)) {
      throw std::invalid_argument(
          fmt::format("write_swing_truth({}): sample {} has a negative frame or a non-finite "
                      "value",
                      swing_txt.string(), i));
    }
    if (i > 0 && (s.frame <= samples[i - 1].frame || s.time_s < samples[i - 1].time_s)) {
      throw std::invalid_argument(fmt::format(
          "write_swing_truth({}): sample {} (frame {}, time {}) does not follow frame {}, time {}",
          swing_txt.string(), i, s.frame, s.time_s, samples[i - 1].frame, samples[i - 1].time_s));
    }
  }
  std::ofstream stream = open_for_writing(swing_txt);
  stream << "# frame time_s swing_deg\n";
  for (const SwingTruthSample& s : samples) {
    stream << fmt::format("{} {:.6f} {:.9f}\n", s.frame, s.time_s, s.swing_deg);
  }
  finish_writing(stream, swing_txt);
}

SwingAxis read_swing_axis(const fs::path& axis_txt) {
  DataFileReader reader(axis_txt);
  std::optional<SwingAxis> axis;
  while (reader.next_row()) {
    if (axis) reader.fail("more than one axis line");
    reader.require_field_count(6, "point_x point_y point_z direction_x direction_y direction_z");
    SwingAxis read;
    read.point = {reader.number(0, "point_x"), reader.number(1, "point_y"),
                  reader.number(2, "point_z")};
    const Eigen::Vector3d direction(reader.number(3, "direction_x"),
                                    reader.number(4, "direction_y"),
                                    reader.number(5, "direction_z"));
    const double norm = direction.norm();
    if (!(norm >= kMinDirectionNorm)) {
      reader.fail(fmt::format("axis direction ({} {} {}) is zero", direction.x(), direction.y(),
                              direction.z()));
    }
    read.direction = direction / norm;
    axis = read;
  }
  if (!axis) reader.fail_empty("axis line");
  return *axis;
}

void write_swing_axis(const fs::path& axis_txt, const SwingAxis& axis) {
  const double norm = axis.direction.norm();
  if (!axis.point.allFinite() || !axis.direction.allFinite() || !(norm >= kMinDirectionNorm)) {
    throw std::invalid_argument(fmt::format(
        "write_swing_axis({}): the axis needs a finite point and a non-zero finite direction",
        axis_txt.string()));
  }
  const Eigen::Vector3d d = axis.direction / norm;
  std::ofstream stream = open_for_writing(axis_txt);
  stream << "# point_xyz direction_xyz in frame-0 left-camera coordinates (m)\n";
  stream << fmt::format("{:.17g} {:.17g} {:.17g} {:.17g} {:.17g} {:.17g}\n", axis.point.x(),
                        axis.point.y(), axis.point.z(), d.x(), d.y(), d.z());
  finish_writing(stream, axis_txt);
}

}  // namespace ekfslam::io
