// EKF-SLAM on a prefix of the real Victoria Park data (unknown association), against
// its GPS; and the compressed filter against the full EKF on the same input.
// The data set must be present: a missing one fails the tests, it never skips them.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <stdexcept>

#include "ekfslam/pipelines/victoria/victoria_evaluation.hpp"
#include "ekfslam/pipelines/victoria/victoria_slam.hpp"
#include "ekfslam/testing/test_support.hpp"

namespace ekfslam::pipelines {
namespace {

namespace fs = std::filesystem;

using ekfslam::testing::datasets_dir;

const VictoriaParkData& victoria() {
  static const VictoriaParkData data = [] {
    const fs::path dir = datasets_dir() / "victoria_park";
    if (!fs::is_regular_file(dir / "txt" / "aa3_dr.txt")) {
      throw std::runtime_error("Victoria Park not found at " + dir.string() +
                               " (expected victoria_park/txt/aa3_dr.txt inside the datasets "
                               "folder; set EKFSLAM_DATASETS to the datasets folder)");
    }
    return read_victoria_park(dir);
  }();
  return data;
}

// The first 1500 scans (the first 322 s of the 1549 s run, with the loops near the
// start driven several times): about a second per run in Release, decisive enough to
// tell a working filter from a lost one.
constexpr std::size_t kPrefixScans = 1500;

VictoriaSlamResult run_prefix(AssociationMethod association, VictoriaFilter filter,
                              std::size_t scans = kPrefixScans) {
  VictoriaSlamOptions options;
  options.association = association;
  options.filter = filter;
  options.max_scans = scans;
  return run_victoria_slam(victoria(), options);
}

TEST(VictoriaSlam, MissingDataSetFailsLoudly) {
  EXPECT_THROW(read_victoria_park("/nonexistent/victoria_park"), std::runtime_error);
}

TEST(VictoriaSlam, CompressedAndFullFiltersAgreeOnThePrefix) {
  // The compressed filter is the full EKF's equations reorganised: on the same input
  // every association decision must be the same and the estimates equal up to
  // rounding. 1e-6 m is far above rounding (the core tests see 1e-11 on 4000
  // simulated steps) and far below anything a different decision would produce
  // (tenths of a metre).
  const VictoriaSlamResult full = run_prefix(AssociationMethod::kJcbb, VictoriaFilter::kFull);
  const VictoriaSlamResult compressed =
      run_prefix(AssociationMethod::kJcbb, VictoriaFilter::kCompressed);
  ASSERT_EQ(full.scans, static_cast<long>(kPrefixScans));
  ASSERT_EQ(compressed.scans, full.scans);
  EXPECT_EQ(compressed.updates, full.updates);
  EXPECT_EQ(compressed.initialized, full.initialized);
  EXPECT_EQ(compressed.rejected, full.rejected);
  EXPECT_EQ(compressed.removed, full.removed);
  ASSERT_EQ(compressed.landmark_ids, full.landmark_ids);
  double worst_pose = 0.0, worst_landmark = 0.0, worst_cov = 0.0;
  for (std::size_t k = 0; k < full.poses.size(); ++k) {
    worst_pose = std::max(worst_pose, (compressed.poses[k] - full.poses[k]).head<2>().norm());
    worst_pose = std::max(worst_pose, std::abs(compressed.poses[k].z() - full.poses[k].z()));
  }
  for (std::size_t k = 0; k < full.landmark_means.size(); ++k) {
    worst_landmark =
        std::max(worst_landmark, (compressed.landmark_means[k] - full.landmark_means[k]).norm());
    worst_cov = std::max(
        worst_cov,
        (compressed.landmark_covariances[k] - full.landmark_covariances[k]).cwiseAbs().maxCoeff());
  }
  EXPECT_LT(worst_pose, 1e-6);
  EXPECT_LT(worst_landmark, 1e-6);
  EXPECT_LT(worst_cov, 1e-8);
  // And it did work compressed: global steps happened, far fewer than the updates.
  EXPECT_EQ(full.flushes, 0u);
  EXPECT_GT(compressed.flushes, 5u);
  EXPECT_LT(compressed.flushes * 20, static_cast<std::size_t>(compressed.updates));
  RecordProperty("worst_pose_difference_m", std::to_string(worst_pose));
  std::printf(
      "[ figures  ] %zu scans: worst pose difference %.3g, landmark %.3g m, cov %.3g; %zu "
      "flushes for %ld updates; time full %.2f s, compressed %.2f s\n",
      kPrefixScans, worst_pose, worst_landmark, worst_cov, compressed.flushes, compressed.updates,
      full.filter_seconds, compressed.filter_seconds);
}

void expect_prefix_accuracy(AssociationMethod association, const char* name) {
  const VictoriaSlamResult result = run_prefix(association, VictoriaFilter::kCompressed);
  const GpsEvaluation slam =
      evaluate_against_gps(result.gps_times, result.gps_positions, result.estimate_at_gps);
  const GpsEvaluation dead =
      evaluate_against_gps(result.gps_times, result.gps_positions, result.dead_reckoning_at_gps);
  const double updates_per_landmark =
      static_cast<double>(result.updates) / static_cast<double>(result.landmark_ids.size());
  std::printf(
      "[ figures  ] %s, %zu scans: GPS RMSE %.3f m over %zu fixes (%zu jumps out), dead "
      "reckoning %.3f m; %zu landmarks, %.1f updates per landmark, mean NIS %.2f\n",
      name, kPrefixScans, slam.kept.rmse, slam.kept.count, slam.jumps, dead.kept.rmse,
      result.landmark_ids.size(), updates_per_landmark,
      result.nis_sum / static_cast<double>(result.updates));
  // The GPS itself scatters by metres (fixes 0.2 s apart jump by up to 6 m in this
  // window): 2 m is the level of the GPS, not of the filter. Dead reckoning on the same
  // input drifts to ~10 m RMS here: SLAM must be several times better.
  EXPECT_LT(slam.kept.rmse, 2.0);
  EXPECT_LT(slam.kept.rmse, 0.25 * dead.kept.rmse);
  EXPECT_GT(slam.kept.count, 900u);
  // The map: on this prefix every setting tried in docs/victoria_park.md maps 113-147
  // landmarks (117-122 with the defaults); a filter that lost track duplicates trees,
  // one that rejects everything maps few. Each real tree is seen from many scans, so
  // the fused readings per landmark stay high (~50 measured; clutter that slipped into
  // the map and duplicates pull it down).
  EXPECT_GT(result.landmark_ids.size(), 80u);
  EXPECT_LT(result.landmark_ids.size(), 200u);
  EXPECT_GT(updates_per_landmark, 25.0);
  // The noise model is not over-confident: a consistent filter averages NIS 2.
  EXPECT_LT(result.nis_sum / static_cast<double>(result.updates), 2.5);
}

TEST(VictoriaSlam, JcbbPrefixMatchesGpsAndMapsTheTrees) {
  expect_prefix_accuracy(AssociationMethod::kJcbb, "jcbb");
}

TEST(VictoriaSlam, NearestNeighbourPrefixMatchesGpsAndMapsTheTrees) {
  expect_prefix_accuracy(AssociationMethod::kNearestNeighbour, "nn");
}

TEST(VictoriaGpsEvaluation, FlagsOnlyJumpsNoMotionExplains) {
  // Fixes 0.2 s apart along a line at 5 m/s, one spiking 141 m away (as at 1244.25 s in
  // the data) and one 3 m off the line (GPS noise, kept).
  std::vector<double> t;
  std::vector<Eigen::Vector2d> gps, estimate;
  for (int k = 0; k < 50; ++k) {
    t.push_back(0.2 * k);
    gps.emplace_back(1.0 * k, 0.0);
    estimate.emplace_back(0.0, -1.0 * k);  // the same path rotated by -90 degrees
  }
  gps[20] += Eigen::Vector2d(-141.0, 20.0);
  gps[30] += Eigen::Vector2d(0.0, 3.0);
  const std::vector<char> jump = flag_gps_jumps(t, gps);
  for (int k = 0; k < 50; ++k) EXPECT_EQ(jump[static_cast<std::size_t>(k)] != 0, k == 20) << k;
  // A long gap explains a long way: 100 m after 10 s of no fixes is no jump.
  std::vector<double> t_gap = {0.0, 0.2, 10.2, 10.4};
  std::vector<Eigen::Vector2d> gap = {{0, 0}, {1, 0}, {60, 0}, {61, 0}};
  for (const char j : flag_gps_jumps(t_gap, gap)) EXPECT_EQ(j, 0);

  const GpsEvaluation e = evaluate_against_gps(t, gps, estimate);
  EXPECT_EQ(e.jumps, 1u);
  EXPECT_EQ(e.kept.count, 49u);
  // Only the 3 m noise fix is off once aligned: RMSE about 3 / sqrt(49) = 0.43 m.
  EXPECT_NEAR(e.kept.rmse, 3.0 / std::sqrt(49.0), 0.05);
  EXPECT_GT(e.all.rmse, 10.0);  // the spike dominates when kept
  EXPECT_THROW(evaluate_against_gps({0.0}, {gps[0]}, {estimate[0]}), std::invalid_argument);
}

}  // namespace
}  // namespace ekfslam::pipelines
