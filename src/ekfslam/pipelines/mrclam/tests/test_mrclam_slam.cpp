// EKF-SLAM on UTIAS MRCLAM Dataset6, all five robots, known association, against the
// Vicon ground truth and the surveyed landmarks (GitHub issue 3).
//
// Every robot is run with the noise model fitted on the OTHER four robots (leave one
// out), so no figure is tuned on the evaluated robot's ground truth; one test proves
// the calibration never reads that robot.
//
// Targets (SE(2)-aligned ATE, evo's standard; the raw figure is checked loosely and
// printed): ATE <= 0.25 m per robot and <= 0.20 m averaged, landmark RMSE <= 0.15 m,
// all asserted as they stand. The raw landmark RMSE (0.05-1.4 m) is checked loosely:
// the map frame is the start pose plus the odometry up to the first sightings; robot 4
// sees nothing for its first 9 s and drifts 0.17 rad in heading by then, robot 5
// 0.10 rad. No estimator can recover that rotation from the data, so landmarks are
// judged after the trajectory's SE(2) alignment (the raw figures are printed).
// Robot 2 needs the provisional landmarks (on by default, see their test): it maps
// its first six landmarks in 9 s, then sees nothing for 48 s while its odometry
// heading drifts by 0.6 rad, and the second cluster is mapped from that pose.
//
// Measured (this commit): SE2-aligned ATE 0.134 0.243 0.107 0.247 0.166 m (mean 0.179),
// raw 0.18 0.49 0.12 0.60 0.51 m; landmarks (aligned) 0.148 0.145 0.112 0.144 0.137 m;
// localisation against the true map 0.10 0.15 0.10 0.20 0.08 m; dead reckoning
// (aligned) 2.1 2.1 3.1 1.3 1.2 m.

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <numeric>
#include <stdexcept>
#include <string>

#include "ekfslam/pipelines/mrclam/mrclam_slam.hpp"
#include "ekfslam/testing/test_support.hpp"

