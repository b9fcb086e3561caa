#include "ekfslam/io/kitti_odometry.hpp"

#include <fmt/format.h>

#include <array>
#include <cmath>
#include <limits>
#include <opencv2/imgcodecs.hpp>
#include <stdexcept>

#include "ekfslam/io/data_file_reader.hpp"

namespace ekfslam {
namespace fs = std::filesystem;

namespace {

using Projection = std::array<double, 12>;

bool nearly(double a, double b) { return std::abs(a - b) <= 1e-9 * std::max(1.0, std::abs(b)); }

}  // namespace

vision::RectifiedStereo read_kitti_calibration(const fs::path& calib_file) {
  DataFileReader reader(calib_file);
  std::optional<Projection> p0;
  std::optional<Projection> p1;
  std::size_t p0_line = 0;
  std::size_t p1_line = 0;
  while (reader.next_row()) {
    const std::string_view key = reader.fields().front();
    if (key.empty() || key.back() != ':') {
      reader.fail(fmt::format("expected '<name>: <numbers>', found '{}'", key));
    }
    if (key != "P0:" && key != "P1:") continue;  // P2, P3, Tr, ... are not used here
    reader.require_field_count(13, "name and a 3x4 projection matrix, row-major");
    Projection p{};
    for (std::size_t i = 0; i < 12; ++i) {
      p[i] = reader.number(i + 1, fmt::format("{}[{}][{}]", key.substr(0, 2), i / 4, i % 4));
    }
    if (key == "P0:") {
      if (p0) reader.fail("P0 given twice");
      p0 = p;
      p0_line = reader.line_number();
    } else {
      if (p1) reader.fail("P1 given twice");
      p1 = p;
      p1_line = reader.line_number();
    }
  }
  if (reader.rows_read() == 0) reader.fail_empty("projection matrices");
  if (!p0 || !p1) {
    throw std::runtime_error(fmt::format("{}: {} missing", calib_file.string(),
                                         !p0 ? "P0 (left projection)" : "P1 (right projection)"));
  }
  const auto fail_at = [&](std::size_t line, const std::string& what) {
    throw std::runtime_error(fmt::format("{}:{}: {}", calib_file.string(), line, what));
  };
  const Projection& a = *p0;
  const Projection& b = *p1;
  // [f 0 cx tx; 0 f cy 0; 0 0 1 0]
  const auto check_form = [&](const Projection& p, std::size_t line, const char* name) {
    if (!(p[0] > 0.0) || !nearly(p[5], p[0]) || p[1] != 0.0 || p[4] != 0.0 || p[8] != 0.0 ||
        p[9] != 0.0 || p[10] != 1.0 || p[7] != 0.0 || p[11] != 0.0) {
      fail_at(line, fmt::format("{} is not a rectified projection [f 0 cx -f·B; 0 f cy 0; 0 0 1 0] "
                                "with fx = fy > 0",
                                name));
    }
  };
  check_form(a, p0_line, "P0");
  check_form(b, p1_line, "P1");
  if (!nearly(a[0], b[0]) || !nearly(a[2], b[2]) || !nearly(a[6], b[6])) {
    fail_at(p1_line, "P1 has another focal length or principal point than P0 (not rectified)");
  }
  if (a[3] != 0.0) fail_at(p0_line, "P0 must have no translation (P0[0][3] = 0)");
  if (!(b[3] < 0.0)) fail_at(p1_line, "P1[0][3] must be -f·B < 0 (right camera to the right)");
  vision::RectifiedStereo rig;
  rig.f = a[0];
  rig.cx = a[2];
  rig.cy = a[6];
  rig.baseline = -b[3] / b[0];
  return rig;
}

KittiOdometrySequence read_kitti_odometry(const fs::path& directory) {
  if (!fs::is_directory(directory)) {
    throw std::runtime_error(fmt::format("{}: not a directory", directory.string()));
  }
  KittiOdometrySequence sequence;
  sequence.directory = directory;
  sequence.rig = read_kitti_calibration(directory / "calib.txt");
  const fs::path times_file = directory / "times.txt";
  DataFileReader times(times_file);
  double previous = -std::numeric_limits<double>::infinity();
  while (times.next_row()) {
    times.require_field_count(1, "time in seconds");
    const double time = times.number(0, "time");
    times.require_not_before(time, previous, "time");
    previous = time;
    const std::size_t index = sequence.frames.size();
    KittiStereoFrame frame;
    frame.time = time;
    const std::string name = fmt::format("{:06d}.png", index);
    frame.left_image = directory / "image_0" / name;
    frame.right_image = directory / "image_1" / name;
    for (const fs::path* image : {&frame.left_image, &frame.right_image}) {
      if (!fs::is_regular_file(*image)) {
        times.fail(fmt::format("frame {}: image {} is missing", index, image->string()));
      }
    }
    sequence.frames.push_back(std::move(frame));
  }
  if (sequence.frames.empty()) times.fail_empty("frame times");
  const cv::Mat first =
      cv::imread(sequence.frames.front().left_image.string(), cv::IMREAD_GRAYSCALE);
  if (first.empty()) {
    throw std::runtime_error(
        fmt::format("{}: cannot read image", sequence.frames.front().left_image.string()));
  }
  sequence.rig.width = first.cols;
  sequence.rig.height = first.rows;
  const fs::path poses_file = directory / "poses.txt";
  if (fs::exists(poses_file)) {
    sequence.poses = read_kitti_trajectory(poses_file, times_file);
  }
  return sequence;
}

}  // namespace ekfslam
