// The KOALA front end on real stereo (issue 6): EuRoC triangulation spread against
// the predicted covariance, KITTI city KLT survival and left-right cross-check
// beside cv::calcOpticalFlowPyrLK. Shortened runs of `ekfslam klt-eval`.

#include <gtest/gtest.h>

#include <filesystem>
#include <stdexcept>

#include "ekfslam/io/euroc.hpp"
#include "ekfslam/vision/evaluation/klt_stereo_real.hpp"
#include "ekfslam/vision/evaluation/stereo_datasets.hpp"

namespace ekfslam::vision {
namespace {

namespace fs = std::filesystem;

fs::path dataset(const std::string& name) {
  const fs::path path = shared_datasets_dir() / name;
  if (!fs::exists(path)) {
    throw std::runtime_error("missing data set " + path.string() +
                             " (set EKFSLAM_DATASETS to the datasets folder)");
  }
  return path;
}

TEST(KltStereoReal, EurocSpreadAgreesWithTheStereoNoiseModel) {
  EurocStereoSequence euroc = read_euroc_stereo(dataset("euroc_V1_01_easy_micro"));
  euroc.frames.resize(20);  // the full 40 in `ekfslam klt-eval`
  RealKltOptions options;
  options.min_frames = 15;
  const TriangulationSpreadFigures f = euroc_triangulation_spread(euroc, options);
  // 149 windows, 94 seen in >= 20 of 40 frames on the full run.
  EXPECT_GE(f.landmarks, 50);
  // The two unrectified rays meet within a fraction of a millimetre at ~2.3 m
  // (0.24 mm measured: ~0.05 px), so calibration and left-right KLT agree.
  EXPECT_LT(f.median_segment_mm, 1.0);
  EXPECT_GT(f.median_depth_m, 1.0);
  EXPECT_LT(f.median_depth_m, 5.0);
  // With 0.1 px per KLT position the model over-predicts the depth spread (2.3 mm
  // measured against 16 mm: repeated views of one static scene share most of their
  // disparity error) and is within a factor 3 across depth (0.59 mm against 0.34 mm,
  // which includes the Vicon pose error).
  EXPECT_LT(f.median_spread_depth_mm, f.median_predicted_depth_mm);
  EXPECT_LT(f.median_spread_lateral_mm, 3.0 * f.median_predicted_lateral_mm);
  EXPECT_GT(f.median_spread_lateral_mm, f.median_predicted_lateral_mm / 3.0);
}

TEST(KltStereoReal, KittiSurvivalAndCrossCheckBesideOpenCv) {
  const fs::path kitti = dataset("kitti_city_stereo");
  StereoSequence sequence = image_folder_sequence("kitti_city", kitti / "left", kitti / "right",
                                                  kitti_2011_09_26_rig(), 128);
  sequence.frame_count = 15;  // 50 in `ekfslam klt-eval`
  RealKltOptions options;
  options.klt.max_dissimilarity = 0.0;
  const std::vector<TrackerSurvivalFigures> unchecked = track_survival(sequence, options);
  ASSERT_EQ(unchecked.size(), 2u);
  const TrackerSurvivalFigures& ours = unchecked[0];
  const TrackerSurvivalFigures& opencv = unchecked[1];
  EXPECT_GT(ours.windows, 200);
  // Full run: 29.0 % vs 32.7 % alive after 10 steps, 77.8 % vs 80.6 % pass the
  // left-right round trip, 95.3 % vs 94.9 % of those on the epipolar line.
  EXPECT_GE(ours.survival_10, 0.8 * opencv.survival_10);
  EXPECT_GE(ours.cross_check_pass, 0.9 * opencv.cross_check_pass);
  EXPECT_GE(ours.epipolar_share, opencv.epipolar_share - 0.01);
  EXPECT_GT(ours.epipolar_share, 0.9);
  // The affine refinement runs away on ~15 % of these windows (depth edges, 0.54 m
  // baseline); the translation fallback keeps all but ~1 % of them.
  const auto diverged = ours.stereo_failures.find("diverged");
  const int diverged_count = diverged == ours.stereo_failures.end() ? 0 : diverged->second;
  EXPECT_LT(diverged_count, 0.03 * ours.stereo_windows);
  // The dissimilarity check drops tracks, not precision.
  const TrackerSurvivalFigures checked = track_survival(sequence, RealKltOptions{}).front();
  EXPECT_LT(checked.cross_check_pass, ours.cross_check_pass);
  EXPECT_GE(checked.epipolar_share, ours.epipolar_share - 0.005);
}

}  // namespace
}  // namespace ekfslam::vision
