// Victoria Park reader: bad files rejected with file and line, the real files read with
// their known figures, the merged event stream, and the two sign conventions checked
// on the data (bearing: trees re-observed must stay put; steering: the dead-reckoned
// path must fit the GPS).

#include "ekfslam/io/victoria_park.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <numbers>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "ekfslam/eval/alignment.hpp"
#include "ekfslam/models/ackermann_car.hpp"
#include "ekfslam/testing/test_support.hpp"

namespace ekfslam {
namespace {

namespace fs = std::filesystem;
using ekfslam::testing::TempDir;
using ekfslam::testing::datasets_dir;
constexpr double kPi = std::numbers::pi;

/// The real data set; throws (the test fails, never skips) when it is missing.
fs::path victoria_dir() {
  const fs::path dir = datasets_dir() / "victoria_park";
  if (!fs::is_regular_file(dir / "txt" / "aa3_dr.txt")) {
    throw std::runtime_error("Victoria Park not found at " + dir.string() +
                             " (expected victoria_park/txt/aa3_dr.txt inside the datasets folder; "
                             "set EKFSLAM_DATASETS to the datasets folder)");
  }
  return dir;
}

const VictoriaParkData& victoria() {
  static const VictoriaParkData data = read_victoria_park(victoria_dir());
  return data;
}

const std::vector<VictoriaEvent>& victoria_events() {
  static const std::vector<VictoriaEvent> events = victoria_event_stream(victoria());
  return events;
}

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

// ---- Bad input ---------------------------------------------------------------------

const std::string kDrHeader = "# time_ms speed_m_per_s steering_rad  [converted from aa3_dr.mat]\n";
const std::string kLaserHeader =
    "# one line per laser scan: time_ms n_detections then n triples (range_m bearing_rad radius_m)\n"
    "# derived by dataProcess.m\n";
const std::string kGpsHeader = "# time_ms Lo_m(longitude,in m) La_m(latitude,in m)\n";

struct BadFileCase {
  std::string name;
  std::function<void(const fs::path&)> read;
  std::string contents;
  std::size_t line;
  std::string needle;
};

std::vector<BadFileCase> bad_file_cases() {
  const auto dr = [](const fs::path& f) { read_victoria_dead_reckoning(f); };
  const auto laser = [](const fs::path& f) { read_victoria_tree_detections(f); };
  const auto gps = [](const fs::path& f) { read_victoria_gps(f); };
  const std::string two_scans =
      "21819 2 20.4686 0.89012 0.1786 29.5992 1.02538 0.1292\n"
      "22033 1 20.4787 0.89012 0.1787\n";
  return {
      // Dead reckoning
      {"dr_empty", dr, "", 1, "empty file"},
      {"dr_comments_only", dr, kDrHeader, 1, "no dead-reckoning rows in 1 line(s)"},
      {"dr_truncated_in_exponent", dr, kDrHeader + "21940 0 -0.00347172\n21965 0 -4.2e", 3,
       "column 3 (steering [rad]): '-4.2e' is not a number"},
      {"dr_cut_mid_row", dr, kDrHeader + "21940 0 -0.00347172\n21965 0", 3,
       "expected 3 fields (time_ms speed steering), found 2"},
      {"dr_extra_column", dr, kDrHeader + "21940 0 -0.00347172 7\n", 2, "expected 3 fields"},
      {"dr_non_numeric", dr, kDrHeader + "21940 zero -0.003\n", 2,
       "column 2 (speed [m/s]): 'zero' is not a number"},
      {"dr_nan", dr, kDrHeader + "21940 0 -0.003\n21965 nan -0.003\n", 3, "non-finite value 'nan'"},
      {"dr_backwards", dr, kDrHeader + "21940 0 0\n21965 0 0\n21964 0 0\n", 4, "goes backwards"},
      // Tree detections
      {"laser_empty", laser, "", 1, "empty file"},
      {"laser_comments_only", laser, kLaserHeader + "\n", 3, "no laser scans"},
      {"laser_time_only", laser, kLaserHeader + "21819\n", 3, "expected at least 2 fields"},
      {"laser_truncated_triple", laser, kLaserHeader + "21819 2 20.4686 0.89012 0.1786 29.5992 1.02538\n",
       3, "2 tree(s) announced: expected 2 + 3 x 2 fields"},
      {"laser_count_too_small", laser, kLaserHeader + two_scans + "22246 1 20.4 0.89 0.17 29.6 1.0 0.1\n",
       5, "1 tree(s) announced"},
      {"laser_fractional_count", laser, kLaserHeader + "21819 1.5 20.4686 0.89012 0.1786\n", 3,
       "column 2 (number of trees): '1.5' is not an integer"},
      {"laser_negative_count", laser, kLaserHeader + "21819 -1\n", 3, "is negative"},
      {"laser_bearing_in_degrees", laser, kLaserHeader + "21819 1 20.4686 51.0 0.1786\n", 3,
       "column 4 (tree 1 bearing): 51 rad is outside the 0..pi scan"},
      {"laser_negative_bearing", laser, kLaserHeader + "21819 1 20.4686 -0.5 0.1786\n", 3, "outside"},
      {"laser_zero_range", laser, kLaserHeader + two_scans + "22246 1 0 0.89 0.17\n", 5,
       "column 3 (tree 1 range): 0 is not positive"},
      {"laser_negative_radius", laser, kLaserHeader + "21819 2 20.4 0.89 0.17 29.6 1.0 -0.1\n", 3,
       "column 8 (tree 2 radius): -0.1 is negative"},
      {"laser_nan_range", laser, kLaserHeader + "21819 1 NaN 0.89 0.17\n", 3, "non-finite"},
      {"laser_garbage", laser, kLaserHeader + "21819 1 20.4 0.8x9 0.17\n", 3,
       "column 4 (tree 1 bearing): '0.8x9' is not a number"},
      {"laser_backwards", laser, kLaserHeader + two_scans + "22000 0\n", 5, "goes backwards"},
      // GPS
      {"gps_empty", gps, "", 1, "empty file"},
      {"gps_wrong_columns", gps, kGpsHeader + "20967 -67.6492709\n", 2, "expected 3 fields (time_ms x y)"},
      {"gps_non_numeric", gps, kGpsHeader + "20967 -67.6 north\n", 2, "column 3 (y [m])"},
      {"gps_inf", gps, kGpsHeader + "20967 -inf -41.7\n", 2, "non-finite"},
      {"gps_backwards", gps, kGpsHeader + "21968 -67.7 -41.6\n20967 -67.6 -41.7\n", 3, "goes backwards"},
  };
}

TEST(VictoriaBadInput, EveryCaseNamesFileAndLine) {
  const TempDir dir;
  for (const BadFileCase& c : bad_file_cases()) {
    SCOPED_TRACE(c.name);
    const fs::path file = dir.write(c.name + ".txt", c.contents);
    expect_error_at([&] { c.read(file); }, file, c.line, c.needle);
  }
}

TEST(VictoriaBadInput, MissingFilesNameTheFile) {
  const TempDir dir;
  const fs::path missing = dir.path() / "aa3_dr.txt";
  for (const auto& read : std::vector<std::function<void()>>{
           [&] { read_victoria_dead_reckoning(missing); },
           [&] { read_victoria_tree_detections(missing); }, [&] { read_victoria_gps(missing); }}) {
    try {
      read();
      ADD_FAILURE() << "no exception for a missing file";
    } catch (const std::runtime_error& error) {
      EXPECT_EQ(std::string(error.what()), missing.string() + ": cannot open file");
    }
  }
  // A data set folder without the tree file names it.
  dir.write("set/txt/aa3_dr.txt", "21940 0 0\n");
  dir.write("set/txt/aa3_gpsx.txt", "20967 -67.6 -41.7\n");
  try {
    read_victoria_park(dir.path() / "set");
    ADD_FAILURE() << "no exception for a partial data set";
  } catch (const std::runtime_error& error) {
    EXPECT_EQ(std::string(error.what()),
              (dir.path() / "set" / "txt" / "laser_tree_detections_ningwak.txt").string() +
                  ": cannot open file");
  }
}

TEST(VictoriaReaders, ParseSmallFiles) {
  const TempDir dir;
  const fs::path laser = dir.write(
      "laser.txt", kLaserHeader + "21819 2 20.4686 0.89012 0.1786 29.5992 3.14596 0.1292\r\n"
                                  "\r\n22033 0\r\n22033 1 3.1856 0 0.0556");
  const auto scans = read_victoria_tree_detections(laser);
  ASSERT_EQ(scans.size(), 3u);
  EXPECT_EQ(scans[0].time, 21.819);
  ASSERT_EQ(scans[0].trees.size(), 2u);
  EXPECT_EQ(scans[0].trees[0].range, 20.4686);
  EXPECT_EQ(scans[0].trees[0].scanner_bearing, 0.89012);
  EXPECT_EQ(scans[0].trees[0].bearing, 0.89012 - kPi / 2.0);
  EXPECT_EQ(scans[0].trees[0].radius, 0.1786);
  EXPECT_NEAR(scans[0].trees[1].bearing, kPi / 2.0 + 0.0044, 1e-4);  // just past the left edge
  EXPECT_TRUE(scans[1].trees.empty());
  EXPECT_EQ(scans[2].time, 22.033);
  EXPECT_EQ(scans[2].trees[0].bearing, -kPi / 2.0);  // straight right

  const auto dr = read_victoria_dead_reckoning(dir.write("dr.txt", "21940 1.5 -0.25\n21965 +2 0.5\n"));
  ASSERT_EQ(dr.size(), 2u);
  EXPECT_EQ(dr[0].time, 21.94);
  EXPECT_EQ(dr[0].speed, 1.5);
  EXPECT_EQ(dr[0].steering, -0.25);
  EXPECT_EQ(dr[1].time, 21.965);
  const auto gps = read_victoria_gps(dir.write("gps.txt", "20967 -67.6492709 -41.7142178\n"));
  ASSERT_EQ(gps.size(), 1u);
  EXPECT_EQ(gps[0].time, 20.967);
  EXPECT_EQ(gps[0].position, Eigen::Vector2d(-67.6492709, -41.7142178));
}

TEST(VictoriaBearing, ScannerToBody) {
  EXPECT_EQ(victoria_body_bearing(kPi / 2.0), 0.0);  // ahead
  EXPECT_EQ(victoria_body_bearing(0.0), -kPi / 2.0);  // right
  EXPECT_EQ(victoria_body_bearing(kPi), kPi / 2.0);   // left
  static_assert(victoria_body_bearing(kPi / 2.0) == 0.0);
}

TEST(VictoriaEventStream, OrdersByTimeThenOdometryScanGps) {
  VictoriaParkData data;
  data.dead_reckoning = {{1.0, 2.0, 0.1}, {2.0, 3.0, 0.2}, {3.0, 0.0, 0.0}};
  data.scans = {{0.5, {}}, {2.0, {{10.0, 1.0, 1.0 - kPi / 2.0, 0.2}}}, {2.0, {}}};
  data.gps = {{2.0, {5.0, 6.0}}, {4.0, {7.0, 8.0}}};
  const auto events = victoria_event_stream(data);
  using Kind = VictoriaEvent::Kind;
  const std::vector<std::pair<double, Kind>> expected = {
      {0.5, Kind::kScan}, {1.0, Kind::kOdometry}, {2.0, Kind::kOdometry}, {2.0, Kind::kScan},
      {2.0, Kind::kScan}, {2.0, Kind::kGps},      {3.0, Kind::kOdometry}, {4.0, Kind::kGps}};
  ASSERT_EQ(events.size(), expected.size());
  for (std::size_t i = 0; i < expected.size(); ++i) {
    EXPECT_EQ(events[i].time, expected[i].first) << i;
    EXPECT_EQ(events[i].kind, expected[i].second) << i;
  }
  EXPECT_EQ(events[2].odometry, Eigen::Vector2d(3.0, 0.2));
  ASSERT_EQ(events[3].scan.size(), 1u);  // the two scans at 2.0 keep their file order
  EXPECT_EQ(events[3].scan[0].range, 10.0);
  EXPECT_TRUE(events[4].scan.empty());
  EXPECT_EQ(events[5].gps, Eigen::Vector2d(5.0, 6.0));
}

// ---- The real files ----------------------------------------------------------------

TEST(VictoriaPark, FilesHaveTheirKnownSizes) {
  const VictoriaParkData& d = victoria();
  // Dead reckoning: 61,945 rows at exactly 40 Hz, 21.940 s to 1570.540 s.
  ASSERT_EQ(d.dead_reckoning.size(), 61945u);
  EXPECT_EQ(d.dead_reckoning.front().time, 21.94);
  EXPECT_EQ(d.dead_reckoning.back().time, 1570.54);
  double max_step = 0.0;
  double min_step = 1e9;
  for (std::size_t i = 1; i < d.dead_reckoning.size(); ++i) {
    const double step = d.dead_reckoning[i].time - d.dead_reckoning[i - 1].time;
    max_step = std::max(max_step, step);
    min_step = std::min(min_step, step);
  }
  EXPECT_NEAR(min_step, 0.025, 1e-9);
  EXPECT_NEAR(max_step, 0.025, 1e-9);
  double max_speed = 0.0, min_steer = 0.0, max_steer = 0.0;
  for (const auto& row : d.dead_reckoning) {
    max_speed = std::max(max_speed, row.speed);
    min_steer = std::min(min_steer, row.steering);
    max_steer = std::max(max_steer, row.steering);
  }
  EXPECT_EQ(max_speed, 6.6280368);
  EXPECT_EQ(min_steer, -0.59166444);
  EXPECT_EQ(max_steer, 0.56445168);

  // Laser: 7,249 scans (~4.7 Hz, 214 ms apart), 93,086 tree detections, 1 to 43 a scan.
  ASSERT_EQ(d.scans.size(), 7249u);
  EXPECT_EQ(d.scans.front().time, 21.819);
  EXPECT_EQ(d.scans.back().time, 1570.208);
  std::size_t trees = 0, most = 0, fewest = 1000;
  double max_bearing = 0.0, max_range = 0.0, max_radius = 0.0;
  for (const auto& scan : d.scans) {
    trees += scan.trees.size();
    most = std::max(most, scan.trees.size());
    fewest = std::min(fewest, scan.trees.size());
    for (const auto& tree : scan.trees) {
      max_bearing = std::max(max_bearing, tree.scanner_bearing);
      max_range = std::max(max_range, tree.range);
      max_radius = std::max(max_radius, tree.radius);
    }
  }
  EXPECT_EQ(trees, 93086u);
  EXPECT_EQ(most, 43u);
  EXPECT_EQ(fewest, 1u);
  EXPECT_EQ(max_bearing, 3.14596);  // 0.25 degrees past pi
  EXPECT_EQ(max_range, 138.9514);
  EXPECT_EQ(max_radius, 123.2514);  // a wall or hedge segment, not a trunk
  const auto& first = d.scans.front().trees.front();
  EXPECT_EQ(first.range, 20.4686);
  EXPECT_EQ(first.scanner_bearing, 0.89012);
  EXPECT_EQ(first.radius, 0.1786);

  // GPS: 4,466 fixes, 20.967 s to 1570.193 s, one gap of 58.3 s.
  ASSERT_EQ(d.gps.size(), 4466u);
  EXPECT_EQ(d.gps.front().time, 20.967);
  EXPECT_EQ(d.gps.back().time, 1570.193);
  EXPECT_EQ(d.gps.front().position, Eigen::Vector2d(-67.6492709, -41.7142178));
  double max_gap = 0.0;
  for (std::size_t i = 1; i < d.gps.size(); ++i) max_gap = std::max(max_gap, d.gps[i].time - d.gps[i - 1].time);
  EXPECT_NEAR(max_gap, 58.261, 1e-9);
}

TEST(VictoriaPark, EventStreamHoldsEverythingInOrder) {
  const VictoriaParkData& d = victoria();
  const auto& events = victoria_events();
  ASSERT_EQ(events.size(), d.dead_reckoning.size() + d.scans.size() + d.gps.size());
  EXPECT_EQ(events.size(), 73660u);
  std::size_t odometry = 0, scans = 0, gps = 0, trees = 0;
  for (std::size_t i = 0; i < events.size(); ++i) {
    const VictoriaEvent& e = events[i];
    if (i > 0) {
      ASSERT_GE(e.time, events[i - 1].time) << i;
      if (e.time == events[i - 1].time) {
        ASSERT_GE(static_cast<int>(e.kind), static_cast<int>(events[i - 1].kind)) << i;
      }
    }
    switch (e.kind) {
      case VictoriaEvent::Kind::kOdometry: ++odometry; break;
      case VictoriaEvent::Kind::kScan: ++scans; trees += e.scan.size(); break;
      case VictoriaEvent::Kind::kGps: ++gps; break;
    }
  }
  EXPECT_EQ(odometry, 61945u);
  EXPECT_EQ(scans, 7249u);
  EXPECT_EQ(gps, 4466u);
  EXPECT_EQ(trees, 93086u);
  EXPECT_EQ(events.front().kind, VictoriaEvent::Kind::kGps);  // GPS starts 0.97 s before the rest
}

// ---- Conventions checked on the data -----------------------------------------------

struct ScanAtPose {
  Eigen::Vector3d pose;  // laser pose by dead reckoning from (0, 0, 0)
  const std::vector<VictoriaTreeDetection>* trees;
};

struct DeadReckoningRun {
  std::vector<ScanAtPose> scans;
  std::vector<Eigen::Vector2d> positions_at_gps, gps;
};

/// Dead reckoning with the car model (each reading held until the next) up to
/// end_time, recording the pose at each scan and at each GPS fix.
DeadReckoningRun dead_reckon(double end_time, const models::AckermannCarGeometry& geometry,
                             double steering_sign = 1.0) {
  DeadReckoningRun run;
  Eigen::Vector3d pose = Eigen::Vector3d::Zero();
  Eigen::Vector2d control = Eigen::Vector2d::Zero();
  bool have_control = false;
  double last_time = 0.0;
  for (const VictoriaEvent& e : victoria_events()) {
    if (e.time > end_time) break;
    if (have_control) pose = models::ackermann_predict(pose, control, e.time - last_time, geometry);
    last_time = e.time;
    switch (e.kind) {
      case VictoriaEvent::Kind::kOdometry:
        control = Eigen::Vector2d(e.odometry(0), steering_sign * e.odometry(1));
        have_control = true;
        break;
      case VictoriaEvent::Kind::kScan:
        run.scans.push_back({pose, &e.scan});
        break;
      case VictoriaEvent::Kind::kGps:
        if (have_control) {
          run.positions_at_gps.push_back(pose.head<2>());
          run.gps.push_back(e.gps);
        }
        break;
    }
  }
  return run;
}

using Track = std::vector<std::pair<std::size_t, std::size_t>>;  // (scan, tree)

/// Follows trees from scan to scan by range and scanner bearing only (no pose, no
/// convention): a tree continues a track when it is the only tree of the previous
/// scan within the gate and that tree has no other candidate in this scan.
std::vector<Track> track_trees(const std::vector<ScanAtPose>& scans) {
  constexpr double kRangeGate = 1.0;     // m; the car drives < 0.8 m in 214 ms
  constexpr double kBearingGate = 0.15;  // rad; turning + parallax between scans
  const auto close = [&](const VictoriaTreeDetection& a, const VictoriaTreeDetection& b) {
    return std::abs(a.range - b.range) < kRangeGate &&
           std::abs(a.scanner_bearing - b.scanner_bearing) < kBearingGate;
  };
  std::vector<Track> tracks;
  std::vector<std::size_t> previous_track;  // track of each tree of the previous scan
  for (std::size_t s = 0; s < scans.size(); ++s) {
    const auto& trees = *scans[s].trees;
    std::vector<std::size_t> track_of(trees.size(), tracks.size());
    for (std::size_t j = 0; j < trees.size(); ++j) {
      bool continued = false;
      if (s > 0) {
        const auto& before = *scans[s - 1].trees;
        std::size_t match = before.size();
        int candidates = 0;
        for (std::size_t i = 0; i < before.size(); ++i) {
          if (close(trees[j], before[i])) {
            ++candidates;
            match = i;
          }
        }
        if (candidates == 1) {
          int back = 0;
          for (const auto& other : trees) back += close(other, before[match]) ? 1 : 0;
          if (back == 1) {
            track_of[j] = previous_track[match];
            tracks[track_of[j]].push_back({s, j});
            continued = true;
          }
        }
      }
      if (!continued) {
        track_of[j] = tracks.size();
        tracks.push_back({{s, j}});
      }
    }
    previous_track = std::move(track_of);
  }
  return tracks;
}

struct SpreadFigures {
  double median = 0.0;  // of the per-track RMS distance from the track's centroid, m
  double mean = 0.0;
  std::size_t tracks = 0;
};

/// How tightly each long track's world points cluster under a bearing convention.
SpreadFigures track_spread(const std::vector<ScanAtPose>& scans, const std::vector<Track>& tracks,
                           const std::function<double(double)>& body_bearing) {
  constexpr std::size_t kMinimumTrackLength = 10;  // seen for >= 2 s
  std::vector<double> spreads;
  for (const Track& track : tracks) {
    if (track.size() < kMinimumTrackLength) continue;
    std::vector<Eigen::Vector2d> points;
    Eigen::Vector2d centroid = Eigen::Vector2d::Zero();
    for (const auto& [s, j] : track) {
      const Eigen::Vector3d& pose = scans[s].pose;
      const VictoriaTreeDetection& tree = (*scans[s].trees)[j];
      const double angle = pose(2) + body_bearing(tree.scanner_bearing);
      points.push_back(pose.head<2>() + tree.range * Eigen::Vector2d(std::cos(angle), std::sin(angle)));
      centroid += points.back();
    }
    centroid /= static_cast<double>(points.size());
    double sum = 0.0;
    for (const auto& p : points) sum += (p - centroid).squaredNorm();
    spreads.push_back(std::sqrt(sum / static_cast<double>(points.size())));
  }
  SpreadFigures figures;
  figures.tracks = spreads.size();
  if (spreads.empty()) return figures;
  std::sort(spreads.begin(), spreads.end());
  figures.median = spreads[spreads.size() / 2];
  for (double s : spreads) figures.mean += s;
  figures.mean /= static_cast<double>(spreads.size());
  return figures;
}

struct Convention {
  const char* name;
  std::function<double(double)> body_bearing;
};

const std::vector<Convention>& wrong_conventions() {
  static const std::vector<Convention> conventions = {
      {"mirrored pi/2 - b", [](double b) { return kPi / 2.0 - b; }},
      {"unrotated b", [](double b) { return b; }},
      {"backward b + pi/2", [](double b) { return b + kPi / 2.0; }},
  };
  return conventions;
}

// The convention of victoria_body_bearing (scanner_bearing - pi/2) is the one under
// which trees followed from scan to scan stay at one world point while the car
// drives. The first 30 s of the laser are nearly straight driving (with a stop);
// the first 60 s add a right and a left turn, which also separate the mirrored
// convention sharply.
TEST(VictoriaPark, BearingConventionMakesTreesConsistent) {
  const double start = victoria().scans.front().time;
  for (const double window : {30.0, 60.0}) {
    SCOPED_TRACE("first " + std::to_string(window) + " s");
    const DeadReckoningRun run = dead_reckon(start + window, models::AckermannCarGeometry{});
    const std::vector<Track> tracks = track_trees(run.scans);
    const SpreadFigures right = track_spread(run.scans, tracks, victoria_body_bearing);
    std::printf("[victoria] first %.0f s: %zu scans, %zu tracks of >= 10 sightings; "
                "spread (median / mean RMS about the centroid, m): right b - pi/2 %.3f / %.3f",
                window, run.scans.size(), right.tracks, right.median, right.mean);
    ASSERT_GE(right.tracks, 30u);
    EXPECT_LT(right.median, 0.2);
    EXPECT_LT(right.mean, 0.3);
    for (const Convention& wrong : wrong_conventions()) {
      const SpreadFigures smeared = track_spread(run.scans, tracks, wrong.body_bearing);
      std::printf(", %s %.3f / %.3f", wrong.name, smeared.median, smeared.mean);
      EXPECT_GT(smeared.mean, 5.0 * right.mean) << wrong.name;
      if (window > 45.0) {
        EXPECT_GT(smeared.median, 4.0 * right.median) << wrong.name;
      }
    }
    std::printf("\n");
  }
}

// The laser sits L + a = 3.78 m ahead of the rear axle (a = 0.95 m of info.txt is
// measured from the FRONT axle): that lever arm fits the re-observed trees better
// than a = 0.95 m from the rear axle or none.
TEST(VictoriaPark, LaserIsAheadOfTheFrontAxle) {
  const double end = victoria().scans.front().time + 60.0;
  const auto median_spread = [&](double forward_offset) {
    models::AckermannCarGeometry geometry;
    geometry.laser_ahead_of_front_axle = forward_offset - geometry.wheelbase;
    const DeadReckoningRun run = dead_reckon(end, geometry);
    return track_spread(run.scans, track_trees(run.scans), victoria_body_bearing).median;
  };
  const double ahead_of_front_axle = median_spread(2.83 + 0.95);
  const double ahead_of_rear_axle = median_spread(0.95);
  const double at_rear_axle = median_spread(0.0);
  std::printf("[victoria] median spread: laser 3.78 m ahead of the rear axle %.3f m, 0.95 m %.3f m, "
              "0 m %.3f m\n",
              ahead_of_front_axle, ahead_of_rear_axle, at_rear_axle);
  EXPECT_LT(ahead_of_front_axle, 0.9 * ahead_of_rear_axle);
  EXPECT_LT(ahead_of_front_axle, 0.9 * at_rear_axle);
}

double rms_after_alignment(const std::vector<Eigen::Vector2d>& source,
                           const std::vector<Eigen::Vector2d>& target) {
  Eigen::Matrix2Xd a(2, static_cast<Eigen::Index>(source.size()));
  Eigen::Matrix2Xd b(2, static_cast<Eigen::Index>(target.size()));
  for (std::size_t i = 0; i < source.size(); ++i) {
    a.col(static_cast<Eigen::Index>(i)) = source[i];
    b.col(static_cast<Eigen::Index>(i)) = target[i];
  }
  const Alignment2d alignment = umeyama_alignment_2d(a, b, false);
  double sum = 0.0;
  for (std::size_t i = 0; i < source.size(); ++i) sum += (alignment.apply(source[i]) - target[i]).squaredNorm();
  return std::sqrt(sum / static_cast<double>(source.size()));
}

// Mirroring the bearing AND the steering gives the mirror image of the right answer,
// which re-observes trees just as consistently; the GPS (east, north: right-handed)
// breaks the tie: only positive-steering-is-left dead reckoning has the GPS path's shape.
TEST(VictoriaPark, SteeringSignMatchesGps) {
  const double end = victoria().scans.front().time + 60.0;
  const DeadReckoningRun right = dead_reckon(end, models::AckermannCarGeometry{}, 1.0);
  const DeadReckoningRun flipped = dead_reckon(end, models::AckermannCarGeometry{}, -1.0);
  ASSERT_GT(right.gps.size(), 150u);
  const double right_rms = rms_after_alignment(right.positions_at_gps, right.gps);
  const double flipped_rms = rms_after_alignment(flipped.positions_at_gps, flipped.gps);
  std::printf("[victoria] first 60 s, %zu GPS fixes: RMS after SE(2) alignment %.2f m with positive "
              "steering = left, %.2f m flipped\n",
              right.gps.size(), right_rms, flipped_rms);
  EXPECT_LT(right_rms, 2.0);
  EXPECT_GT(flipped_rms, 3.0 * right_rms);
}

}  // namespace
}  // namespace ekfslam
