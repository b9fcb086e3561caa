// swing.txt / axis.txt: round trip, the real swing_sample files, bad input rejected with
// the file and the line.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "ekfslam/io/swing_truth.hpp"
#include "ekfslam/testing/test_support.hpp"

namespace ekfslam::io {
namespace {

namespace fs = std::filesystem;
using ekfslam::testing::TempDir;
using ekfslam::testing::datasets_dir;

/// The real sample; throws (the test fails, never skips) when it is missing.
fs::path swing_sample_dir() {
  const fs::path dir = datasets_dir() / "swing_sample";
  if (!fs::is_regular_file(dir / "swing.txt") || !fs::is_regular_file(dir / "axis.txt")) {
    throw std::runtime_error("swing_sample not found at " + dir.string() +
                             " (expected swing_sample/swing.txt and axis.txt inside the datasets "
                             "folder; set EKFSLAM_DATASETS to the datasets folder)");
  }
  return dir;
}

/// The message of the runtime_error `call` throws ("" if none).
template <typename Call>
std::string error_of(Call&& call) {
  try {
    call();
  } catch (const std::runtime_error& error) {
    return error.what();
  }
  return "";
}

TEST(SwingTruth, RoundTrip) {
  const TempDir dir;
  std::vector<SwingTruthSample> samples;
  for (int i = 0; i < 50; ++i) {
    samples.push_back({i * 2, 0.05 * i, 400.0 * std::sin(0.1 * i) - 123.456789012});
  }
  const fs::path file = dir.path() / "swing.txt";
  write_swing_truth(file, samples);
  const auto read = read_swing_truth(file);
  ASSERT_EQ(read.size(), samples.size());
  for (std::size_t i = 0; i < samples.size(); ++i) {
    EXPECT_EQ(read[i].frame, samples[i].frame);
    EXPECT_NEAR(read[i].time_s, samples[i].time_s, 5e-7);
    EXPECT_NEAR(read[i].swing_deg, samples[i].swing_deg, 5e-10);
  }

  SwingAxis axis;
  axis.point = {0.457251569, 0.634945079, 5.479392297};
  axis.direction = Eigen::Vector3d(0.1, -2.0, -1.0);  // not unit: the writer normalises
  const fs::path axis_file = dir.path() / "axis.txt";
  write_swing_axis(axis_file, axis);
  const SwingAxis read_axis = read_swing_axis(axis_file);
  EXPECT_LT((read_axis.point - axis.point).norm(), 1e-15);
  EXPECT_LT((read_axis.direction - axis.direction.normalized()).norm(), 1e-15);
}

TEST(SwingTruth, WriterRefusesWhatWouldNotReadBack) {
  const TempDir dir;
  EXPECT_THROW(write_swing_truth(dir.path() / "a.txt", {{0, 0.0, 0.0}, {0, 0.1, 0.0}}),
               std::invalid_argument);
  EXPECT_THROW(write_swing_truth(dir.path() / "b.txt", {{0, 0.1, 0.0}, {1, 0.0, 0.0}}),
               std::invalid_argument);
  EXPECT_THROW(write_swing_truth(dir.path() / "c.txt", {{0, 0.0, std::nan("")}}),
               std::invalid_argument);
  SwingAxis zero;
  zero.direction.setZero();
  EXPECT_THROW(write_swing_axis(dir.path() / "axis.txt", zero), std::invalid_argument);
}

TEST(SwingTruth, ReadsSwingSample) {
  const fs::path dir = swing_sample_dir();
  const auto samples = read_swing_truth(dir / "swing.txt");
  ASSERT_EQ(samples.size(), 220u);  // one per image, README: 220 frames
  EXPECT_EQ(samples.front().frame, 0);
  EXPECT_EQ(samples.back().frame, 219);
  EXPECT_DOUBLE_EQ(samples.front().swing_deg, 0.0);
  EXPECT_NEAR(samples[58].time_s, 2.9, 1e-9);           // 20 frames/s
  EXPECT_NEAR(samples[58].swing_deg, 24.086459, 1e-9);  // as in the file
  double largest = 0.0, smallest = 0.0;
  for (const auto& s : samples) {
    largest = std::max(largest, s.swing_deg);
    smallest = std::min(smallest, s.swing_deg);
  }
  EXPECT_NEAR(largest, 25.0, 1e-6);  // the +/-25 deg calibration swing
  EXPECT_NEAR(smallest, -25.0, 0.5);

  const SwingAxis axis = read_swing_axis(dir / "axis.txt");
  EXPECT_NEAR(axis.direction.norm(), 1.0, 1e-12);
  EXPECT_NEAR(axis.direction.y(), -0.891554566, 1e-6);  // points roughly camera -y ("up")
  EXPECT_NEAR(axis.point.z(), 5.479392297, 1e-9);
}

TEST(SwingTruth, MissingFile) {
  const TempDir dir;
  const std::string swing = error_of([&] { read_swing_truth(dir.path() / "none.txt"); });
  EXPECT_NE(swing.find("none.txt: cannot open file"), std::string::npos) << swing;
  const std::string axis = error_of([&] { read_swing_axis(dir.path() / "none.txt"); });
  EXPECT_NE(axis.find("none.txt: cannot open file"), std::string::npos) << axis;
}

TEST(SwingTruth, BadSwingLinesNameFileAndLine) {
  const TempDir dir;
  struct Case {
    std::string contents;
    std::string expected;  // substring of the message after "swing.txt:"
  };
  const std::vector<Case> cases = {
      {"# frame time_s swing_deg\n0 0.0 0.0\n1 0.05 abc\n", "3: column 3 (swing_deg): 'abc'"},
      {"0 0.0 0.0\n1 0.05\n", "2: expected 3 fields"},
      {"0 0.0 0.0\n1 0.05 1.0\n1 0.10 2.0\n", "3: frame 1 does not increase"},
      {"0 0.0 0.0\n2 0.05 1.0\n1 0.10 2.0\n", "3: frame 1 does not increase"},
      {"0 0.0 0.0\n1 0.05 1.0\n2 0.04 2.0\n", "3: time 0.040000 goes backwards"},
      {"0.5 0.0 0.0\n", "1: column 1 (frame): '0.5' is not an integer"},
      {"-1 0.0 0.0\n", "1: column 1 (frame): -1 is out of range"},
      {"0 0.0 nan\n", "1: column 3 (swing_deg): non-finite"},
      {"", "1: empty file"},
      {"# only a comment\n", "1: no swing samples"},
  };
  for (const Case& c : cases) {
    const fs::path file = dir.write("swing.txt", c.contents);
    const std::string message = error_of([&] { read_swing_truth(file); });
    EXPECT_NE(message.find("swing.txt:" + c.expected), std::string::npos)
        << "contents:\n"
        << c.contents << "message: " << message;
  }
}

TEST(SwingTruth, BadAxisLinesNameFileAndLine) {
  const TempDir dir;
  struct Case {
    std::string contents;
    std::string expected;
  };
  const std::vector<Case> cases = {
      {"# point direction\n0 0 5 0 0 0\n", "2: axis direction (0 0 0) is zero"},
      {"0 0 5 0 -1\n", "1: expected 6 fields"},
      {"0 0 5 0 x 0\n", "1: column 5 (direction_y): 'x' is not a number"},
      {"0 0 5 0 -1 0\n0 0 5 0 -1 0\n", "2: more than one axis line"},
      {"#\n\n", "2: no axis line"},
  };
  for (const Case& c : cases) {
    const fs::path file = dir.write("axis.txt", c.contents);
    const std::string message = error_of([&] { read_swing_axis(file); });
    EXPECT_NE(message.find("axis.txt:" + c.expected), std::string::npos)
        << "contents:\n"
        << c.contents << "message: " << message;
  }
}

TEST(SwingTruth, AcceptsCrlfAndNormalisesDirection) {
  const TempDir dir;
  const fs::path swing = dir.write("swing.txt", "# c\r\n0 0.0 0.0\r\n1 0.05 0.5\r\n\r\n2 0.10 1");
  const auto samples = read_swing_truth(swing);
  ASSERT_EQ(samples.size(), 3u);
  EXPECT_DOUBLE_EQ(samples[2].swing_deg, 1.0);
  const fs::path axis = dir.write("axis.txt", "1 2 3 0 0 -2\n");
  const SwingAxis read = read_swing_axis(axis);
  EXPECT_EQ(read.direction, Eigen::Vector3d(0, 0, -1));
  EXPECT_EQ(read.point, Eigen::Vector3d(1, 2, 3));
}

}  // namespace
}  // namespace ekfslam::io
