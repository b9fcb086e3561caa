// Trajectory readers on evo's real test files, writer round trips, and every kind of
// malformed input: each must throw std::runtime_error naming the file and the 1-based
// line ("<file>:<line>: ...").

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <numbers>
#include <stdexcept>
#include <string>

#include "ekfslam/io/trajectory_io.hpp"
#include "ekfslam/testing/test_support.hpp"

namespace ekfslam {
namespace {

namespace fs = std::filesystem;

using ekfslam::testing::datasets_dir;

/// The evo test data folder; throws (the test fails, never skips) when it is missing.
fs::path evo_testdata_dir() {
  const fs::path dir = datasets_dir() / "evo_testdata";
  if (!fs::is_regular_file(dir / "KITTI_00_gt.txt")) {
    throw std::runtime_error("evo test data not found at " + dir.string() +
                             " (set EKFSLAM_DATASETS to the datasets folder)");
  }
  return dir;
}

/// A fresh folder for this test's files, removed afterwards.
class TrajectoryFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() /
           ("ekfslam_trajectory_io_" + std::string(info->name()) + "_" +
            std::to_string(std::chrono::steady_clock::now().time_since_epoch().count()));
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path write(const std::string& name, const std::string& contents) const {
    const fs::path file = dir_ / name;
    std::ofstream(file, std::ios::binary) << contents;
    return file;
  }

