// Readers of the stereo data layouts: KITTI odometry (calib.txt, times.txt,
// image_0/1, poses.txt), EuRoC ASL (sensor.yaml, data.csv) and OpenCV FileStorage
// calibration files, on the shared data and on garbage (each error names the file
// and the line or key).

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <random>
#include <stdexcept>
#include <string>

#include "ekfslam/io/euroc.hpp"
#include "ekfslam/io/kitti_odometry.hpp"
#include "ekfslam/io/opencv_calibration.hpp"
#include "ekfslam/testing/test_support.hpp"

namespace ekfslam {
namespace {

namespace fs = std::filesystem;
using ekfslam::testing::TempDir;
using ekfslam::testing::datasets_dir;

fs::path require_dataset(const fs::path& relative) {
  const fs::path path = datasets_dir() / relative;
  if (!fs::exists(path)) {
    throw std::runtime_error(path.string() +
                             " not found (set EKFSLAM_DATASETS to the datasets folder)");
  }
  return path;
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& error) {
    return error.what();
  }
  return "(no error)";
}

// ---- KITTI odometry ------------------------------------------------------------

TEST(KittiOdometry, ReadsSwingSample) {
  const KittiOdometrySequence sequence = read_kitti_odometry(require_dataset("swing_sample"));
  EXPECT_EQ(sequence.frames.size(), 220u);
  EXPECT_DOUBLE_EQ(sequence.rig.f, 400.0);
  EXPECT_DOUBLE_EQ(sequence.rig.cx, 255.5);
  EXPECT_DOUBLE_EQ(sequence.rig.cy, 191.5);
  EXPECT_NEAR(sequence.rig.baseline, 0.12, 1e-12);  // P1[0][3] = -f·B = -48
  EXPECT_EQ(sequence.rig.width, 512);
  EXPECT_EQ(sequence.rig.height, 384);
  ASSERT_TRUE(sequence.poses.has_value());
  EXPECT_EQ(sequence.poses->size(), 220u);
  EXPECT_NEAR(sequence.frames[1].time, 0.05, 1e-12);
  EXPECT_TRUE(fs::is_regular_file(sequence.frames.back().right_image));
}

const std::string kP0 = "P0: 400 0 255.5 0 0 400 191.5 0 0 0 1 0\n";
const std::string kP1 = "P1: 400 0 255.5 -48 0 400 191.5 0 0 0 1 0\n";

TEST(KittiOdometry, CalibrationErrorsNameFileAndLine) {
  TempDir dir;
  const auto error = [&](const std::string& contents) {
    const fs::path file = dir.write("calib.txt", contents);
    return error_of([&] { read_kitti_calibration(file); });
  };
  const std::string at = (dir.path() / "calib.txt").string();
  EXPECT_NE(
      error(kP0 + "P1: 400 0 255.5 -48 0 400 x 0 0 0 1 0\n").find(at + ":2: column 8 (P1[1][2])"),
      std::string::npos);
  EXPECT_NE(error(kP0 + "P1: 400 0 255.5 -48\n").find(at + ":2: expected 13 fields"),
            std::string::npos);
  EXPECT_NE(error(kP0).find("P1 (right projection) missing"), std::string::npos);
  EXPECT_NE(error("").find(at + ":1: empty file"), std::string::npos);
  EXPECT_NE(
      error(kP0 + "P1: 400 0 255.5 48 0 400 191.5 0 0 0 1 0\n").find(at + ":2: P1[0][3] must be"),
      std::string::npos);
  EXPECT_NE(error(kP0 + "P1: 410 0 255.5 -48 0 410 191.5 0 0 0 1 0\n")
                .find(at + ":2: P1 has another focal"),
            std::string::npos);
  EXPECT_NE(error("P0 400 0 255.5 0 0 400 191.5 0 0 0 1 0\n")
                .find(at + ":1: expected '<name>: <numbers>'"),
            std::string::npos);
  EXPECT_NE(error(kP0 + kP0 + kP1).find(at + ":2: P0 given twice"), std::string::npos);
  const fs::path good =
      dir.write("calib.txt", "# comment\n" + kP0 + kP1 + "P2: 1 2 3 4 5 6 7 8 9 10 11 12\n");
  EXPECT_NEAR(read_kitti_calibration(good).baseline, 0.12, 1e-12);
}

TEST(KittiOdometry, LayoutErrorsNameTheMissingPiece) {
  TempDir dir;
  dir.write("calib.txt", kP0 + kP1);
  dir.write("times.txt", "0.0\n0.05\n");
  EXPECT_NE(error_of([&] {
              read_kitti_odometry(dir.path());
            }).find((dir.path() / "times.txt").string() + ":1: frame 0: image"),
            std::string::npos);
  dir.write("image_0/000000.png", "x");
  dir.write("image_1/000000.png", "x");
  dir.write("times.txt", "0.1\n0.05\n");
  EXPECT_NE(error_of([&] {
              read_kitti_odometry(dir.path());
            }).find((dir.path() / "times.txt").string() + ":2: time 0.050000 goes backwards"),
            std::string::npos);
  EXPECT_NE(error_of([&] { read_kitti_odometry(dir.path() / "nothing"); }).find("not a directory"),
            std::string::npos);
}

// ---- EuRoC ----------------------------------------------------------------------

TEST(Euroc, ReadsTheMicroSequence) {
  const EurocStereoSequence euroc = read_euroc_stereo(require_dataset("euroc_V1_01_easy_micro"));
  EXPECT_EQ(euroc.frames.size(), 40u);
  EXPECT_DOUBLE_EQ(euroc.cam0.camera.fx(), 458.654);
  EXPECT_DOUBLE_EQ(euroc.cam1.camera.cx(), 379.999);
  EXPECT_DOUBLE_EQ(euroc.cam0.camera.distortion().k1, -0.28340811);
  EXPECT_EQ(euroc.cam0.camera.width(), 752);
  EXPECT_DOUBLE_EQ(euroc.cam0.rate_hz, 20.0);
  // cam1 sits ~11 cm to the right of cam0 (x of the cam0 frame).
  EXPECT_NEAR(euroc.rig.t_right_left.norm(), 0.110, 0.001);
  EXPECT_LT(euroc.rig.t_right_left.x(), -0.109);
  ASSERT_TRUE(euroc.groundtruth.has_value());
  EXPECT_GT(euroc.groundtruth->size(), 100u);
}

const std::string kSensorYaml = R"(%YAML:1.0
sensor_type: camera
T_BS:
  cols: 4
  rows: 4
  data: [1.0, 0.0, 0.0, 0.1, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
rate_hz: 20
resolution: [752, 480]
camera_model: pinhole
intrinsics: [458.654, 457.296, 367.215, 248.375]
distortion_model: radial-tangential
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
)";

std::string replaced(std::string text, const std::string& from, const std::string& to) {
  const std::size_t at = text.find(from);
  if (at == std::string::npos) throw std::logic_error("test: '" + from + "' not in text");
  return text.replace(at, from.size(), to);
}

TEST(Euroc, SensorYamlErrorsNameFileAndKey) {
  TempDir dir;
  const fs::path file = dir.path() / "sensor.yaml";
  const auto error = [&](const std::string& contents) {
    dir.write("sensor.yaml", contents);
    return error_of([&] { read_euroc_camera_sensor(file); });
  };
  EXPECT_NO_THROW(dir.write("sensor.yaml", kSensorYaml); read_euroc_camera_sensor(file));
  const std::string at = file.string();
  EXPECT_NE(error(replaced(kSensorYaml, "intrinsics: [458.654, 457.296, 367.215, 248.375]",
                           "intrinsics: [458.654, 457.296, 367.215]"))
                .find(at + ": key 'intrinsics': expected 4 numbers, found 3"),
            std::string::npos);
  EXPECT_NE(error(replaced(kSensorYaml, "radial-tangential", "equidistant"))
                .find(at + ": key 'distortion_model': only 'radial-tangential'"),
            std::string::npos);
  EXPECT_NE(error(replaced(kSensorYaml, "resolution: [752, 480]\n", ""))
                .find(at + ": key 'resolution': missing"),
            std::string::npos);
  EXPECT_NE(error(replaced(kSensorYaml, "0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0",
                           "0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0"))
                .find(at + ": key 'T_BS': not a rigid transform"),
            std::string::npos);
  EXPECT_NE(error(replaced(kSensorYaml, "[458.654,", "[abc,")).find(at + ": key 'intrinsics'"),
            std::string::npos);
  // A YAML syntax error: OpenCV's parser reports the line.
  EXPECT_NE(error(replaced(kSensorYaml, "rate_hz: 20", "rate_hz: [20")).find(at + ":"),
            std::string::npos);
  EXPECT_NE(error_of([&] {
              read_euroc_camera_sensor(dir.path() / "missing.yaml");
            }).find("missing.yaml: cannot open file"),
            std::string::npos);
}

TEST(Euroc, ImageListErrorsNameFileAndLine) {
  TempDir dir;
  dir.write("cam0/data/100.png", "x");
  dir.write("cam0/data/200.png", "x");
  const fs::path csv = dir.path() / "cam0" / "data.csv";
  const auto error = [&](const std::string& contents) {
    dir.write("cam0/data.csv", contents);
    return error_of([&] { read_euroc_image_list(csv); });
  };
  const std::string header = "#timestamp [ns],filename\n";
  dir.write("cam0/data.csv", header + "100,100.png\r\n200,200.png\n");
  EXPECT_EQ(read_euroc_image_list(csv).size(), 2u);
  EXPECT_NE(error(header + "100,100.png\n1x0,200.png\n").find(csv.string() + ":3: timestamp '1x0'"),
            std::string::npos);
  EXPECT_NE(error(header + "200,200.png\n100,100.png\n")
                .find(csv.string() + ":3: timestamp 100 does not increase"),
            std::string::npos);
  EXPECT_NE(error(header + "100,100.png\n300,300.png\n").find(csv.string() + ":3: image"),
            std::string::npos);
  EXPECT_NE(
      error(header + "100;100.png\n").find(csv.string() + ":2: expected 'timestamp [ns],filename'"),
      std::string::npos);
  EXPECT_NE(error(header).find(csv.string() + ":1: no images listed"), std::string::npos);
}

// ---- OpenCV FileStorage calibration ----------------------------------------------

TEST(OpenCvCalibration, ReadsTheStereoChessboardSampleFiles) {
  const fs::path dir = require_dataset("opencv_samples/stereo_chessboard");
  const OpenCvStereoCalibration stereo =
      read_opencv_stereo_calibration(dir / "intrinsics.yml", 640, 480);
  EXPECT_NEAR(stereo.left.fx(), 534.80326845051309, 1e-9);
  EXPECT_NEAR(stereo.right.cx(), 334.55744527912015, 1e-9);
  EXPECT_NEAR(stereo.left.distortion().k1, 0.29589439552724328, 1e-12);
  EXPECT_FALSE(stereo.R_right_left.has_value());  // the sample ships no extrinsics.yml
  EXPECT_NE(error_of([&] { stereo.rig(); }).find("no extrinsics"), std::string::npos);
  const vision::PinholeCamera single = read_opencv_camera(dir / "left_intrinsics.yml");
  EXPECT_EQ(single.width(), 640);
  EXPECT_EQ(single.height(), 480);
  EXPECT_NEAR(single.fx(), 535.91573396163199, 1e-9);
}

const std::string kStereoYaml = R"(%YAML:1.0
M1: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]
D1: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.1, 0.01, 0., 0., 0. ]
M2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]
D2: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.1, 0.01, 0., 0., 0. ]
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]
T: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ -0.12, 0., 0. ]
)";

