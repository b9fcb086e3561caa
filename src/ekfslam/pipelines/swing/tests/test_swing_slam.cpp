// The swing-angle pipeline end to end on swing_sample (calibration, swing error, clusters,
// output files) and on bad sequences made from a few of its frames.

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>

#include "ekfslam/io/swing_truth.hpp"
#include "ekfslam/pipelines/swing/feature_cluster.hpp"
#include "ekfslam/pipelines/swing/swing_front_end.hpp"
#include "ekfslam/pipelines/swing/swing_report.hpp"
#include "ekfslam/pipelines/swing/swing_slam.hpp"

namespace ekfslam::pipelines::swing {
namespace {

namespace fs = std::filesystem;

fs::path datasets_dir() {
  if (const char* from_environment = std::getenv("EKFSLAM_DATASETS")) return from_environment;
  return EKFSLAM_DATASETS_DIR;
}

fs::path swing_sample() {
  const fs::path dir = datasets_dir() / "swing_sample";
  if (!fs::is_directory(dir)) {
    throw std::runtime_error("data set not found: " + dir.string() +
                             " (set EKFSLAM_DATASETS to the datasets folder)");
  }
  return dir;
}

std::vector<std::string> read_lines(const fs::path& file) {
  std::ifstream in(file);
  std::vector<std::string> lines;
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

// One run over the whole sample, shared by the tests below (~10 s in Release).
class SwingSampleRun : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    sequence_ = new SwingSequence(read_swing_sequence(swing_sample()));
    result_ = new SwingSlamResult(run_swing_slam(*sequence_));
    truth_ =
        new std::vector<io::SwingTruthSample>(io::read_swing_truth(swing_sample() / "swing.txt"));
    errors_ = new SwingErrorSummary(*evaluate_swing_result(
        *result_, *truth_, io::read_swing_axis(swing_sample() / "axis.txt")));
  }
  static void TearDownTestSuite() {
    delete sequence_;
    delete result_;
    delete truth_;
    delete errors_;
  }
  static SwingSequence* sequence_;
  static SwingSlamResult* result_;
  static std::vector<io::SwingTruthSample>* truth_;
  static SwingErrorSummary* errors_;
};
SwingSequence* SwingSampleRun::sequence_ = nullptr;
SwingSlamResult* SwingSampleRun::result_ = nullptr;
std::vector<io::SwingTruthSample>* SwingSampleRun::truth_ = nullptr;
SwingErrorSummary* SwingSampleRun::errors_ = nullptr;

TEST_F(SwingSampleRun, CalibratesAtTheReturnToRest) {
  ASSERT_TRUE(result_->failure.empty()) << result_->failure;
  ASSERT_TRUE(result_->calibrated);
  // The house is back at 0 deg and still from frame ~210 (swing.txt: -0.10 deg at 210,
  // 0 from 213); the end needs 3 frames turning < 0.15 deg.
  EXPECT_GE(result_->calibration_end_frame, 205);
  EXPECT_LE(result_->calibration_end_frame, 219);
  // True span 49.9 deg (+24.99 .. -24.90); measured 50.5.
  EXPECT_NEAR(result_->fit.span_rad * 180.0 / M_PI, 49.9, 3.0);
  // axis.txt: the camera 4.6 m from the axis.
  EXPECT_NEAR(result_->fit.radius, 4.6, 0.2);
}

TEST_F(SwingSampleRun, AxisAndCentreNearAxisTxt) {
  ASSERT_TRUE(errors_->has_axis);
  // Measured 0.28 deg and 0.015 m with the poses weighted by their rotation variance
  // (0.51 deg with equal weights). Bound: the 0.5 deg; the fit's own std is
  // 0.14 deg, so 0.5 deg is ~3.5 sigma.
  EXPECT_LT(errors_->axis_error_deg, 0.5);
  EXPECT_LT(errors_->centre_error_m, 0.05);
}

TEST_F(SwingSampleRun, SwingErrorWithinThreeDegrees) {
  ASSERT_EQ(errors_->frames, 220);
  EXPECT_EQ(errors_->missing_frames, 0);
  EXPECT_EQ(errors_->first_loop_closure_frame, -1);  // a calibration swing, no revolution
  // Issue 5: within +/-3 deg before the first loop closure. Measured 0.33 deg max, 0.08 rms
  // (0.52 / 0.14 before the structure refinement); bound: the paper's +/-1 deg after its
  // loop closure, which this calibration-only run should already meet.
  EXPECT_LT(errors_->max_abs_error_before_deg, 1.0);
  EXPECT_LT(errors_->rms_error_deg, 0.2);
  EXPECT_LT(std::abs(errors_->final_error_deg), 0.5);
  // The std is meaningful: not zero after the reference frame.
  EXPECT_GT(result_->frames.back().swing_std_rad, 0.0);
}

TEST_F(SwingSampleRun, ClusterCountAndMatches) {
  // Measured 8 clusters over the +/-25 deg swing (6 of them on the sunlit side, where the
  // shadows end clusters early); the paper's ~20 deg per cluster would give 3-5.
  EXPECT_GE(result_->landmarks.size(), 3u);
  EXPECT_LE(result_->landmarks.size(), 15u);
  int measured = 0;
  for (const SwingFrameResult& f : result_->frames) {
    if (f.measured) {
      ++measured;
      EXPECT_GE(f.matches, 16) << "frame " << f.frame;  // eq. (6) needs 16 matches
    }
  }
  EXPECT_GE(measured, 215);  // every frame of the sample is good
  for (const SwingLandmarkResult& l : result_->landmarks) EXPECT_GE(l.world_features.size(), 16u);
  // The reference cluster is the frame-0 camera.
  EXPECT_LT(result_->landmarks.front().origin.norm(), 1e-6);
  // Tracked span (IV-B): measured max 25.1 deg, median 9.9 deg (paper: ~20 deg with Locally
  // Maximal). No cluster is tried beyond a 40 deg relative rotation, so none can exceed ~45.
  double max_span_deg = 0.0;
  for (const SwingLandmarkResult& l : result_->landmarks) {
    const double span_deg = l.tracked_span_rad * 180.0 / std::numbers::pi;
    EXPECT_GE(span_deg, 0.0);
    EXPECT_LE(span_deg, 45.0) << "cluster " << l.id;
    max_span_deg = std::max(max_span_deg, span_deg);
  }
  EXPECT_GT(max_span_deg, 10.0);
}

TEST_F(SwingSampleRun, OutputFiles) {
  const fs::path out = fs::temp_directory_path() / "ekfslam_test_swing_outputs";
  fs::create_directories(out);
  write_swing_csv(out / "swing.csv", *result_);
  write_swing_trajectory(out / "trajectory.tum", *result_);
  write_swing_map_ply(out / "map.ply", *result_);
  const auto csv = read_lines(out / "swing.csv");
  ASSERT_EQ(csv.size(), 221u);
  EXPECT_EQ(csv[0], "frame,time_s,swing_deg,swing_std_deg,landmarks,matches");
  int frame = -1, landmarks = 0, matches = 0;
  double time = 0, deg = 0, std_deg = 0;
  char c[5];
  std::istringstream row(csv[100]);
  row >> frame >> c[0] >> time >> c[1] >> deg >> c[2] >> std_deg >> c[3] >> landmarks >> c[4] >>
      matches;
  EXPECT_EQ(frame, 99);
  EXPECT_NEAR(time, 4.95, 1e-9);
  EXPECT_GT(landmarks, 0);
  const auto tum = read_lines(out / "trajectory.tum");
  EXPECT_EQ(tum.size(), 221u);  // header comment + one pose per frame
  const auto ply = read_lines(out / "map.ply");
  ASSERT_GT(ply.size(), 10u);
  EXPECT_EQ(ply[0], "ply");
  EXPECT_EQ(ply[1], "format ascii 1.0");
  std::size_t vertices = 0;
  for (const SwingLandmarkResult& l : result_->landmarks) vertices += 1 + l.world_features.size();
  EXPECT_NE(std::find(ply.begin(), ply.end(), "element vertex " + std::to_string(vertices)),
            ply.end());
  const auto header_end = std::find(ply.begin(), ply.end(), "end_header");
  ASSERT_NE(header_end, ply.end());
  EXPECT_EQ(static_cast<std::size_t>(ply.end() - header_end - 1), vertices);
  const nlohmann::json summary = swing_summary_json(*result_, *errors_);
  EXPECT_EQ(summary["frames"], 220);
  EXPECT_TRUE(summary.contains("evaluation"));
  EXPECT_TRUE(summary["evaluation"].contains("calibration_axis_error_deg"));
  fs::remove_all(out);
}

// ---------------------------------------------------------------------------------------
// Bad input: sequences of the first frames of swing_sample with one thing broken.

class BadSequence : public ::testing::Test {
 protected:
  void SetUp() override {
    std::random_device device;
    dir_ = fs::temp_directory_path() / ("ekfslam_test_swing_bad_" + std::to_string(device()));
    fs::create_directories(dir_ / "image_0");
    fs::create_directories(dir_ / "image_1");
    const fs::path source = swing_sample();
    fs::copy_file(source / "calib.txt", dir_ / "calib.txt");
    std::ofstream times(dir_ / "times.txt");
    for (int i = 0; i < kFrames; ++i) {
      const std::string name = fmt_name(i);
      fs::copy_file(source / "image_0" / name, dir_ / "image_0" / name);
      fs::copy_file(source / "image_1" / name, dir_ / "image_1" / name);
      times << 0.05 * i << "\n";
    }
  }
  void TearDown() override { fs::remove_all(dir_); }
  static std::string fmt_name(int i) {
    char name[16];
    std::snprintf(name, sizeof(name), "%06d.png", i);
    return name;
  }
  void overwrite_left(int frame, int grey) {
    const cv::Mat image(384, 512, CV_8UC1, cv::Scalar(grey));
    cv::imwrite((dir_ / "image_0" / fmt_name(frame)).string(), image);
  }
  SwingSlamResult run(std::vector<std::string>* warnings = nullptr) {
    SwingSlamOptions options;
    std::vector<std::string> seen;
    options.warn = [&seen](const std::string& w) { seen.push_back(w); };
    SwingSlamResult result = run_swing_slam(read_swing_sequence(dir_), options);
    if (warnings) *warnings = seen;
    return result;
  }
  static constexpr int kFrames = 6;
  fs::path dir_;
};

bool any_contains(const std::vector<std::string>& lines, const std::string& text) {
  for (const std::string& l : lines) {
    if (l.find(text) != std::string::npos) return true;
  }
  return false;
}

TEST_F(BadSequence, MissingFrameIsPredictedOnly) {
  fs::remove(dir_ / "image_0" / fmt_name(3));
  fs::remove(dir_ / "image_1" / fmt_name(3));
  std::vector<std::string> warnings;
  const SwingSlamResult result = run(&warnings);
  ASSERT_EQ(result.frames.size(), static_cast<std::size_t>(kFrames));
  EXPECT_EQ(result.frames[3].quality, FrameQuality::kMissing);
  EXPECT_FALSE(result.frames[3].measured);
  EXPECT_TRUE(result.frames[4].measured);
  EXPECT_TRUE(any_contains(warnings, "frame 3: missing"));
  EXPECT_TRUE(any_contains(warnings, "times.txt lists 6 frames, image_0 5, image_1 5"));
}

TEST_F(BadSequence, BlackAndSaturatedFramesArePredictedOnly) {
  overwrite_left(2, 0);
  overwrite_left(4, 255);
  std::vector<std::string> warnings;
  const SwingSlamResult result = run(&warnings);
  ASSERT_EQ(result.frames.size(), static_cast<std::size_t>(kFrames));
  EXPECT_EQ(result.frames[2].quality, FrameQuality::kBlack);
  EXPECT_EQ(result.frames[4].quality, FrameQuality::kSaturated);
  EXPECT_FALSE(result.frames[2].measured);
  EXPECT_FALSE(result.frames[4].measured);
  EXPECT_TRUE(result.frames[3].measured);
  EXPECT_TRUE(any_contains(warnings, "frame 2: black image"));
  EXPECT_TRUE(any_contains(warnings, "frame 4: saturated image"));
}

TEST_F(BadSequence, BlackFirstFrameDefersTheWorld) {
  overwrite_left(0, 0);
  const SwingSlamResult result = run();
  ASSERT_EQ(result.frames.size(), static_cast<std::size_t>(kFrames));
  EXPECT_FALSE(result.frames[0].measured);
  EXPECT_TRUE(result.frames[1].measured);
  ASSERT_FALSE(result.landmarks.empty());
  EXPECT_EQ(result.landmarks.front().created_frame, 1);
}

TEST_F(BadSequence, MismatchedImageCountsWarnAndGoOn) {
  fs::remove(dir_ / "image_1" / fmt_name(5));
  std::vector<std::string> warnings;
  const SwingSequence sequence = read_swing_sequence(dir_);
  EXPECT_TRUE(any_contains(sequence.warnings, "image_0 holds 6 images, image_1 5"));
  const SwingSlamResult result = run(&warnings);
  ASSERT_EQ(result.frames.size(), static_cast<std::size_t>(kFrames));
  EXPECT_EQ(result.frames[5].quality, FrameQuality::kMissing);
}

TEST_F(BadSequence, UnreadableCalibrationStopsWithTheFileName) {
  std::ofstream(dir_ / "calib.txt") << "P0: 1 2 three\n";
  try {
    read_swing_sequence(dir_);
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("calib.txt"), std::string::npos) << e.what();
  }
  fs::remove(dir_ / "calib.txt");
  EXPECT_THROW(read_swing_sequence(dir_), std::runtime_error);
}