  fs::path dir_;
};

/// Runs `read`, which must throw std::runtime_error whose message starts with
/// "<file>:<line>:" and contains `detail`.
template <typename Read>
void expect_parse_error(Read read, const fs::path& file, std::size_t line, const std::string& detail) {
  try {
    read();
    ADD_FAILURE() << "no error for " << file << " (expected line " << line << ": " << detail << ")";
  } catch (const std::runtime_error& error) {
    const std::string message = error.what();
    const std::string location = file.string() + ":" + std::to_string(line) + ":";
    EXPECT_EQ(message.rfind(location, 0), 0u) << "message: " << message << "\nexpected to start with " << location;
    EXPECT_NE(message.find(detail), std::string::npos) << "message: " << message << "\nexpected: " << detail;
  }
}

constexpr const char* kGoodTumLine = "1.0 0 0 0 0 0 0 1\n";

// ---------------------------------------------------------------------------
// Real files

TEST(TrajectoryReaders, TumGroundTruth) {
  const Trajectory trajectory = read_tum_trajectory(evo_testdata_dir() / "fr2_desk_groundtruth.txt");
  ASSERT_EQ(trajectory.size(), 20957u);  // 20960 lines less the 3 comment lines
  // First row: 1311868163.8697 -0.1357 -1.4217 1.4764 0.6453 -0.5498 0.3363 -0.4101
  EXPECT_DOUBLE_EQ(trajectory.front().time, 1311868163.8697);
  EXPECT_EQ(trajectory.front().pose.translation(), Eigen::Vector3d(-0.1357, -1.4217, 1.4764));
  const Eigen::Quaterniond expected = Eigen::Quaterniond(-0.4101, 0.6453, -0.5498, 0.3363).normalized();
  EXPECT_LT((trajectory.front().pose.linear() - expected.toRotationMatrix()).norm(), 1e-15);
  EXPECT_DOUBLE_EQ(trajectory.back().time, 1311868263.2342);
  for (const StampedPose& stamped : trajectory) {
    ASSERT_LT((stamped.pose.linear().transpose() * stamped.pose.linear() - Eigen::Matrix3d::Identity()).norm(),
              1e-14);  // the 4-digit quaternions were normalised
  }
}

TEST(TrajectoryReaders, EurocGroundTruth) {
  const Trajectory trajectory = read_euroc_trajectory(evo_testdata_dir() / "V102_groundtruth.csv");
  ASSERT_EQ(trajectory.size(), 16702u);
  // First row: 1403715524907143168,0.515356,1.996773,0.971104,0.161996,0.789985,-0.205376,0.554528
  EXPECT_DOUBLE_EQ(trajectory.front().time, 1403715524.907143168);
  EXPECT_EQ(trajectory.front().pose.translation(), Eigen::Vector3d(0.515356, 1.996773, 0.971104));
  // EuRoC stores w first.
  const Eigen::Quaterniond expected =
      Eigen::Quaterniond(0.161996, 0.789985, -0.205376, 0.554528).normalized();
  EXPECT_LT((trajectory.front().pose.linear() - expected.toRotationMatrix()).norm(), 1e-15);
  EXPECT_DOUBLE_EQ(trajectory.back().time, 1403715608.412143104);
  // 200 Hz: consecutive stamps 5 ms apart, to the ns the double can hold at 1.4e9 s.
  EXPECT_NEAR(trajectory[1].time - trajectory[0].time, 0.005, 1e-6);
}

TEST(TrajectoryReaders, KittiWithAndWithoutTimes) {
  const fs::path dir = evo_testdata_dir();
  const Trajectory by_index = read_kitti_trajectory(dir / "KITTI_00_gt.txt");
  ASSERT_EQ(by_index.size(), 4541u);
  EXPECT_EQ(by_index[0].time, 0.0);
  EXPECT_EQ(by_index[4540].time, 4540.0);
  // Row 2: 9.999978e-01 5.272628e-04 -2.066935e-03 -4.690294e-02 -5.296506e-04 ...
  EXPECT_EQ(by_index[1].pose.matrix()(0, 0), 9.999978e-01);
  EXPECT_EQ(by_index[1].pose.matrix()(0, 1), 5.272628e-04);
  EXPECT_EQ(by_index[1].pose.translation(), Eigen::Vector3d(-4.690294e-02, -2.839928e-02, 8.586941e-01));

  const Trajectory timed = read_kitti_trajectory(dir / "KITTI_00_gt.txt", dir / "KITTI_00_gt_times.txt");
  ASSERT_EQ(timed.size(), 4541u);
  EXPECT_EQ(timed[1].time, 1.037359e-01);
  EXPECT_EQ(timed.back().time, 4.705816e+02);
  EXPECT_EQ(timed[1].pose.matrix(), by_index[1].pose.matrix());
}

TEST(TrajectoryReaders, FormatNames) {
  EXPECT_EQ(parse_trajectory_format("tum"), TrajectoryFormat::kTum);
  EXPECT_EQ(parse_trajectory_format("kitti"), TrajectoryFormat::kKitti);
  EXPECT_EQ(parse_trajectory_format("euroc"), TrajectoryFormat::kEuroc);
  EXPECT_THROW(parse_trajectory_format("bag"), std::invalid_argument);
}

// ---------------------------------------------------------------------------
// Writers

Trajectory some_trajectory() {
  Trajectory trajectory;
  for (int i = 0; i < 25; ++i) {
    Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
    pose.linear() = (Eigen::AngleAxisd(0.37 * i, Eigen::Vector3d::UnitZ()) *
                     Eigen::AngleAxisd(0.11 * i - 1.0, Eigen::Vector3d(1, 1, 0).normalized()))
                        .toRotationMatrix();
    pose.translation() = Eigen::Vector3d(std::sin(0.1 * i) * 123.456789, 1e-7 * i, -98765.4321 + i / 3.0);
    trajectory.push_back({1311868163.123456789 + i / 30.0, pose});
  }
  return trajectory;
}

TEST_F(TrajectoryFiles, TumRoundTrip) {
  const Trajectory original = some_trajectory();
  const fs::path file = dir_ / "out.tum";
  write_tum_trajectory(file, original);
  const Trajectory read_back = read_tum_trajectory(file);
  ASSERT_EQ(read_back.size(), original.size());
  for (std::size_t i = 0; i < original.size(); ++i) {
    // %.9f: 0.5 ns, below the 2.4e-7 s resolution of a double at 1.3e9 s anyway.
    EXPECT_NEAR(read_back[i].time, original[i].time, 5e-10 + 2.4e-7);
    // 17 significant digits round-trip positions exactly; the rotation goes through a
    // quaternion and back, a few ulps.
    EXPECT_EQ(read_back[i].pose.translation(), original[i].pose.translation());
    EXPECT_LT((read_back[i].pose.linear() - original[i].pose.linear()).cwiseAbs().maxCoeff(), 1e-15);
  }
}

TEST_F(TrajectoryFiles, KittiRoundTripIsExact) {
  const Trajectory original = some_trajectory();
  const fs::path poses = dir_ / "poses.txt";
  const fs::path times = dir_ / "times.txt";
  write_kitti_trajectory(poses, original);
  write_kitti_times(times, original);
  const Trajectory read_back = read_kitti_trajectory(poses, times);
  ASSERT_EQ(read_back.size(), original.size());
  for (std::size_t i = 0; i < original.size(); ++i) {
    EXPECT_EQ(read_back[i].pose.matrix(), original[i].pose.matrix()) << i;
    EXPECT_NEAR(read_back[i].time, original[i].time, 2.4e-7) << i;
  }
}

TEST_F(TrajectoryFiles, RealFilesSurviveARoundTrip) {
  const fs::path dir = evo_testdata_dir();
  const Trajectory original = read_euroc_trajectory(dir / "V102_groundtruth.csv");
  write_tum_trajectory(dir_ / "v102.tum", original);
  const Trajectory read_back = read_tum_trajectory(dir_ / "v102.tum");
  ASSERT_EQ(read_back.size(), original.size());
  for (std::size_t i = 0; i < original.size(); i += 97) {
    EXPECT_EQ(read_back[i].time, original[i].time);
    EXPECT_EQ(read_back[i].pose.translation(), original[i].pose.translation());
  }
}

TEST_F(TrajectoryFiles, WriterReportsAnUnwritableFile) {
  EXPECT_THROW(write_tum_trajectory(dir_ / "no_such_folder" / "x.tum", some_trajectory()),
               std::runtime_error);
}

TEST(PlanarTrajectory, LiftsRowsToRotationsAboutZ) {
  const Trajectory trajectory = planar_trajectory({{0.0, 1.0, 2.0, 0.0}, {0.5, -3.0, 4.0, std::numbers::pi / 2}});
  ASSERT_EQ(trajectory.size(), 2u);
  EXPECT_EQ(trajectory[1].time, 0.5);
  EXPECT_EQ(trajectory[1].pose.translation(), Eigen::Vector3d(-3.0, 4.0, 0.0));
  // Heading pi/2: the body x axis points along world +y.
  EXPECT_LT((trajectory[1].pose.linear() * Eigen::Vector3d::UnitX() - Eigen::Vector3d::UnitY()).norm(), 1e-15);
  EXPECT_EQ(trajectory[0].pose.linear(), Eigen::Matrix3d::Identity());
}

// ---------------------------------------------------------------------------
// Tolerated input

TEST_F(TrajectoryFiles, CommentsBlankLinesCrLfAndRepeatedTimesAreAccepted) {
  const fs::path file = write("ok.tum",
                              "# header\r\n"
                              "\r\n"
                              "  # indented comment\r\n"
                              "1.0\t0 0 0  0 0 0 1\r\n"
                              "1.0 +1 -2 3e-1 0 0 0 1\r\n"  // repeated stamp, '+' sign, exponent
                              "2.0 0 0 0 0 0 0.7071068 0.7071068\r\n");
  const Trajectory trajectory = read_tum_trajectory(file);
  ASSERT_EQ(trajectory.size(), 3u);
  EXPECT_EQ(trajectory[1].pose.translation(), Eigen::Vector3d(1.0, -2.0, 0.3));
}

TEST_F(TrajectoryFiles, NearUnitQuaternionIsNormalised) {
  // |q| = 1.005: within kQuaternionNormTolerance.
  const fs::path file = write("near_unit.tum", "0 0 0 0 0 0 0.099833 0.999988\n");
  const Trajectory trajectory = read_tum_trajectory(file);
  const Eigen::Matrix3d r = trajectory[0].pose.linear();
  EXPECT_LT((r.transpose() * r - Eigen::Matrix3d::Identity()).norm(), 1e-15);
  EXPECT_NEAR(Eigen::AngleAxisd(r).angle(), 2.0 * std::atan2(0.099833, 0.999988), 1e-15);
}

// ---------------------------------------------------------------------------
// Garbage

TEST_F(TrajectoryFiles, TumGarbage) {
  const auto tum = [](const fs::path& file) { return [file] { read_tum_trajectory(file); }; };
  fs::path f;
  f = write("text.tum", std::string(kGoodTumLine) + "# c\n2.0 0 zero 0 0 0 0 1\n");
  expect_parse_error(tum(f), f, 3, "column 3 (ty): 'zero' is not a number");
  f = write("suffix.tum", "1.0 0 0 0.5m 0 0 0 1\n");
  expect_parse_error(tum(f), f, 1, "'0.5m' is not a number");
  f = write("short.tum", std::string(kGoodTumLine) + "2.0 0 0 0 0 0 1\n");
  expect_parse_error(tum(f), f, 2, "expected 8 fields (t tx ty tz qx qy qz qw), found 7");
  f = write("long.tum", "1.0 0 0 0 0 0 0 1 9\n");
  expect_parse_error(tum(f), f, 1, "expected 8 fields");
  f = write("commas.tum", "1.0,0,0,0,0,0,0,1\n");
  expect_parse_error(tum(f), f, 1, "found 1");
  f = write("nan.tum", std::string(kGoodTumLine) + "2.0 nan 0 0 0 0 0 1\n");
  expect_parse_error(tum(f), f, 2, "column 2 (tx): non-finite value 'nan'");
  f = write("NaN.tum", "NaN 0 0 0 0 0 0 1\n");
  expect_parse_error(tum(f), f, 1, "non-finite value 'NaN'");
  f = write("inf.tum", "1.0 0 0 -inf 0 0 0 1\n");
  expect_parse_error(tum(f), f, 1, "non-finite");
  f = write("zero_q.tum", std::string(kGoodTumLine) + kGoodTumLine + "3.0 1 2 3 0 0 0 0\n");
  expect_parse_error(tum(f), f, 3, "zero quaternion");
  f = write("big_q.tum", "1.0 0 0 0 0 0 1 1\n");  // |q| = 1.414
  expect_parse_error(tum(f), f, 1, "quaternion norm 1.41421 is not close to 1");
  f = write("backwards.tum", "1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 0 1\n\n1.5 0 0 0 0 0 0 1\n");
  expect_parse_error(tum(f), f, 4, "timestamp 1.500000000 goes backwards (previous 2.000000000)");
}

TEST_F(TrajectoryFiles, MissingAndEmptyFiles) {
  const fs::path missing = dir_ / "missing.tum";
  for (const auto& read : {std::function<void()>([&] { read_tum_trajectory(missing); }),
                           std::function<void()>([&] { read_kitti_trajectory(missing); }),
                           std::function<void()>([&] { read_euroc_trajectory(missing); })}) {
    // No line to name: the message names the file.
    try {
      read();
      ADD_FAILURE() << "no error for a missing file";
    } catch (const std::runtime_error& error) {
      EXPECT_EQ(std::string(error.what()), missing.string() + ": cannot open file");
    }
  }
  const fs::path empty = write("empty.tum", "");
  expect_parse_error([&] { read_tum_trajectory(empty); }, empty, 1, "empty file: no poses");
  const fs::path comments = write("comments.csv", "#timestamp [ns], p_x\n\n# nothing\n");
  expect_parse_error([&] { read_euroc_trajectory(comments); }, comments, 3,
                     "no poses in 3 line(s) (only comments and blank lines)");
  const fs::path blank_kitti = write("blank.kitti", "\n\n");
  expect_parse_error([&] { read_kitti_trajectory(blank_kitti); }, blank_kitti, 2, "no poses");
}

TEST_F(TrajectoryFiles, KittiGarbage) {
  const std::string identity = "1 0 0 0 0 1 0 0 0 0 1 0\n";
  const auto kitti = [](const fs::path& file) { return [file] { read_kitti_trajectory(file); }; };
  fs::path f;
  f = write("eleven.kitti", identity + "1 0 0 0 0 1 0 0 0 0 1\n");
  expect_parse_error(kitti(f), f, 2, "expected 12 fields (3x4 row-major [R|t]), found 11");
  f = write("text.kitti", "1 0 0 0 0 1 0 0 0 0 1 x\n");
  expect_parse_error(kitti(f), f, 1, "column 12 (tz): 'x' is not a number");
  f = write("nan.kitti", identity + identity + "1 0 0 0 0 nan 0 0 0 0 1 0\n");
  expect_parse_error(kitti(f), f, 3, "column 6 (r22): non-finite");
  f = write("scaled.kitti", "2 0 0 0 0 2 0 0 0 0 2 0\n");
  expect_parse_error(kitti(f), f, 1, "rotation part is not orthonormal");
  f = write("mirror.kitti", identity + "-1 0 0 0 0 1 0 0 0 0 1 0\n");
  expect_parse_error(kitti(f), f, 2, "non-positive determinant");

  const fs::path poses = write("poses.kitti", identity + identity + identity);
  const fs::path short_times = write("short_times.txt", "0.0\n0.1\n");
  expect_parse_error([&] { read_kitti_trajectory(poses, short_times); }, poses, 3,
                     "no time for this pose: " + short_times.string() + " has only 2 time(s)");
  const fs::path long_times = write("long_times.txt", "0.0\n# c\n0.1\n0.2\n0.3\n");
  expect_parse_error([&] { read_kitti_trajectory(poses, long_times); }, long_times, 5,
                     "more times than poses: " + poses.string() + " has 3 pose(s)");
  const fs::path backwards = write("backwards_times.txt", "0.0\n0.2\n0.1\n");
  expect_parse_error([&] { read_kitti_trajectory(poses, backwards); }, backwards, 3,
                     "time 0.100000000 goes backwards");
  const fs::path two_columns = write("two_columns.txt", "0.0 1\n");
  expect_parse_error([&] { read_kitti_trajectory(poses, two_columns); }, two_columns, 1,
                     "expected 1 fields");
}

TEST_F(TrajectoryFiles, EurocGarbage) {
  const std::string header = "#timestamp [ns],p_x,p_y,p_z,q_w,q_x,q_y,q_z\n";
  const std::string good = "1403715524907143168,0,0,0,1,0,0,0\n";
  const auto euroc = [](const fs::path& file) { return [file] { read_euroc_trajectory(file); }; };
  fs::path f;
  f = write("float_stamp.csv", header + "1.4037155e18,0,0,0,1,0,0,0\n");
  expect_parse_error(euroc(f), f, 2, "'1.4037155e18' is not an integer number of nanoseconds");
  f = write("few.csv", header + good + "1403715524912143104,0,0,0,1,0,0\n");
  expect_parse_error(euroc(f), f, 3, "expected at least 8 comma-separated fields");
  f = write("spaces.csv", header + "1403715524907143168 0 0 0 1 0 0 0\n");
  expect_parse_error(euroc(f), f, 2, "found 1");
  f = write("nan.csv", header + good + "1403715524912143104,0,NaN,0,1,0,0,0\n");
  expect_parse_error(euroc(f), f, 3, "column 3 (p_y): non-finite value 'NaN'");
  f = write("empty_field.csv", header + "1403715524907143168,0,,0,1,0,0,0\n");
  expect_parse_error(euroc(f), f, 2, "column 3 (p_y): '' is not a number");
  f = write("zero_q.csv", header + "1403715524907143168,0,0,0,0,0,0,0\n");
  expect_parse_error(euroc(f), f, 2, "zero quaternion");
  f = write("half_q.csv", header + "1403715524907143168,0,0,0,0.5,0,0,0\n");
  expect_parse_error(euroc(f), f, 2, "quaternion norm 0.5 is not close to 1");
  f = write("backwards.csv", header + good + "1403715524902143168,0,0,0,1,0,0,0\n");
  expect_parse_error(euroc(f), f, 3, "goes backwards");
  // Extra columns (velocities, biases) and spaces after commas are fine.
  f = write("extra.csv", header + "1403715524907143168, 1, 2, 3, 1, 0, 0, 0, 9, 9, 9\n");
  EXPECT_EQ(read_euroc_trajectory(f).front().pose.translation(), Eigen::Vector3d(1, 2, 3));
}

}  // namespace
}  // namespace ekfslam