TEST(OpenCvCalibration, StereoFileErrorsNameFileAndKey) {
  TempDir dir;
  const fs::path file = dir.path() / "stereo.yml";
  const auto error = [&](const std::string& contents) {
    dir.write("stereo.yml", contents);
    return error_of([&] { read_opencv_stereo_calibration(file, 640, 480); });
  };
  dir.write("stereo.yml", kStereoYaml);
  const OpenCvStereoCalibration good = read_opencv_stereo_calibration(file, 640, 480);
  EXPECT_NEAR(good.rig().t_right_left.x(), -0.12, 1e-12);
  const std::string at = file.string();
  EXPECT_NE(error(replaced(kStereoYaml, "data: [ -0.12, 0., 0. ]", "data: [ -0.12, 0. ]"))
                .find(at + ": key 'T'"),
            std::string::npos);
  EXPECT_NE(error(replaced(kStereoYaml, "data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]",
                           "data: [ 1., 0., 0., 0., 2., 0., 0., 0., 1. ]"))
                .find(at + ": key 'R': not a rotation"),
            std::string::npos);
  EXPECT_NE(error(replaced(kStereoYaml, "M2: !!opencv-matrix", "M3: !!opencv-matrix"))
                .find(at + ": key 'M2': missing"),
            std::string::npos);
  EXPECT_NE(error(replaced(kStereoYaml, "data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]",
                           "data: [ 500., 3., 320., 0., 500., 240., 0., 0., 1. ]"))
                .find(at + ": key 'M1': not a camera matrix"),
            std::string::npos);
  EXPECT_NE(error(replaced(kStereoYaml, "   data: [ -0.1, 0.01, 0., 0., 0. ]\nM2",
                           "   data: [ -0.1, 0.01, 0., 0., 0.5 ]\nM2"))
                .find("(no error)"),
            std::string::npos);  // k3 is supported
  const std::string syntax =
      error(replaced(kStereoYaml, "   rows: 3\n   cols: 1", "   rows: 3\n  cols 1 :: ["));
  EXPECT_NE(syntax.find(at + ":"), std::string::npos) << syntax;
  EXPECT_NE(error("not a calibration file at all\n").find(at), std::string::npos);
  EXPECT_NE(error_of([&] {
              read_opencv_stereo_calibration(dir.path() / "none.yml", 640, 480);
            }).find("none.yml: cannot open file"),
            std::string::npos);
}

}  // namespace
}  // namespace ekfslam