TEST_F(BadSequence, RestOnlyStopsWithTheFitsMessage) {
  // Six frames at rest: the sequence ends in the calibration, the fit refuses it.
  const SwingSlamResult result = run();
  EXPECT_FALSE(result.calibrated);
  EXPECT_NE(result.failure.find("calibration swing too small to fix the axis"), std::string::npos)
      << result.failure;
  EXPECT_EQ(result.frames.size(), static_cast<std::size_t>(kFrames));
}

// ---------------------------------------------------------------------------------------
// Pieces.

TEST(AssessFrame, BlackSaturatedGood) {
  EXPECT_EQ(assess_frame(cv::Mat()), FrameQuality::kMissing);
  EXPECT_EQ(assess_frame(cv::Mat(384, 512, CV_8UC1, cv::Scalar(1))), FrameQuality::kBlack);
  EXPECT_EQ(assess_frame(cv::Mat(384, 512, CV_8UC1, cv::Scalar(255))), FrameQuality::kSaturated);
  cv::Mat image(384, 512, CV_8UC1);
  cv::randu(image, 0, 255);
  EXPECT_EQ(assess_frame(image), FrameQuality::kGood);
}

TEST(FeatureCluster, CandidatesFromTheTopTwoThirdsAtWindowFive) {
  const fs::path dir = swing_sample();
  const SwingSequence sequence = read_swing_sequence(dir);
  SwingFrontEnd front_end(sequence.rig);
  const cv::Mat left = cv::imread((dir / "image_0" / "000000.png").string(), cv::IMREAD_GRAYSCALE);
  const cv::Mat right = cv::imread((dir / "image_1" / "000000.png").string(), cv::IMREAD_GRAYSCALE);
  const FrameFeatures features = front_end.detect(left, right);
  // Paper: ~600 W = 4 corners per 512x384 frame; most of them stereo-matched.
  EXPECT_GT(features.corners, 300);
  EXPECT_GT(features.size(), 200u);
  ASSERT_EQ(features.descriptors.rows, static_cast<int>(features.size()));
  int candidates = 0;
  for (std::size_t i = 0; i < features.size(); ++i) {
    if (!features.cluster_candidate[i]) continue;
    ++candidates;
    EXPECT_LT(features.pixels[i].y, 384.0F * 2.0F / 3.0F);
  }
  EXPECT_GT(candidates, 50);
  EXPECT_LT(candidates, static_cast<int>(features.size()));
  const FeatureCluster cluster =
      make_feature_cluster(7, 0, features, Eigen::Matrix3d::Identity(), FeatureClusterOptions{});
  EXPECT_EQ(cluster.id, 7);
  EXPECT_EQ(static_cast<int>(cluster.size()) + cluster.features_dropped, candidates);
  EXPECT_EQ(cluster.descriptors.rows, static_cast<int>(cluster.size()));
  // The frame against itself at the identity: nearly every feature matches itself.
  const ClusterMatches matches =
      match_feature_cluster(cluster, features, Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero(),
                            sequence.rig, FeatureClusterOptions{});
  EXPECT_EQ(matches.predicted_in_image, static_cast<int>(cluster.size()));
  EXPECT_GT(matches.matches.size(), 0.9 * static_cast<double>(cluster.size()));
  for (const ClusterPointMatch& m : matches.matches) {
    EXPECT_LT((m.camera_point - m.cluster_point).norm(), 1e-9);
  }
}

