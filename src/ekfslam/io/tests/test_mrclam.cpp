// MRCLAM reader: bad files rejected with file and line, the real Dataset6 read with
// its known figures, the merged event stream, the ground-truth interpolator.

#include "ekfslam/io/mrclam.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <numbers>
#include <optional>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/testing/test_support.hpp"

namespace ekfslam {
namespace {

namespace fs = std::filesystem;
using ekfslam::testing::TempDir;
using ekfslam::testing::datasets_dir;
constexpr double kPi = std::numbers::pi;

/// The real data set; throws (the test fails, never skips) when it is missing.
fs::path mrclam_dir() {
  const fs::path dir = datasets_dir() / "mrclam" / "MRCLAM_Dataset6";
  if (!fs::is_regular_file(dir / "Barcodes.dat")) {
    throw std::runtime_error("MRCLAM Dataset6 not found at " + dir.string() +
                             " (expected mrclam/MRCLAM_Dataset6/Barcodes.dat inside the datasets "
                             "folder; set EKFSLAM_DATASETS to the datasets folder)");
  }
  return dir;
}

/// Read once for all tests of this file.
const MrclamDataset& dataset6() {
  static const MrclamDataset dataset = read_mrclam_dataset(mrclam_dir());
  return dataset;
}

/// Runs `read` and checks it throws std::runtime_error starting "<file>:<line>:" and
/// containing `needle`.
void expect_error_at(const std::function<void()>& read, const fs::path& file, std::size_t line,
                     const std::string& needle) {
  try {
    read();
    ADD_FAILURE() << "no exception for " << file << " (expected line " << line << ": " << needle << ")";
  } catch (const std::runtime_error& error) {
    const std::string message = error.what();
    const std::string prefix = file.string() + ":" + std::to_string(line) + ":";
    EXPECT_EQ(message.rfind(prefix, 0), 0u) << "message: " << message << "\nexpected prefix: " << prefix;
    EXPECT_NE(message.find(needle), std::string::npos) << "message: " << message << "\nexpected: " << needle;
  }
}

const std::string kOdometryHeader =
    "# UTIAS Multi-Robot Cooperative Localization and Mapping Dataset\n"
    "# Time [s]    forward velocity [m/s]    angular velocity[rad/s]\n";
const std::string kMeasurementHeader = "# Time [s]    Subject #    range [m]    bearing [rad]\n";
const std::string kGroundtruthHeader = "# Time [s]    x [m]    y [m]    orientation [rad]\n";

// ---- Bad input ---------------------------------------------------------------------

struct BadFileCase {
  std::string name;
  std::function<void(const fs::path&)> read;
  std::string contents;
  std::size_t line;
  std::string needle;
};

std::vector<BadFileCase> bad_file_cases() {
  const auto odometry = [](const fs::path& f) { read_mrclam_odometry(f); };
  const auto measurements = [](const fs::path& f) { read_mrclam_measurements(f); };
  const auto groundtruth = [](const fs::path& f) { read_mrclam_groundtruth(f); };
  const auto barcodes = [](const fs::path& f) { read_mrclam_barcodes(f); };
  const auto landmarks = [](const fs::path& f) { read_mrclam_landmarks(f); };
  return {
      // Odometry
      {"odometry_empty", odometry, "", 1, "empty file"},
      {"odometry_comments_only", odometry, kOdometryHeader + "\n", 3, "no odometry rows"},
      {"odometry_truncated_last_row", odometry,
       kOdometryHeader + "1248444187.156 \t 0.086 \t -0.398\n1248444187.186 \t 0.08", 4,
       "expected 3 fields"},
      {"odometry_extra_column", odometry, kOdometryHeader + "1.0 0.1 0.2 0.3\n", 3,
       "expected 3 fields"},
      {"odometry_non_numeric", odometry, kOdometryHeader + "1.0 0.1 0.2\n2.0 fast 0.2\n", 4,
       "column 2 (forward velocity): 'fast' is not a number"},
      {"odometry_corrupt_number", odometry, kOdometryHeader + "1.0 0.1 0.2\n2.0.1 0.1 0.2\n", 4,
       "column 1 (time): '2.0.1' is not a number"},
      {"odometry_nan", odometry, kOdometryHeader + "1.0 0.1 nan\n", 3, "non-finite value 'nan'"},
      {"odometry_inf", odometry, kOdometryHeader + "1.0 inf 0.1\n", 3, "non-finite"},
      {"odometry_overflow", odometry, kOdometryHeader + "1.0 1e999 0.1\n", 3, "out of the range"},
      {"odometry_time_backwards", odometry,
       kOdometryHeader + "10.0 0.1 0.2\n10.0 0.1 0.2\n9.5 0.1 0.2\n", 5, "goes backwards"},
      // Measurements
      {"measurement_empty", measurements, "", 1, "empty file"},
      {"measurement_missing_column", measurements, kMeasurementHeader + "1.0 14 3.7\n", 2,
       "expected 4 fields (time barcode range bearing), found 3"},
      {"measurement_fractional_barcode", measurements, kMeasurementHeader + "1.0 14.5 3.7 0.1\n", 2,
       "column 2 (barcode): '14.5' is not an integer"},
      {"measurement_negative_barcode", measurements, kMeasurementHeader + "1.0 -3 3.7 0.1\n", 2,
       "out of range"},
      {"measurement_nan_bearing", measurements, kMeasurementHeader + "1.0 14 3.7 NaN\n", 2,
       "non-finite"},
      {"measurement_zero_range", measurements, kMeasurementHeader + "1.0 14 0 0.1\n", 2,
       "not positive"},
      {"measurement_time_backwards", measurements,
       kMeasurementHeader + "2.0 14 3.7 0.1\n2.0 90 6.7 0.0\n\n1.5 14 3.7 0.1\n", 5,
       "goes backwards"},
      // Ground truth
      {"groundtruth_empty", groundtruth, "", 1, "empty file"},
      {"groundtruth_wrong_columns", groundtruth, kGroundtruthHeader + "1.0 2.0 3.0\n", 2,
       "expected 4 fields"},
      {"groundtruth_garbage", groundtruth, kGroundtruthHeader + "1.0 2.0 3.0 0.1\n\x01\x02\x03 1 2 3\n",
       3, "is not a number"},
      {"groundtruth_time_backwards", groundtruth,
       kGroundtruthHeader + "1.0 2.0 3.0 0.1\n0.9 2.0 3.0 0.1\n", 3, "goes backwards"},
      // Barcodes
      {"barcodes_empty", barcodes, "", 1, "empty file"},
      {"barcodes_wrong_columns", barcodes, "# Subject #    Barcode #\n  1 \t 5 \t 7\n", 2,
       "expected 2 fields"},
      {"barcodes_duplicate_barcode", barcodes, "1 5\n2 14\n3 5\n", 3, "duplicate barcode 5"},
      {"barcodes_duplicate_subject", barcodes, "1 5\n1 14\n", 2, "duplicate subject 1"},
      {"barcodes_non_integer", barcodes, "1 5\n2 x14\n", 2, "is not an integer"},
      {"barcodes_zero_subject", barcodes, "0 5\n", 1, "not positive"},
      // Landmarks
      {"landmarks_empty", landmarks, "", 1, "empty file"},
      {"landmarks_truncated", landmarks, "6 0.58 -4.28 0.00004 0.0002\n7 0.68 -4.44\n", 2,
       "expected 5 fields"},
      {"landmarks_negative_std_dev", landmarks, "6 0.58 -4.28 -0.1 0.0002\n", 1, "negative"},
      {"landmarks_duplicate", landmarks, "6 0.58 -4.28 0.1 0.1\n6 0.68 -4.44 0.1 0.1\n", 2,
       "duplicate landmark subject 6"},
      {"landmarks_nan", landmarks, "6 nan -4.28 0.1 0.1\n", 1, "non-finite"},
  };
}

TEST(MrclamBadInput, EveryCaseNamesFileAndLine) {
  const TempDir dir;
  for (const BadFileCase& c : bad_file_cases()) {
    SCOPED_TRACE(c.name);
    const fs::path file = dir.write(c.name + ".dat", c.contents);
    expect_error_at([&] { c.read(file); }, file, c.line, c.needle);
  }
}

TEST(MrclamBadInput, MissingFilesNameTheFile) {
  const TempDir dir;
  const fs::path missing = dir.path() / "Robot1_Odometry.dat";
  for (const auto& read : std::vector<std::function<void()>>{
           [&] { read_mrclam_odometry(missing); }, [&] { read_mrclam_measurements(missing); },
           [&] { read_mrclam_groundtruth(missing); }, [&] { read_mrclam_barcodes(missing); },
           [&] { read_mrclam_landmarks(missing); }}) {
    try {
      read();
      ADD_FAILURE() << "no exception for a missing file";
    } catch (const std::runtime_error& error) {
      EXPECT_EQ(std::string(error.what()), missing.string() + ": cannot open file");
    }
  }
  // A whole data set folder with a file missing names that file.
  const fs::path folder = dir.path() / "partial";
  fs::create_directories(folder);
  std::ofstream(folder / "Barcodes.dat") << "1 5\n6 63\n";
  std::ofstream(folder / "Landmark_Groundtruth.dat") << "6 0.5 -4.2 0.1 0.1\n";
  try {
    read_mrclam_dataset(folder);
    ADD_FAILURE() << "no exception for a partial data set";
  } catch (const std::runtime_error& error) {
    EXPECT_EQ(std::string(error.what()), (folder / "Robot1_Odometry.dat").string() + ": cannot open file");
  }
}

TEST(MrclamBadInput, CrossFileChecksNameTheLandmarkLine) {
  const TempDir dir;
  const auto write_set = [&](const std::string& landmarks) {
    dir.write("Barcodes.dat", "1 5\n2 14\n3 41\n4 32\n5 23\n6 63\n7 81\n");
    dir.write("Landmark_Groundtruth.dat", landmarks);
  };
  write_set("# header\n6 0.5 -4.2 0.1 0.1\n3 0.7 -4.4 0.1 0.1\n");
  expect_error_at([&] { read_mrclam_dataset(dir.path()); }, dir.path() / "Landmark_Groundtruth.dat", 3,
                  "landmark subject 3 is a robot");
  write_set("6 0.5 -4.2 0.1 0.1\n7 0.7 -4.4 0.1 0.1\n8 0.8 -4.4 0.1 0.1\n");
  expect_error_at([&] { read_mrclam_dataset(dir.path()); }, dir.path() / "Landmark_Groundtruth.dat", 3,
                  "landmark subject 8 has no barcode");
}

TEST(MrclamReaders, AcceptCommentsBlankLinesCrlfAndRepeatedTimes) {
  const TempDir dir;
  const fs::path file = dir.write(
      "odometry.dat", kOdometryHeader + "\r\n  1.5 \t 0.086 \t -0.398\r\n\r\n1.5 0.067 +0.000\r\n2 0 0");
  const auto rows = read_mrclam_odometry(file);
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[0].time, 1.5);
  EXPECT_EQ(rows[0].velocity, Eigen::Vector2d(0.086, -0.398));
  EXPECT_EQ(rows[1].velocity, Eigen::Vector2d(0.067, 0.0));
  EXPECT_EQ(rows[2].time, 2.0);
}

// ---- Event stream on a small made-up data set --------------------------------------

MrclamDataset tiny_dataset() {
  MrclamDataset d;
  d.barcode_to_subject = {{5, 1}, {14, 2}, {63, 6}, {81, 7}};
  d.landmarks = {{6, {1.0, 2.0}, {0.0, 0.0}}, {7, {3.0, 4.0}, {0.0, 0.0}}};
  MrclamRobotData robot;
  robot.robot = 1;
  robot.odometry = {{1.0, {0.1, 0.0}}, {2.0, {0.2, 0.1}}, {3.0, {0.3, 0.2}}, {4.0, {0.0, 0.0}}};
  robot.measurements = {
      {0.5, 63, {1.0, 0.1}},                                      // before any odometry
      {2.0, 63, {2.0, 0.2}}, {2.0, 14, {3.0, 0.3}}, {2.0, 81, {4.0, 0.4}},  // one image, a robot in it
      {2.5, 14, {5.0, 0.5}},                                      // only a robot: nothing to emit
      {3.5, 99, {6.0, 0.6}}, {3.5, 81, {7.0, 0.7}},               // an unknown barcode
      {4.5, 99, {8.0, 0.8}},                                      // after the last odometry, unknown only
      {5.0, 81, {9.0, 0.9}},
  };
  d.robots.push_back(robot);
  return d;
}

TEST(MrclamEventStream, MergesAndGroupsScans) {
  const MrclamDataset d = tiny_dataset();
  const MrclamEventStream stream = mrclam_event_stream(d, 1);
  using Kind = MrclamEvent::Kind;
  // 0.5 scan, 1 odo, 2 odo, 2 scan, 3 odo, 3.5 scan, 4 odo, 5 scan.
  const std::vector<std::pair<double, Kind>> expected = {
      {0.5, Kind::kScan}, {1.0, Kind::kOdometry}, {2.0, Kind::kOdometry}, {2.0, Kind::kScan},
      {3.0, Kind::kOdometry}, {3.5, Kind::kScan}, {4.0, Kind::kOdometry}, {5.0, Kind::kScan}};
  ASSERT_EQ(stream.events.size(), expected.size());
  for (std::size_t i = 0; i < expected.size(); ++i) {
    EXPECT_EQ(stream.events[i].time, expected[i].first) << i;
    EXPECT_EQ(stream.events[i].kind, expected[i].second) << i;
  }
  EXPECT_EQ(stream.events[2].odometry, Eigen::Vector2d(0.2, 0.1));
  const MrclamEvent& scan = stream.events[3];
  ASSERT_EQ(scan.scan.size(), 2u);  // the robot sighting dropped
  EXPECT_EQ(scan.scan[0].subject, 6);
  EXPECT_EQ(scan.scan[0].range_bearing, Eigen::Vector2d(2.0, 0.2));
  EXPECT_EQ(scan.scan[1].subject, 7);
  EXPECT_FALSE(scan.scan[1].is_robot);
  ASSERT_EQ(stream.events[5].scan.size(), 1u);
  EXPECT_EQ(stream.events[5].scan[0].subject, 7);

  const MrclamStreamCounts& c = stream.counts;
  EXPECT_EQ(c.odometry, 4u);
  EXPECT_EQ(c.measurement_rows, 9u);
  EXPECT_EQ(c.images, 6u);
  EXPECT_EQ(c.scans, 4u);
  EXPECT_EQ(c.empty_scans_dropped, 2u);
  EXPECT_EQ(c.landmark_sightings, 5u);
  EXPECT_EQ(c.robot_sightings, 2u);
  EXPECT_EQ(c.unknown_sightings, 2u);
  ASSERT_EQ(c.unknown_barcodes.size(), 1u);
  EXPECT_EQ(c.unknown_barcodes.at(99), 2u);
}

TEST(MrclamEventStream, KeepsFlaggedRobotSightingsOnRequest) {
  const MrclamDataset d = tiny_dataset();
  MrclamStreamOptions options;
  options.keep_robot_sightings = true;
  const MrclamEventStream stream = mrclam_event_stream(d, 1, options);
  EXPECT_EQ(stream.counts.scans, 5u);
  EXPECT_EQ(stream.counts.empty_scans_dropped, 1u);
  const auto at_two = std::find_if(stream.events.begin(), stream.events.end(), [](const MrclamEvent& e) {
    return e.time == 2.0 && e.kind == MrclamEvent::Kind::kScan;
  });
  ASSERT_NE(at_two, stream.events.end());
  ASSERT_EQ(at_two->scan.size(), 3u);
  EXPECT_EQ(at_two->scan[1].subject, 2);
  EXPECT_TRUE(at_two->scan[1].is_robot);
  EXPECT_FALSE(at_two->scan[0].is_robot);
  EXPECT_THROW(mrclam_event_stream(d, 2), std::out_of_range);
  EXPECT_THROW(mrclam_event_stream(d, 0), std::out_of_range);
}

TEST(MrclamDataset, ClassifiesBarcodes) {
  const MrclamDataset d = tiny_dataset();
  int subject = 0;
  EXPECT_EQ(d.classify_barcode(5, &subject), MrclamSubjectKind::kRobot);
  EXPECT_EQ(subject, 1);
  EXPECT_EQ(d.classify_barcode(81, &subject), MrclamSubjectKind::kLandmark);
  EXPECT_EQ(subject, 7);
  EXPECT_EQ(d.classify_barcode(99, &subject), MrclamSubjectKind::kUnknown);
  EXPECT_EQ(subject, -1);
  ASSERT_NE(d.landmark(7), nullptr);
  EXPECT_EQ(d.landmark(7)->position, Eigen::Vector2d(3.0, 4.0));
  EXPECT_EQ(d.landmark(8), nullptr);
}

// ---- Ground-truth interpolation ----------------------------------------------------

TEST(PlanarPoseInterpolator, LinearInPositionShortArcInHeading) {
  const PlanarPoseInterpolator path({{1.0, {0.0, 0.0, 3.0}},
                                     {2.0, {2.0, -4.0, -3.0}},  // crosses +-pi: 0.283 rad turn
                                     {4.0, {2.0, -4.0, -1.0}}});
  EXPECT_EQ(path.start_time(), 1.0);
  EXPECT_EQ(path.end_time(), 4.0);
  const Eigen::Vector3d quarter = *path.at(1.25);
  EXPECT_NEAR(quarter(0), 0.5, 1e-15);
  EXPECT_NEAR(quarter(1), -1.0, 1e-15);
  const double turn = 2.0 * kPi - 6.0;  // from 3 to -3 the short way, counter-clockwise
  EXPECT_NEAR(quarter(2), 3.0 + 0.25 * turn, 1e-15);
  const Eigen::Vector3d middle = *path.at(1.5);
  EXPECT_NEAR(std::abs(middle(2)), kPi, 1e-12);  // exactly at the wrap
  EXPECT_NEAR(wrap_angle(path.at(1.75)->z() - (-3.0 - 0.25 * turn)), 0.0, 1e-12);
  EXPECT_NEAR(path.at(3.0)->z(), -2.0, 1e-15);
  // At samples: the sample itself.
  EXPECT_EQ(*path.at(2.0), Eigen::Vector3d(2.0, -4.0, -3.0));
  EXPECT_EQ(*path.at(4.0), Eigen::Vector3d(2.0, -4.0, -1.0));
  // Outside the span (and NaN): no answer.
  EXPECT_FALSE(path.at(0.999).has_value());
  EXPECT_FALSE(path.at(4.001).has_value());
  EXPECT_FALSE(path.at(std::numeric_limits<double>::quiet_NaN()).has_value());
}

TEST(PlanarPoseInterpolator, GapsAndRepeatedTimes) {
  const PlanarPoseInterpolator path({{0.0, {0.0, 0.0, 0.0}},
                                     {0.1, {1.0, 0.0, 0.0}},
                                     {0.1, {2.0, 0.0, 0.0}},  // repeated time: later wins
                                     {2.1, {3.0, 0.0, 0.0}}},
                                    0.5);
  EXPECT_NEAR(path.at(0.05)->x(), 0.5, 1e-15);
  EXPECT_EQ(path.at(0.1)->x(), 2.0);
  EXPECT_FALSE(path.at(1.0).has_value());  // inside the 2 s gap
  EXPECT_EQ(path.at(2.1)->x(), 3.0);       // the sample after the gap is still a sample
  const PlanarPoseInterpolator single({{5.0, {1.0, 2.0, 7.0}}});
  EXPECT_NEAR(single.at(5.0)->z(), wrap_angle(7.0), 1e-15);
  EXPECT_FALSE(single.at(5.1).has_value());
  EXPECT_THROW(PlanarPoseInterpolator({}), std::invalid_argument);
  EXPECT_THROW(PlanarPoseInterpolator({{1.0, {0, 0, 0}}, {0.5, {0, 0, 0}}}), std::invalid_argument);
  EXPECT_THROW(PlanarPoseInterpolator({{1.0, {0, std::nan(""), 0}}}), std::invalid_argument);
  EXPECT_THROW(PlanarPoseInterpolator({{1.0, {0, 0, 0}}}, 0.0), std::invalid_argument);
}

// PlanarPoseInterpolator::at as it was before its time grid: a binary search over all
// samples. The grid must give the same bits.
std::optional<Eigen::Vector3d> reference_at(const std::vector<MrclamPose>& samples, double max_gap,
                                            double time) {
  if (!(time >= samples.front().time && time <= samples.back().time)) return std::nullopt;
  const auto after = std::upper_bound(samples.begin(), samples.end(), time,
                                      [](double t, const MrclamPose& s) { return t < s.time; });
  const MrclamPose& before = *(after - 1);
  if (before.time == time || after == samples.end()) {
    return Eigen::Vector3d(before.pose(0), before.pose(1), wrap_angle(before.pose(2)));
  }
  const double span = after->time - before.time;
  if (span > max_gap) return std::nullopt;
  const double s = (time - before.time) / span;
  const Eigen::Vector3d& a = before.pose;
  const Eigen::Vector3d& b = after->pose;
  return Eigen::Vector3d(a(0) + s * (b(0) - a(0)), a(1) + s * (b(1) - a(1)),
                         wrap_angle(a(2) + s * wrap_angle(b(2) - a(2))));
}

// Same optional, same bits in every coordinate.
void expect_same_as_reference(const PlanarPoseInterpolator& path, double max_gap, double time) {
  const auto expected = reference_at(path.samples(), max_gap, time);
  const auto actual = path.at(time);
  ASSERT_EQ(actual.has_value(), expected.has_value()) << "time " << time;
  if (!expected) return;
  for (int i = 0; i < 3; ++i) {
    ASSERT_EQ(std::bit_cast<std::uint64_t>((*actual)(i)),
              std::bit_cast<std::uint64_t>((*expected)(i)))
        << "time " << time << ", coordinate " << i;
  }
}

// Irregular spacing, bursts of repeated times, long gaps and a tiny span, queried in
// random order, at the samples, next to them and outside: the same answers as a
// search over all samples.
TEST(PlanarPoseInterpolator, TimeGridGivesTheSameAnswersAsAFullSearch) {
  std::mt19937_64 rng(4242);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (const double start : {0.0, 1248443999.123, -7.5}) {
    for (const double tiny_span : {0.0, 1e-9}) {
      std::vector<MrclamPose> samples;
      double t = start;
      for (int i = 0; i < 3000; ++i) {
        const double u = unit(rng);
        if (tiny_span > 0.0) {
          t += tiny_span * u;
        } else if (u < 0.1) {
          // repeated time
        } else if (u < 0.12) {
          t += 5.0 * unit(rng);  // Vicon gap
        } else {
          t += 0.001 + 0.02 * unit(rng);
        }
        samples.push_back({t, {unit(rng), unit(rng), 8.0 * unit(rng) - 4.0}});
      }
      const double max_gap = tiny_span > 0.0 ? 1.0 : 0.5;
      const PlanarPoseInterpolator path(samples, max_gap);
      std::vector<double> times;
      for (const MrclamPose& sample : samples) {
        times.push_back(sample.time);
        times.push_back(std::nextafter(sample.time, -std::numeric_limits<double>::infinity()));
        times.push_back(std::nextafter(sample.time, std::numeric_limits<double>::infinity()));
      }
      const double span = path.end_time() - path.start_time();
      for (int i = 0; i < 3000; ++i) {
        times.push_back(path.start_time() + span * (1.2 * unit(rng) - 0.1));
      }
      std::shuffle(times.begin(), times.end(), rng);
      for (double time : times) expect_same_as_reference(path, max_gap, time);
    }
  }
}

// ---- The real Dataset6 -------------------------------------------------------------

struct RobotFigures {
  std::size_t odometry, measurements, groundtruth;
  double odometry_first, odometry_last, measurement_first, measurement_last, groundtruth_first,
      groundtruth_last;
  std::size_t images, scans, landmark_sightings, robot_sightings, unknown_sightings;
  std::map<int, std::size_t> unknown_barcodes;
};

// Counted independently of this reader (a Python pass over the files).
const std::vector<RobotFigures> kDataset6Figures = {
    {61785, 1942, 49241, 1248444187.156, 1248445075.103, 1248444189.599, 1248444927.166,
     1248444175.103, 1248444946.976, 1234, 1012, 1534, 407, 1, {{43, 1}}},
    {65005, 4031, 59705, 1248444188.949, 1248445075.102, 1248444190.663, 1248445036.949,
     1248444175.103, 1248445075.103, 2353, 1985, 3239, 792, 0, {}},
    {61158, 5627, 56977, 1248444187.886, 1248445075.099, 1248444188.862, 1248445074.929,
     1248444175.103, 1248445075.103, 2745, 2279, 4348, 1277, 2, {{34, 2}}},
    {52916, 2399, 61714, 1248444191.043, 1248445075.086, 1248444200.196, 1248445072.997,
     1248444175.118, 1248445075.103, 1459, 1216, 2023, 373, 3, {{50, 3}}},
    {60567, 5378, 57467, 1248444189.327, 1248445075.095, 1248444195.808, 1248445074.593,
     1248444175.103, 1248445075.103, 2791, 2325, 4239, 1139, 0, {}},
};

TEST(MrclamDataset6, TablesHaveTheirKnownSizes) {
  const MrclamDataset& d = dataset6();
  EXPECT_EQ(d.barcode_to_subject.size(), 20u);
  ASSERT_EQ(d.landmarks.size(), 15u);
  ASSERT_EQ(d.robots.size(), 5u);
  for (int subject = 6; subject <= 20; ++subject) EXPECT_NE(d.landmark(subject), nullptr) << subject;
  EXPECT_EQ(d.barcode_to_subject.at(5), 1);
  EXPECT_EQ(d.barcode_to_subject.at(23), 5);
  EXPECT_EQ(d.barcode_to_subject.at(25), 20);
  const MrclamLandmark& first = d.landmarks.front();
  EXPECT_EQ(first.subject, 6);
  EXPECT_EQ(first.position, Eigen::Vector2d(0.58831396, -4.28264845));
  EXPECT_EQ(first.std_dev, Eigen::Vector2d(0.00004570, 0.00027395));
  int robots = 0;
  for (const auto& [barcode, subject] : d.barcode_to_subject) {
    if (d.classify_barcode(barcode) == MrclamSubjectKind::kRobot) ++robots;
  }
  EXPECT_EQ(robots, 5);
}

TEST(MrclamDataset6, PerRobotFiguresAndStreams) {
  const MrclamDataset& d = dataset6();
  for (int k = 1; k <= kMrclamRobotCount; ++k) {
    SCOPED_TRACE("robot " + std::to_string(k));
    const RobotFigures& f = kDataset6Figures[static_cast<std::size_t>(k - 1)];
    const MrclamRobotData& r = d.robot(k);
    EXPECT_EQ(r.robot, k);
    ASSERT_EQ(r.odometry.size(), f.odometry);
    ASSERT_EQ(r.measurements.size(), f.measurements);
    ASSERT_EQ(r.groundtruth.size(), f.groundtruth);
    EXPECT_EQ(r.odometry.front().time, f.odometry_first);
    EXPECT_EQ(r.odometry.back().time, f.odometry_last);
    EXPECT_EQ(r.measurements.front().time, f.measurement_first);
    EXPECT_EQ(r.measurements.back().time, f.measurement_last);
    EXPECT_EQ(r.groundtruth.front().time, f.groundtruth_first);
    EXPECT_EQ(r.groundtruth.back().time, f.groundtruth_last);

    const MrclamEventStream stream = mrclam_event_stream(d, k);
    const MrclamStreamCounts& c = stream.counts;
    EXPECT_EQ(c.images, f.images);
    EXPECT_EQ(c.scans, f.scans);
    EXPECT_EQ(c.empty_scans_dropped, f.images - f.scans);
    EXPECT_EQ(c.landmark_sightings, f.landmark_sightings);
    EXPECT_EQ(c.robot_sightings, f.robot_sightings);
    EXPECT_EQ(c.unknown_sightings, f.unknown_sightings);
    EXPECT_EQ(c.unknown_barcodes, f.unknown_barcodes);
    EXPECT_EQ(c.landmark_sightings + c.robot_sightings + c.unknown_sightings, f.measurements);
    ASSERT_EQ(stream.events.size(), f.odometry + f.scans);
    std::size_t sightings = 0;
    for (std::size_t i = 0; i < stream.events.size(); ++i) {
      const MrclamEvent& e = stream.events[i];
      if (i > 0) {
        ASSERT_GE(e.time, stream.events[i - 1].time) << i;
      }
      if (e.kind == MrclamEvent::Kind::kScan) {
        ASSERT_FALSE(e.scan.empty());
        for (const MrclamSighting& s : e.scan) {
          EXPECT_GE(s.subject, 6);
          EXPECT_LE(s.subject, 20);
          EXPECT_FALSE(s.is_robot);
        }
        sightings += e.scan.size();
      }
    }
    EXPECT_EQ(sightings, f.landmark_sightings);
  }
}

// The readings agree with the Vicon ground truth (interpolated at each reading's time)
// and the surveyed landmarks: the bearing is left-positive from the heading.
TEST(MrclamDataset6, SightingsAgreeWithGroundTruth) {
  const MrclamDataset& d = dataset6();
  for (int k = 1; k <= kMrclamRobotCount; ++k) {
    SCOPED_TRACE("robot " + std::to_string(k));
    const PlanarPoseInterpolator truth(d.robot(k).groundtruth, 0.5);
    std::vector<double> range_errors, bearing_errors, mirrored_bearing_errors;
    for (const MrclamEvent& e : mrclam_event_stream(d, k).events) {
      if (e.kind != MrclamEvent::Kind::kScan) continue;
      const std::optional<Eigen::Vector3d> pose = truth.at(e.time);
      if (!pose) continue;
      for (const MrclamSighting& s : e.scan) {
        const Eigen::Vector2d delta = d.landmark(s.subject)->position - pose->head<2>();
        const double bearing = std::atan2(delta.y(), delta.x()) - pose->z();
        range_errors.push_back(std::abs(s.range_bearing(0) - delta.norm()));
        bearing_errors.push_back(std::abs(wrap_angle(s.range_bearing(1) - bearing)));
        mirrored_bearing_errors.push_back(std::abs(wrap_angle(-s.range_bearing(1) - bearing)));
      }
    }
    ASSERT_GT(range_errors.size(), 1000u);
    const auto median = [](std::vector<double> v) {
      std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
      return v[v.size() / 2];
    };
    EXPECT_LT(median(range_errors), 0.2);
    EXPECT_LT(median(bearing_errors), 0.02);
    EXPECT_GT(median(mirrored_bearing_errors), 0.2);
  }
}

TEST(MrclamDataset6, GroundTruthInterpolatesAcrossTheWholeRun) {
  const MrclamDataset& d = dataset6();
  // Robot 4's Vicon track has two gaps (0.56 s at 341.6 s and 2.03 s at 871.0 s after
  // 1248444000); a 1 s limit keeps the first and refuses the second.
  const PlanarPoseInterpolator truth(d.robot(4).groundtruth, 1.0);
  EXPECT_TRUE(truth.at(1248444341.9).has_value());
  EXPECT_FALSE(truth.at(1248444872.0).has_value());
  EXPECT_TRUE(truth.at(1248444873.5).has_value());
  // Robot 1's ground truth ends 128 s before its odometry does.
  const PlanarPoseInterpolator robot1(d.robot(1).groundtruth);
  EXPECT_FALSE(robot1.at(d.robot(1).odometry.back().time).has_value());
  // Headings stay wrapped.
  for (double t = truth.start_time(); t < truth.end_time(); t += 0.37) {
    if (const auto pose = truth.at(t)) {
      ASSERT_GT(pose->z(), -kPi);
      ASSERT_LE(pose->z(), kPi);
    }
  }
  // The time grid answers as a search over all samples does, at every event of every robot.
  for (int k = 1; k <= kMrclamRobotCount; ++k) {
    const PlanarPoseInterpolator path(d.robot(k).groundtruth, 0.25);
    for (const MrclamEvent& e : mrclam_event_stream(d, k).events) {
      expect_same_as_reference(path, 0.25, e.time);
    }
  }
}

}  // namespace
}  // namespace ekfslam
