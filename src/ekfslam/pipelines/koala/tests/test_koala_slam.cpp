#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "ekfslam/pipelines/koala/koala_evaluation.hpp"
#include "ekfslam/pipelines/koala/koala_sources.hpp"

namespace ekfslam::pipelines {
namespace {

namespace fs = std::filesystem;

KoalaResult run_sim(std::size_t steps, std::uint64_t seed = 1) {
  cv::setNumThreads(1);
  KoalaSimConfig config;
  config.seed = seed;
  config.max_steps = steps;
  KoalaSimSource source(config);
  return run_koala_slam(source, source.head(), KoalaSlamConfig{});
}

// The first 8 moves (0.8 m straight towards the first waypoint, 24 stereo pairs) of the
// default run on seed 1; the full run is `ekfslam koala --sim 1`.
TEST(KoalaSlam, ShortSimulatedRunMapsTheArenaWithinTwoCentimetres) {
  const KoalaResult result = run_sim(8);
  const KoalaEvaluation e = evaluate_koala(result);
  ASSERT_TRUE(e.has_truth);
  ASSERT_GE(e.landmarks_with_truth, 30U);
  EXPECT_EQ(e.landmarks_with_truth, e.landmarks);
  // Issue 6's bounds (the paper's Table 8.1 has 1-8 cm on three landmarks).
  EXPECT_LE(e.landmark_rmse, 0.02);
  EXPECT_LE(e.ate_rmse, 0.02);
  // Against the filter's own figures: the position error within 3 sigma of its RMS
  // (a 3-dof position error beyond that would mean an over-confident filter), and the
  // bulk of the landmarks (the median error) within one RMS sigma (the 3D error's median
  // is ~1.5 sigma per axis, i.e. ~0.9 of the RMS of the 3D sigma).
  EXPECT_LE(e.ate_rmse, 3.0 * e.position_sigma_rms);
  std::vector<double> errors;
  for (const KoalaLandmarkEstimate& l : result.landmarks)
    errors.push_back((l.mean - *l.truth).norm());
  std::nth_element(errors.begin(), errors.begin() + static_cast<long>(errors.size() / 2),
                   errors.end());
  EXPECT_LE(errors[errors.size() / 2], e.landmark_sigma_rms);
  // The front end: known landmarks are re-observed (tracked from their stored windows
  // across frames and pan positions), and a fair share of the new windows pass the
  // left -> right -> left cross-check (measured 35-45 % with the occlusion check).
  EXPECT_GT(e.reobserved, 4 * static_cast<long>(e.landmarks) / 2);
  EXPECT_EQ(e.gated_out, 0);
  EXPECT_GT(e.cross_check_share, 0.2);
  // Every step saw all three pan positions.
  ASSERT_EQ(result.steps.size(), 8U);
  EXPECT_EQ(result.poses.size(), 9U);
}

TEST(KoalaSequence, WrittenSequenceReadsBackToTheSameRun) {
  cv::setNumThreads(1);
  const fs::path folder = fs::temp_directory_path() / "ekfslam_koala_sequence_test";
  fs::remove_all(folder);
  KoalaSimConfig config;
  config.max_steps = 2;
  KoalaSimSource writer(config);
  write_koala_sequence(writer, folder);
  ASSERT_TRUE(fs::exists(folder / "calibration.json"));
  KoalaSequenceSource sequence(folder);
  ASSERT_EQ(sequence.step_count(), 2U);
  EXPECT_EQ(sequence.initial_pose(), writer.initial_pose());
  EXPECT_EQ(sequence.waypoints().size(), writer.waypoints().size());
  EXPECT_NEAR((*sequence.true_pose(1) - *writer.true_pose(1)).norm(), 0.0, 1e-12);
  const KoalaStepInput from_file = sequence.step(1);
  const KoalaStepInput from_sim = writer.step(1);
  EXPECT_NEAR((from_file.odometry_arc - from_sim.odometry_arc).norm(), 0.0, 1e-12);
  ASSERT_EQ(from_file.views.size(), 3U);
  EXPECT_EQ(cv::norm(from_file.views[2].right, from_sim.views[2].right, cv::NORM_INF), 0.0);
  EXPECT_EQ(from_file.views[1].angles.pan, from_sim.views[1].angles.pan);

  // The same images and odometry give the same estimate.
  KoalaSimSource direct(config);
  const KoalaResult a = run_koala_slam(direct, direct.head(), KoalaSlamConfig{});
  KoalaSequenceSource again(folder);
  const KoalaResult b = run_koala_slam(again, again.head(), KoalaSlamConfig{});
  ASSERT_EQ(a.landmarks.size(), b.landmarks.size());
  EXPECT_GT(a.landmarks.size(), 5U);
  EXPECT_NEAR((a.poses.back() - b.poses.back()).norm(), 0.0, 1e-9);
  EXPECT_NEAR((a.landmarks.back().mean - b.landmarks.back().mean).norm(), 0.0, 1e-9);

  // A malformed row names the file and the line.
  {
    std::ofstream views(folder / "views.csv", std::ios::app);
    views << "1,3,abc,0,0,0,x.png,y.png\n";
  }
  try {
    KoalaSequenceSource broken(folder);
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& error) {
    EXPECT_NE(std::string(error.what()).find("views.csv:8"), std::string::npos) << error.what();
  }
  fs::remove(folder / "odometry.csv");
  EXPECT_THROW(KoalaSequenceSource{folder}, std::runtime_error);
  fs::remove_all(folder);
}

}  // namespace
}  // namespace ekfslam::pipelines