TEST(SwingFrontEnd, PercentThresholdSelectsEveryTopCornerAsCandidate) {
  const fs::path dir = swing_sample();
  const SwingSequence sequence = read_swing_sequence(dir);
  SwingFrontEndOptions options;
  options.corners = CornerSelection::kPercentThreshold;
  SwingFrontEnd front_end(sequence.rig, options);
  const cv::Mat left = cv::imread((dir / "image_0" / "000000.png").string(), cv::IMREAD_GRAYSCALE);
  const cv::Mat right = cv::imread((dir / "image_1" / "000000.png").string(), cv::IMREAD_GRAYSCALE);
  const FrameFeatures features = front_end.detect(left, right);
  const FrameFeatures locally_maximal = SwingFrontEnd(sequence.rig).detect(left, right);
  EXPECT_GT(features.size(), 50u);
  EXPECT_NE(features.corners, locally_maximal.corners);  // another selection, not W = 4
  // No W = 5 test with Percent Threshold: every feature in the top two-thirds is a candidate.
  for (std::size_t i = 0; i < features.size(); ++i) {
    EXPECT_EQ(features.cluster_candidate[i], features.pixels[i].y < 384.0F * 2.0F / 3.0F) << i;
  }
}

TEST(FeatureCluster, DropsFeaturesFailingVerificationMostOfTheTime) {
  FeatureCluster cluster;
  cluster.points.assign(3, Eigen::Vector3d::Ones());
  cluster.covariances.assign(3, Eigen::Matrix3d::Identity());
  cluster.descriptors = cv::Mat::ones(3, 128, CV_32F);
  cluster.attempts.assign(3, 0);
  cluster.failures.assign(3, 0);
  ClusterMatches matches;
  matches.cluster_index = {0, 1, 2};
  matches.matches.resize(3);
  ClusterPose pose;
  pose.valid = true;
  FeatureClusterOptions options;  // 4 attempts, > 50 % failures
  // Feature 1 fails 3 of 4, feature 2 fails 2 of 4 (not more than half): only 1 goes.
  const std::vector<std::vector<bool>> inliers = {
      {true, false, false}, {true, false, false}, {true, false, true}, {true, true, true}};
  int dropped = 0;
  for (const auto& in : inliers) {
    pose.inlier = in;
    dropped += manage_cluster_features(cluster, matches, pose, options);
  }
  EXPECT_EQ(dropped, 1);
  EXPECT_EQ(cluster.size(), 2u);
  EXPECT_EQ(cluster.features_dropped, 1);
  EXPECT_EQ(cluster.descriptors.rows, 2);
  // An invalid pose counts nothing.
  pose.valid = false;
  matches.cluster_index = {0, 1};
  EXPECT_EQ(manage_cluster_features(cluster, matches, pose, options), 0);
  EXPECT_EQ(cluster.attempts[0], 4);
}

}  // namespace
}  // namespace ekfslam::pipelines::swing