namespace ekfslam::pipelines {
namespace {

namespace fs = std::filesystem;

using ekfslam::testing::datasets_dir;

/// The real data set; throws (the test fails, never skips) when it is missing.
const MrclamDataset& dataset6() {
  static const MrclamDataset dataset = [] {
    const fs::path dir = datasets_dir() / "mrclam" / "MRCLAM_Dataset6";
    if (!fs::is_regular_file(dir / "Barcodes.dat")) {
      throw std::runtime_error("MRCLAM Dataset6 not found at " + dir.string() +
                               " (expected mrclam/MRCLAM_Dataset6/Barcodes.dat inside the datasets "
                               "folder; set EKFSLAM_DATASETS to the datasets folder)");
    }
    return read_mrclam_dataset(dir);
  }();
  return dataset;
}

struct RobotFigures {
  MrclamNoiseModel model;
  MrclamRunMetrics slam;
  MrclamRunMetrics localization;
  double dead_reckoning_raw = 0.0;
  double dead_reckoning_aligned = 0.0;
  long readings = 0, rejected = 0;
  long delayed_initializations = 0;
  // Known association: readings for which another landmark is nearer than the true one
  // on the run's own map and pose (MrclamSlamResult::separability_*).
  double other_landmark_nearer = 0.0;
  double unambiguous_share = 0.0, unambiguous_wrong = 0.0;  // abstaining at likelihood ratio 10
};

RobotFigures evaluate(int robot, const MrclamCalibrationOptions& calibration, MrclamSlamOptions options,
                      bool with_baselines) {
  const MrclamDataset& dataset = dataset6();
  RobotFigures figures;
  figures.model = calibrate_mrclam_noise(dataset, mrclam_other_robots(robot), calibration);
  options.noise = figures.model;
  const MrclamSlamResult result = run_mrclam_slam(dataset, robot, options);
  figures.slam = mrclam_metrics(result);
  figures.readings = result.readings;
  figures.rejected = result.rejected;
  figures.delayed_initializations = result.delayed_initializations;
  if (result.separability_readings > 0) {
    figures.other_landmark_nearer = static_cast<double>(result.separability_other_nearer) /
                                    static_cast<double>(result.separability_readings);
    figures.unambiguous_share = static_cast<double>(result.separability_unambiguous) /
                                static_cast<double>(result.separability_readings);
    figures.unambiguous_wrong = static_cast<double>(result.separability_unambiguous_wrong) /
                                static_cast<double>(std::max(result.separability_unambiguous, 1L));
  }
  if (with_baselines) {
    figures.localization = mrclam_metrics(run_mrclam_localization(dataset, robot, options));
    const auto dead_reckoning = mrclam_dead_reckoning(dataset, robot, result.truth_times);
    figures.dead_reckoning_raw = mrclam_ate_rmse(result, dead_reckoning);
    figures.dead_reckoning_aligned = mrclam_ate_rmse(result, dead_reckoning, true);
  }
  return figures;
}

/// The pipeline as shipped, every robot, computed once for the tests below.
const std::array<RobotFigures, kMrclamRobotCount>& shipped() {
  static const auto figures = [] {
    std::array<RobotFigures, kMrclamRobotCount> all;
    for (int robot = 1; robot <= kMrclamRobotCount; ++robot) {
      all[static_cast<std::size_t>(robot - 1)] = evaluate(robot, {}, {}, true);
      const RobotFigures& f = all[static_cast<std::size_t>(robot - 1)];
      std::printf(
          "robot %d: ATE raw %.3f aligned %.3f m | landmarks raw %.3f aligned %.3f m (%zu) | NEES in band %.2f "
          "(mean %.1f) | localisation (true map) raw %.3f aligned %.3f m, NEES in band %.2f | dead reckoning "
          "raw %.2f aligned %.2f m\n",
          robot, f.slam.ate_rmse, f.slam.ate_aligned_rmse, f.slam.landmark_rmse, f.slam.landmark_aligned_rmse,
          f.slam.landmarks, f.slam.nees_fraction_in_band, f.slam.nees_mean, f.localization.ate_rmse,
          f.localization.ate_aligned_rmse, f.localization.nees_fraction_in_band, f.dead_reckoning_raw,
          f.dead_reckoning_aligned);
    }
    return all;
  }();
  return figures;
}

// Bounds per robot (1..5): the targets.
constexpr std::array<double, 5> kAlignedAteBound = {0.25, 0.25, 0.25, 0.25, 0.25};
constexpr std::array<double, 5> kLandmarkBound = {0.15, 0.15, 0.15, 0.15, 0.15};

TEST(MrclamCalibration, LeaveOneOutNeverReadsTheEvaluatedRobot) {
  const MrclamDataset& dataset = dataset6();
  for (int robot = 1; robot <= kMrclamRobotCount; ++robot) {
    const std::vector<int> others = mrclam_other_robots(robot);
    ASSERT_EQ(others.size(), 4u);
    EXPECT_EQ(std::count(others.begin(), others.end(), robot), 0);
    // Wreck everything of the evaluated robot: the fit must not change by a bit.
    MrclamDataset wrecked = dataset;
    MrclamRobotData& data = wrecked.robots[static_cast<std::size_t>(robot - 1)];
    for (auto& pose : data.groundtruth) pose.pose += Eigen::Vector3d(5.0, -3.0, 1.0);
    for (auto& odometry : data.odometry) odometry.velocity *= 3.0;
    for (auto& measurement : data.measurements) measurement.range_bearing.x() *= 2.0;
    const MrclamNoiseModel a = calibrate_mrclam_noise(dataset, others);
    const MrclamNoiseModel b = calibrate_mrclam_noise(wrecked, others);
    EXPECT_EQ(a.range_bias0, b.range_bias0) << "robot " << robot;
    EXPECT_EQ(a.range_scale, b.range_scale);
    EXPECT_EQ(a.range_bearing_coeff, b.range_bearing_coeff);
    EXPECT_EQ(a.range_sigma0, b.range_sigma0);
    EXPECT_EQ(a.range_sigma_slope, b.range_sigma_slope);
    EXPECT_EQ(a.bearing_bias0, b.bearing_bias0);
    EXPECT_EQ(a.bearing_bias2, b.bearing_bias2);
    EXPECT_EQ(a.bearing_sigma, b.bearing_sigma);
    EXPECT_EQ(a.range_error_correlation, b.range_error_correlation);
    EXPECT_EQ(a.odometry_latency, b.odometry_latency);
    EXPECT_EQ(a.speed_scale, b.speed_scale);
    EXPECT_EQ(a.turn_rate_scale, b.turn_rate_scale);
    EXPECT_EQ(a.speed_noise_per_v2, b.speed_noise_per_v2);
    EXPECT_EQ(a.turn_noise_floor, b.turn_noise_floor);
    EXPECT_EQ(a.turn_noise_per_w2, b.turn_noise_per_w2);
    // ...and it does read the robots it is given.
    const MrclamNoiseModel c = calibrate_mrclam_noise(wrecked, mrclam_other_robots(robot % 5 + 1));
    EXPECT_NE(a.range_scale, c.range_scale) << "robot " << robot;
  }
}

TEST(MrclamCalibration, FittedModelIsPhysical) {
  for (int robot = 1; robot <= kMrclamRobotCount; ++robot) {
    const MrclamNoiseModel& m = shipped()[static_cast<std::size_t>(robot - 1)].model;
    SCOPED_TRACE("calibrated without robot " + std::to_string(robot));
    // The logged odometry leads the Vicon motion by ~0.2 s and reads ~6 % high.
    EXPECT_GE(m.odometry_latency, 0.1);
    EXPECT_LE(m.odometry_latency, 0.3);
    EXPECT_GT(m.speed_scale, 0.88);
    EXPECT_LT(m.speed_scale, 0.98);
    EXPECT_GT(m.turn_rate_scale, 0.88);
    EXPECT_LT(m.turn_rate_scale, 0.98);
    // Range reads ~+3 % on axis and ~-10 % at the image edge: relative error
    // c1 + c2 b^2 with c2 ~ -0.45.
    EXPECT_GT(m.range_scale, 0.0);
    EXPECT_LT(m.range_bearing_coeff, -0.25);
    EXPECT_GT(m.range_bearing_coeff, -0.7);
    EXPECT_LT(m.bearing_sigma, 0.012);
    // Successive readings of a landmark share most of their error.
    EXPECT_GT(m.range_error_correlation, 0.6);
    EXPECT_GT(m.bearing_error_correlation, 0.3);
    // The alpha model: heading noise grows with turning, little when still.
    EXPECT_GT(m.turn_noise_per_w2, 0.0);
    EXPECT_LT(m.odometry_noise_density(Eigen::Vector2d::Zero()).y(),
              0.2 * m.odometry_noise_density(Eigen::Vector2d(0.1, 0.5)).y());
  }
}

TEST(MrclamSlam, KnownAssociationMeetsTheTargetsOnEveryRobot) {
  double mean_aligned = 0.0, mean_in_band = 0.0;
  for (int robot = 1; robot <= kMrclamRobotCount; ++robot) {
    const auto k = static_cast<std::size_t>(robot - 1);
    const RobotFigures& f = shipped()[k];
    SCOPED_TRACE("robot " + std::to_string(robot));
    EXPECT_EQ(f.slam.landmarks, 15u);
    EXPECT_LE(f.slam.ate_aligned_rmse, kAlignedAteBound[k]);
    EXPECT_LE(f.slam.landmark_aligned_rmse, kLandmarkBound[k]);
    // Raw: the filter starts at the Vicon pose; what it cannot see (the heading
    // drift before the first sightings, see the header) stays in this figure.
    EXPECT_LE(f.slam.ate_rmse, 0.9);
    EXPECT_LE(f.slam.landmark_rmse, 1.5);
    EXPECT_LT(static_cast<double>(f.rejected), 0.01 * static_cast<double>(f.readings));
    // Consistency: every robot spends some time in the band; see the mean below.
    EXPECT_GT(f.slam.nees_fraction_in_band, 0.05);
    mean_aligned += f.slam.ate_aligned_rmse / kMrclamRobotCount;
    mean_in_band += f.slam.nees_fraction_in_band / kMrclamRobotCount;
  }
  EXPECT_LE(mean_aligned, 0.20);
  EXPECT_GT(mean_in_band, 0.5);
}

// Provisional landmarks (MrclamSlamOptions::replace_provisional_landmarks, on by
// default): landmarks first seen while the heading relative to the mapped landmarks is
// uncertain beyond 0.05 rad are placed again from their latest readings (carried by the
// odometry since) when the next loop closure turns the heading by more than 0.2 rad.
// Measured (this commit), robot 2 without / with them: aligned ATE 0.257 -> 0.243 m,
// landmarks 0.165 -> 0.145 m (8 re-placed): only with them is robot 2 within the
// targets. Robots 1 and 5 have no such closure; robots 3 and 4 re-place 7 each and
// lose a little (ATE 0.098 -> 0.107 and 0.232 -> 0.247 m) but stay within the targets
// (asserted above). Robot 2 must gain at least 0.01 m on both figures.
TEST(MrclamSlam, ProvisionalLandmarksBringRobot2WithinTheTargets) {
  const RobotFigures& with = shipped()[1];
  EXPECT_GT(with.delayed_initializations, 0);
  EXPECT_EQ(shipped()[0].delayed_initializations, 0);  // no closure beyond 0.2 rad
  MrclamSlamOptions options;
  options.replace_provisional_landmarks = false;
  options.delayed_initialization_heading_sigma = 0.0;
  const RobotFigures without = evaluate(2, {}, options, false);
  std::printf("robot 2 without provisional landmarks: ATE aligned %.3f raw %.3f m, landmarks aligned %.3f m\n",
              without.slam.ate_aligned_rmse, without.slam.ate_rmse, without.slam.landmark_aligned_rmse);
  EXPECT_EQ(without.delayed_initializations, 0);
  EXPECT_GT(without.slam.ate_aligned_rmse, 0.25);  // what the option repairs
  EXPECT_LT(with.slam.ate_aligned_rmse, without.slam.ate_aligned_rmse - 0.01);
  EXPECT_LT(with.slam.landmark_aligned_rmse, without.slam.landmark_aligned_rmse - 0.01);
}

TEST(MrclamSlam, LocalisationWithTheTrueMapIsTheYardstick) {
  for (int robot = 1; robot <= kMrclamRobotCount; ++robot) {
    const RobotFigures& f = shipped()[static_cast<std::size_t>(robot - 1)];
    SCOPED_TRACE("robot " + std::to_string(robot));
    // Localisation is limited by the same blind stretches (robot 4 sees nothing for
    // 78 s at 248-326 s), so it is not much better than SLAM on any robot...
    EXPECT_LE(f.localization.ate_aligned_rmse, 0.22);
    EXPECT_LE(f.localization.ate_rmse, 0.25);
    EXPECT_GT(f.localization.nees_fraction_in_band, 0.35);
    // ...and SLAM stays within a small factor of it.
    EXPECT_LE(f.slam.ate_aligned_rmse, 2.5 * f.localization.ate_aligned_rmse);
  }
}

TEST(MrclamSlam, DeadReckoningIsAtLeastFiveTimesWorse) {
  for (int robot = 1; robot <= kMrclamRobotCount; ++robot) {
    const RobotFigures& f = shipped()[static_cast<std::size_t>(robot - 1)];
    SCOPED_TRACE("robot " + std::to_string(robot));
    EXPECT_GE(f.dead_reckoning_aligned, 5.0 * f.slam.ate_aligned_rmse);
    // Raw, robots 2, 4 and 5 keep their unrecoverable start-up drift: >= 3x.
    EXPECT_GE(f.dead_reckoning_raw, 3.0 * f.slam.ate_rmse);
  }
}

TEST(MrclamSlam, ModellingBeatsThePreviousModel) {
  // The previous pipeline's model: range bias linear in range only, no bearing bias,
  // no odometry latency or scale, constant odometry noise, white camera errors, plain
  // EKF updates, no provisional landmarks.
  MrclamCalibrationOptions old_calibration;
  old_calibration.fit_range_bearing_coeff = false;
  old_calibration.fit_bearing_bias = false;
  old_calibration.fit_latency = false;
  old_calibration.fit_odometry_scale = false;
  old_calibration.motion_dependent_odometry_noise = false;
  MrclamSlamOptions old_options;
  old_options.correlation_window = 0.0;
  old_options.iterations = 1;
  old_options.robust_probability = 1.0;
  old_options.delayed_initialization_heading_sigma = 0.0;
  old_options.replace_provisional_landmarks = false;
  double old_mean = 0.0, new_mean = 0.0;
  for (int robot = 1; robot <= kMrclamRobotCount; ++robot) {
    old_mean += evaluate(robot, old_calibration, old_options, false).slam.ate_aligned_rmse / kMrclamRobotCount;
    new_mean += shipped()[static_cast<std::size_t>(robot - 1)].slam.ate_aligned_rmse / kMrclamRobotCount;
  }
  std::printf("mean SE2-aligned ATE: previous model %.3f m, shipped %.3f m\n", old_mean, new_mean);
  EXPECT_LT(new_mean, 0.75 * old_mean);
}

// Unknown association (issue 3 target: <= 1 % wrong associations against the barcodes,
// ATE within 20 % of the known run). Dataset6's landmarks stand in clusters of two or
// three 0.15-0.2 m apart, about one range sigma at 4 m: even on the known run's own map
// and pose another landmark is nearer (Mahalanobis) than the true one for 2.0-4.1 % of
// the readings (asserted first). A test that abstains when the runner-up is within a
// likelihood ratio of 10 pairs 72-88 % of them with 0.23-0.66 % wrong on that map, so
// the known run's map would be good enough for 1 %; without the barcodes the map is
// built from the pairings, and errors compound once it holds wrong ones.
// docs/mrclam_slam.md has all five robots (`ekfslam mrclam --table`).
TEST(MrclamSlam, LandmarkClustersAreBelowTheSensorsResolution) {
  for (int robot = 1; robot <= kMrclamRobotCount; ++robot) {
    const RobotFigures& f = shipped()[static_cast<std::size_t>(robot - 1)];
    SCOPED_TRACE("robot " + std::to_string(robot));
    EXPECT_GT(f.other_landmark_nearer, 0.01);
    EXPECT_LT(f.other_landmark_nearer, 0.06);
    EXPECT_GT(f.unambiguous_share, 0.65);
    EXPECT_LT(f.unambiguous_wrong, 0.01);
    std::printf("robot %d: another landmark nearer %.2f %%; abstaining at ratio 10 pairs %.1f %% with %.2f %% wrong\n",
                robot, 100.0 * f.other_landmark_nearer, 100.0 * f.unambiguous_share, 100.0 * f.unambiguous_wrong);
  }
}

// One unknown-association run of a robot, with the figures the tests assert: the
// wrong-association fraction and the aligned ATE against the known run's.
struct UnknownRun {
  MrclamSlamResult result;
  MrclamRunMetrics metrics;
  double wrong = 0.0;
  double ratio = 0.0;
};

UnknownRun run_unknown(int robot, const RobotFigures& known, MrclamSlamOptions options) {
  options.noise = known.model;
  UnknownRun run;
  run.result = run_mrclam_slam(dataset6(), robot, options);
  run.metrics = mrclam_metrics(run.result);
  run.wrong = static_cast<double>(run.result.wrong_associations) /
              static_cast<double>(std::max(run.result.associated_readings, 1L));
  run.ratio = run.metrics.ate_aligned_rmse / known.slam.ate_aligned_rmse;
  return run;
}

// The shipped unknown association: a beam of 50 hypotheses (MrclamSlamOptions::
// hypotheses) scored by the joint likelihood, merged at 0.01, then the association
// refinement over the whole log (stop 15). Measured on robot 5: the beam (online_*)
// 3.84 % wrong, JCBB and NN alike; refined 0.91 % wrong with 11.3 % of the readings held
// (before the ambiguity sweep 1.85 % and 4.2 %; with stop 16's sweep over whole tracks
// 1.24 % and 8.5 %; the sweep over segments, stop 17, holds 298), aligned ATE 0.146 m
// (ratio 0.88 to known), one duplicate. The one-reading scoring of stop 12 got
// 4.4 % / 4.6 %, the single filter 12.2 % and 22.9 % (below). The bounds are the issue's
// 1 % and 20 %, and at most 13 % held (docs/mrclam_slam.md). The barcode-following
// hypothesis, scored alike, is dearer than the beam's best (+42): on this robot the
// likelihood itself prefers a slightly wrong map, so a wider beam cannot reach it.
// Release only (label heavy: ~12 min under the sanitizers); SmallBeamOnRobot5 runs the
// same path there.
TEST(MrclamMultiHypothesis, UnknownAssociationOnRobot5) {
  constexpr int kRobot = 5;
  const RobotFigures& known = shipped()[kRobot - 1];
  for (const MrclamAssociation method : {MrclamAssociation::kJcbb, MrclamAssociation::kNearestNeighbour}) {
    SCOPED_TRACE(to_string(method));
    MrclamSlamOptions options;
    options.association = method;
    options.score_barcode_hypothesis = method == MrclamAssociation::kJcbb;
    const auto [result, metrics, wrong, ratio] = run_unknown(kRobot, known, options);
    ASSERT_GT(result.associated_readings, 3600);  // of 4224 readings of mapped landmarks (known run); 11.3 % held
    std::printf("robot %d %s, %d hypotheses: %.2f %% wrong of %ld, aligned ATE %.3f m (known %.3f, ratio %.2f), "
                "%zu landmarks, %ld duplicates, cost best %.1f barcodes %.1f\n",
                kRobot, to_string(method).c_str(), options.hypotheses, 100.0 * wrong, result.associated_readings,
                metrics.ate_aligned_rmse, known.slam.ate_aligned_rmse, ratio, result.landmarks.size(),
                result.duplicate_landmarks, result.best_hypothesis_cost, result.barcode_hypothesis_cost);
    const double online_wrong = static_cast<double>(result.online_wrong_associations) /
                                static_cast<double>(std::max(result.online_associated_readings, 1L));
    const double held = static_cast<double>(result.withheld_readings) / static_cast<double>(result.readings);
    std::printf("  beam %.2f %% wrong; refined %.2f %% with %.1f %% held, %d rounds, %ld of %ld flips kept\n",
                100.0 * online_wrong, 100.0 * wrong, 100.0 * held, result.refinement_rounds,
                result.refinement_flips_kept, result.refinement_flips_tried);
    EXPECT_LE(online_wrong, 0.05);
    EXPECT_LE(wrong, 0.01);
    EXPECT_LT(wrong, online_wrong - 0.02);
    EXPECT_LT(held, 0.13);
    EXPECT_GT(result.refinement_ambiguous_held, 0);
    EXPECT_LE(ratio, 1.2);
    EXPECT_GE(static_cast<long>(result.landmarks.size()) - result.duplicate_landmarks, 14);
    EXPECT_LE(result.duplicate_landmarks, 2);
    if (method == MrclamAssociation::kJcbb) {
      EXPECT_GT(result.barcode_hypothesis_cost, result.best_hypothesis_cost);
    }
  }
}

// The shipped scoring against the one-reading scoring of stop 12, and merging with the
// correlated-error likelihood (off by default) on top of the latter, JCBB on robot 1,
// where the one-reading beam loses the right hypothesis. Measured:
//   one-reading sum, no merging (stop 12):  9.63 % wrong, 3 duplicates, barcodes - best -361.5
//   + merging 0.02 and correlated errors:   3.03 %, 0 duplicates, -38.3
//   shipped (joint, merging 0.01, cost 50): 3.55 %, 0 duplicates, -163.8, ATE ratio 1.10
// Bounds: those figures with a margin. The association log must account for every
// counted association.
TEST(MrclamMultiHypothesis, JointLikelihoodAndMergingOnRobot1) {
  constexpr int kRobot = 1;
  const RobotFigures& known = shipped()[kRobot - 1];
  MrclamSlamOptions options;
  options.association = MrclamAssociation::kJcbb;
  options.score_barcode_hypothesis = true;
  options.refinement_rounds = 0;  // the beam's own figures
  const UnknownRun shipped_beam = run_unknown(kRobot, known, options);
  options.hypothesis_joint_likelihood = false;
  options.hypothesis_merge_distance = 0.0;
  options.new_landmark_cost = 30.0;
  const UnknownRun one_reading = run_unknown(kRobot, known, options);
  options.hypothesis_merge_distance = 0.02;
  options.hypothesis_correlated_likelihood = true;
  const UnknownRun merged = run_unknown(kRobot, known, options);
  for (const UnknownRun* run : {&shipped_beam, &one_reading, &merged}) {
    const MrclamSlamResult& r = run->result;
    std::printf("robot %d jcbb%s: %.2f %% wrong, ratio %.2f, %ld duplicates, barcodes - best %.1f\n", kRobot,
                run == &merged ? " one-reading, merged, correlated" : run == &one_reading ? " one-reading" : " shipped",
                100.0 * run->wrong, run->ratio, r.duplicate_landmarks,
                r.barcode_hypothesis_cost - r.best_hypothesis_cost);
    long associations = 0, wrong = 0;
    for (const MrclamAssociationRecord& record : r.association_log) {
      associations += record.started_landmark ? 0 : 1;
      wrong += record.wrong ? 1 : 0;
    }
    EXPECT_EQ(associations, r.associated_readings);
    EXPECT_EQ(wrong, r.wrong_associations);
    EXPECT_EQ(static_cast<long>(r.association_log.size()), r.readings);
  }
  EXPECT_LT(one_reading.result.barcode_hypothesis_cost - one_reading.result.best_hypothesis_cost, -200.0);
  EXPECT_GT(merged.result.barcode_hypothesis_cost - merged.result.best_hypothesis_cost, -120.0);
  EXPECT_LE(merged.wrong, 0.05);
  EXPECT_LT(merged.wrong, one_reading.wrong - 0.03);
  EXPECT_LE(merged.result.duplicate_landmarks, 1);
  EXPECT_LE(merged.ratio, 1.2);
  EXPECT_LE(shipped_beam.wrong, 0.05);
  EXPECT_LT(shipped_beam.wrong, one_reading.wrong - 0.03);
  EXPECT_LE(shipped_beam.result.duplicate_landmarks, 1);
  EXPECT_LE(shipped_beam.ratio, 1.2);
}

// The association refinement (stop 15, on by default, with the ambiguity sweep of stops
// 16 and 17) on robots 3 and 4, JCBB. Measured: robot 3, the beam's 0.85 % wrong becomes
// 0.33 % with 3.5 % of the readings held (0.54 % and 1.0 % without the sweep), aligned
// ATE ratio 1.05; robot 4, 3.14 % becomes 0.52 % with 4.5 % held (2.25 % and 0.2 %),
// ratio 0.94. The bound is the 1 % (docs/mrclam_slam.md has all five robots), held
// readings must stay few (6 %: the refinement may not buy its figure by abstaining),
// and the log must mark every held reading and count the rest.
TEST(MrclamMultiHypothesis, RefinementMeetsTheTargetOnRobots3And4) {
  for (const int kRobot : {3, 4}) {
    SCOPED_TRACE(kRobot);
    const RobotFigures known = evaluate(kRobot, {}, {}, false);
    MrclamSlamOptions options;
    options.association = MrclamAssociation::kJcbb;
    const auto [result, metrics, wrong, ratio] = run_unknown(kRobot, known, options);
    const double online_wrong = static_cast<double>(result.online_wrong_associations) /
                                static_cast<double>(std::max(result.online_associated_readings, 1L));
    const double held = static_cast<double>(result.withheld_readings) / static_cast<double>(result.readings);
    std::printf("robot %d jcbb: beam %.2f %% wrong, refined %.2f %% of %ld with %.1f %% held (%ld by the ambiguity "
                "sweep), ratio %.2f, %zu landmarks\n",
                kRobot, 100.0 * online_wrong, 100.0 * wrong, result.associated_readings, 100.0 * held,
                result.refinement_ambiguous_held, ratio, result.landmarks.size());
    EXPECT_LE(wrong, 0.01);
    EXPECT_LT(wrong, online_wrong);
    EXPECT_LT(held, 0.06);
    EXPECT_LE(ratio, 1.2);
    EXPECT_EQ(result.duplicate_landmarks, 0);
    EXPECT_GT(result.refinement_rounds, 1);
    long held_records = 0, associations = 0, wrong_records = 0;
    for (const MrclamAssociationRecord& record : result.association_log) {
      held_records += record.withheld ? 1 : 0;
      associations += record.withheld || record.started_landmark ? 0 : 1;
      wrong_records += record.wrong ? 1 : 0;
    }
    EXPECT_EQ(held_records, result.withheld_readings);
    EXPECT_EQ(associations, result.associated_readings);
    EXPECT_EQ(wrong_records, result.wrong_associations);
    EXPECT_EQ(static_cast<long>(result.association_log.size()), result.readings);
  }
}

// Abstention (off by default): a reading that another proposal pairs with another mapped
// landmark within a likelihood ratio of 10 is held back. Measured on robot 5 (JCBB):
// 24 % of the readings held, 1.15 % of the associations wrong (shipped 3.84 %), aligned
// ATE ratio 0.89. Bounds: those with a margin; the log marks every held reading, and
// none of them counts as an association. Bad ratios are refused.
TEST(MrclamMultiHypothesis, AbstentionHoldsBackAmbiguousReadingsOnRobot5) {
  constexpr int kRobot = 5;
  const RobotFigures& known = shipped()[kRobot - 1];
  MrclamSlamOptions options;
  options.association = MrclamAssociation::kJcbb;
  options.hypothesis_abstain_ratio = 10.0;
  options.refinement_rounds = 0;  // the beam's own abstention
  const auto [result, metrics, wrong, ratio] = run_unknown(kRobot, known, options);
  long held = 0, associations = 0, wrong_records = 0;
  for (const MrclamAssociationRecord& record : result.association_log) {
    held += record.withheld ? 1 : 0;
    associations += record.withheld || record.started_landmark ? 0 : 1;
    wrong_records += record.wrong ? 1 : 0;
    if (record.withheld) {
      EXPECT_FALSE(record.wrong);
    }
  }
  const double held_share = static_cast<double>(held) / static_cast<double>(result.readings);
  std::printf("robot %d jcbb, abstention at 10: %.1f %% held, %.2f %% wrong of %ld, aligned ATE ratio %.2f\n", kRobot,
              100.0 * held_share, 100.0 * wrong, result.associated_readings, ratio);
  EXPECT_EQ(held, result.withheld_readings);
  EXPECT_EQ(associations, result.associated_readings);
  EXPECT_EQ(wrong_records, result.wrong_associations);
  EXPECT_GT(held_share, 0.1);
  EXPECT_LT(held_share, 0.35);
  EXPECT_LE(wrong, 0.02);
  EXPECT_LE(ratio, 1.2);
  for (const double bad : {-1.0, 0.5, 1.0}) {
    options.hypothesis_abstain_ratio = bad;
    EXPECT_THROW(run_mrclam_slam(dataset6(), kRobot, options), std::invalid_argument);
  }
}

// The sanitizer pass's version (label sanitizer_subset): four hypotheses, JCBB, robot
// 5 only, refined, and abstaining without the refinement. Measured: the beam 4.50 %
// wrong (stop 12's one-reading scoring: 5.1 %), refined (EM only) 3.21 %, aligned ATE
// ratio 0.93.
TEST(MrclamMultiHypothesis, SmallBeamOnRobot5) {
  constexpr int kRobot = 5;
  const RobotFigures known = evaluate(kRobot, {}, {}, false);
  MrclamSlamOptions options;
  options.association = MrclamAssociation::kJcbb;
  options.hypotheses = 4;
  // EM only: the flips' thousands of window solves take minutes under the sanitizers;
  // MrclamRefinement.* runs the flip path there on the simulated pairs.
  options.refinement_flip_sweeps = 0;
  options.refinement_ambiguity_ratio = 0.0;  // a sweep of the same window solves
  const auto [result, metrics, wrong, ratio] = run_unknown(kRobot, known, options);
  ASSERT_GT(result.associated_readings, 4000);
  const double online_wrong = static_cast<double>(result.online_wrong_associations) /
                              static_cast<double>(std::max(result.online_associated_readings, 1L));
  std::printf("robot %d jcbb, 4 hypotheses: beam %.2f %% wrong, refined %.2f %%, aligned ATE ratio %.2f\n", kRobot,
              100.0 * online_wrong, 100.0 * wrong, ratio);
  EXPECT_LE(online_wrong, 0.07);
  EXPECT_LT(wrong, online_wrong);
  EXPECT_LE(ratio, 1.2);
  // The abstention path too (measured: 23.9 % held, 1.43 % wrong, ratio 0.88).
  options.hypothesis_abstain_ratio = 10.0;
  options.refinement_rounds = 0;
  const UnknownRun abstaining = run_unknown(kRobot, known, options);
  long held = 0;
  for (const MrclamAssociationRecord& record : abstaining.result.association_log) held += record.withheld ? 1 : 0;
  const double held_share = static_cast<double>(held) / static_cast<double>(abstaining.result.readings);
  std::printf("robot %d jcbb, 4 hypotheses, abstention at 10: %.1f %% held, %.2f %% wrong, ratio %.2f\n", kRobot,
              100.0 * held_share, 100.0 * abstaining.wrong, abstaining.ratio);
  EXPECT_EQ(held, abstaining.result.withheld_readings);
  EXPECT_GT(held_share, 0.1);
  EXPECT_LT(held_share, 0.35);
  EXPECT_LE(abstaining.wrong, 0.025);
  EXPECT_LE(abstaining.ratio, 1.2);
}

// The single filter (hypotheses = 1, RangeBearingSlam::observe_unknown). Measured on
// robot 5: JCBB 12.2 % wrong, aligned ATE 0.165 m against 0.166 m known (ratio 0.99,
// raw 0.68); NN 22.9 %, ratio 1.16. The bounds are those figures plus a margin.
TEST(MrclamSlam, SingleFilterUnknownAssociationOnRobot5) {
  constexpr int kRobot = 5;
  const RobotFigures& known = shipped()[kRobot - 1];
  struct Case {
    MrclamAssociation association;
    double max_wrong_fraction;
    double max_aligned_ate_ratio;
  };
  for (const Case& c : {Case{MrclamAssociation::kJcbb, 0.15, 1.2}, Case{MrclamAssociation::kNearestNeighbour, 0.27, 1.35}}) {
    SCOPED_TRACE(to_string(c.association));
    MrclamSlamOptions options;
    options.association = c.association;
    options.hypotheses = 1;
    const auto [result, metrics, wrong, ratio] = run_unknown(kRobot, known, options);
    ASSERT_GT(result.associated_readings, 3500);  // of 4224 readings of mapped landmarks (known run)
    std::printf("robot %d %s: %.2f %% wrong of %ld, aligned ATE %.3f m (known %.3f, ratio %.2f), raw %.3f m (known %.3f), "
                "%zu landmarks, %ld duplicates\n",
                kRobot, to_string(c.association).c_str(), 100.0 * wrong, result.associated_readings,
                metrics.ate_aligned_rmse, known.slam.ate_aligned_rmse, ratio, metrics.ate_rmse, known.slam.ate_rmse,
                result.landmarks.size(), result.duplicate_landmarks);
    EXPECT_LE(wrong, c.max_wrong_fraction);
    EXPECT_LE(ratio, c.max_aligned_ate_ratio);
    // Most barcodes have a landmark (15 in the survey), few two.
    EXPECT_GE(static_cast<long>(result.landmarks.size()) - result.duplicate_landmarks, 12);
    EXPECT_LE(result.duplicate_landmarks, 5);
    // Where the wrong pairings come from (labels as they stood at the reading; measured
    // nn 536 / 423, jcbb 242 / 283): both kinds are common, i.e. about half are pairings
    // between two mapped landmarks and half are an unmapped neighbour's readings
    // absorbed by a mapped landmark.
    const double between_mapped =
        static_cast<double>(result.running_wrong_barcode_mapped) /
        static_cast<double>(result.running_wrong_barcode_mapped + result.running_wrong_barcode_unmapped);
    EXPECT_GT(between_mapped, 0.3);
    EXPECT_LT(between_mapped, 0.7);
    // The one-reading test overstates the spread of a right pairing's innovation (camera
    // errors correlated with the landmark's recent readings): median NIS 0.10 for both
    // methods against chi-square(2)'s 1.39; the wrong pairings' median is 0.23 (nn) and
    // 0.35 (jcbb), larger but well inside any gate.
    EXPECT_LT(result.median_nis_running_right, 0.3);
    EXPECT_GT(result.median_nis_running_wrong, 2.0 * result.median_nis_running_right);
    EXPECT_LT(result.median_nis_running_wrong, 1.0);
  }
}

// Diagnostic: unknown association (JCBB) starting from the surveyed map (1 cm sigma).
// Measured on robot 5: 5.7 % wrong, aligned ATE 0.078 m, against 12.2 % and 0.165 m
// from an empty map. The true map halves the wrong pairings but stays far above 1 %:
// against a rigid map the pose carries its whole localisation error (0.08-0.53 m
// aligned over the five robots, `ekfslam mrclam --seed-surveyed-map`), comparable to the
// 0.15-0.2 m cluster spacing, while on its own map a SLAM pose errs mostly together with
// the landmarks (the abstaining test above: < 1 % on the known run's map).
TEST(MrclamSlam, SurveyedMapSeedLeavesThePoseErrorAgainstARigidMap) {
  constexpr int kRobot = 5;
  MrclamSlamOptions options;
  options.noise = shipped()[kRobot - 1].model;
  options.association = MrclamAssociation::kJcbb;
  options.hypotheses = 1;  // the single filter's option
  options.seed_surveyed_map = true;
  const MrclamSlamResult result = run_mrclam_slam(dataset6(), kRobot, options);
  const MrclamRunMetrics metrics = mrclam_metrics(result);
  ASSERT_GT(result.associated_readings, 4000);
  const double wrong = static_cast<double>(result.wrong_associations) / static_cast<double>(result.associated_readings);
  std::printf("robot %d jcbb from the surveyed map: %.2f %% wrong of %ld, aligned ATE %.3f m, %ld duplicates\n", kRobot,
              100.0 * wrong, result.associated_readings, metrics.ate_aligned_rmse, result.duplicate_landmarks);
  EXPECT_LT(wrong, 0.08);
  EXPECT_GT(wrong, 0.02);
  EXPECT_LT(metrics.ate_aligned_rmse, 0.10);
}

// A tight fusion gate (chi-square 0.4, NIS 1.02) keeps most wrong pairings out
// (robot 5 jcbb: 8.2 % wrong instead of 12.2 %, 83 % of the readings fused) but the
// truncated innovations let the pose drift and readings of a drifted landmark found
// duplicates (27 landmarks, 13 duplicates; aligned ATE ratio 1.92). The trade-off holds
// on all five robots (docs/mrclam_slam.md), so the gate is off by default.
TEST(MrclamSlam, TightFusionGateTradesWrongPairingsForDrift) {
  constexpr int kRobot = 5;
  const RobotFigures& known = shipped()[kRobot - 1];
  MrclamSlamOptions options;
  options.noise = known.model;
  options.association = MrclamAssociation::kJcbb;
  options.hypotheses = 1;  // the single filter's option
  options.fusion_gate_probability = 0.4;
  const MrclamSlamResult result = run_mrclam_slam(dataset6(), kRobot, options);
  const MrclamRunMetrics metrics = mrclam_metrics(result);
  const double wrong = static_cast<double>(result.wrong_associations) / static_cast<double>(result.associated_readings);
  const double fused = static_cast<double>(result.associated_readings) / static_cast<double>(result.readings);
  const double ratio = metrics.ate_aligned_rmse / known.slam.ate_aligned_rmse;
  std::printf("robot %d jcbb, fusion gate 0.4: %.2f %% wrong, %.0f %% fused, aligned ATE ratio %.2f, %zu landmarks "
              "(%ld duplicates)\n",
              kRobot, 100.0 * wrong, 100.0 * fused, ratio, result.landmarks.size(), result.duplicate_landmarks);
  EXPECT_LT(wrong, 0.10);
  EXPECT_GT(fused, 0.75);
  EXPECT_GT(result.withheld_readings, 300);
  EXPECT_GT(ratio, 1.4);
  EXPECT_GE(result.duplicate_landmarks, 6);
}

TEST(MrclamSlam, LocalisationKeepsNoMap) {
  MrclamSlamOptions options;
  options.noise = shipped()[0].model;
  const MrclamSlamResult result = run_mrclam_localization(dataset6(), 1, options);
  EXPECT_TRUE(result.landmarks.empty());
  EXPECT_EQ(result.initialized, 0);
  EXPECT_GT(result.updates, 1000);
  EXPECT_EQ(result.truth_poses.size(), result.estimates_at_truth.size());
}

}  // namespace
}  // namespace ekfslam::pipelines
