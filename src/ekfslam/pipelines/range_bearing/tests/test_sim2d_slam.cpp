// Range-bearing EKF-SLAM on the 2D simulator: accuracy against ground truth and
// Monte-Carlo consistency, with bounds derived from the noise the simulator injects.

#include <gtest/gtest.h>

#include <cmath>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/models/unicycle.hpp"
#include "ekfslam/pipelines/range_bearing/sim2d_slam.hpp"

namespace ekfslam::pipelines {
namespace {

struct RunFigures {
  double ate_rmse = 0.0;             // position error, m, no alignment (same frame by construction)
  double predicted_sigma_rms = 0.0;  // RMS over steps of sqrt(trace P_xy): the filter's own claim
  double landmark_rmse = 0.0;
  double landmark_sigma_rms = 0.0;
  double dead_reckoning_rmse = 0.0;
  std::size_t landmarks = 0;
  long rejected = 0, outliers = 0;
};

RunFigures run(const sim::Sim2dConfig& config, const RangeBearingSlamConfig& slam) {
  const sim::Simulation2d simulation = sim::simulate_2d(config);
  const Sim2dSlamResult result = run_sim2d_slam(simulation, slam);
  RunFigures f;
  double sse = 0.0, var = 0.0, dr_sse = 0.0;
  Eigen::Vector3d dr = simulation.world.initial_pose;
  for (std::size_t k = 0; k < result.true_poses.size(); ++k) {
    sse += (result.estimated_poses[k] - result.true_poses[k]).head<2>().squaredNorm();
    var += result.pose_covariances[k].topLeftCorner<2, 2>().trace();
    dr = models::unicycle_predict(dr, simulation.steps[k].odometry, config.dt);
    dr_sse += (dr - result.true_poses[k]).head<2>().squaredNorm();
  }
  const double n = static_cast<double>(result.true_poses.size());
  f.ate_rmse = std::sqrt(sse / n);
  f.predicted_sigma_rms = std::sqrt(var / n);
  f.dead_reckoning_rmse = std::sqrt(dr_sse / n);
  double lsse = 0.0, lvar = 0.0;
  for (const auto& l : result.landmarks) {
    lsse += (l.mean - l.truth).squaredNorm();
    lvar += l.covariance.trace();
  }
  f.landmarks = result.landmarks.size();
  f.landmark_rmse = std::sqrt(lsse / static_cast<double>(f.landmarks));
  f.landmark_sigma_rms = std::sqrt(lvar / static_cast<double>(f.landmarks));
  f.rejected = result.rejected;
  f.outliers = result.outliers;
  return f;
}

// `ekfslam sim2d --seed 1 --steps 2000`: the run the README's demo shows.
// Bounds: a consistent filter's RMS error is about its own predicted sigma (the
// consistency test below checks that claim over 50 runs); allowing 2x covers one
// run's chi-square spread (the 97.5 % point of chi2(2)/2 is 1.92x in variance for a
// single pose, far less for an RMS over 2000 correlated steps). Dead reckoning on the
// same odometry drifts to metres; SLAM must beat it tenfold.
TEST(Sim2dSlam, Seed1AccuracyWithinNoiseBounds) {
  sim::Sim2dConfig config;
  config.seed = 1;
  config.steps = 2000;
  const RunFigures f = run(config, matched_slam_config(config));
  RecordProperty("ate_rmse_m", std::to_string(f.ate_rmse));
  RecordProperty("landmark_rmse_m", std::to_string(f.landmark_rmse));
  EXPECT_GT(f.landmarks, 50u);
  EXPECT_LT(f.ate_rmse, 2.0 * f.predicted_sigma_rms);
  EXPECT_LT(f.landmark_rmse, 2.0 * f.landmark_sigma_rms);
  EXPECT_LT(f.ate_rmse, 0.1 * f.dead_reckoning_rmse);
  // Absolute ceilings from the sensor: one reading at 12 m has 0.1 m range and
  // 0.21 m cross-range sigma; a landmark fused from ~160 readings must do better
  // than a single reading, and the path no worse than a single reading's error.
  EXPECT_LT(f.landmark_rmse, 0.15);
  EXPECT_LT(f.ate_rmse, 0.25);
  EXPECT_EQ(f.rejected, 0);
}

TEST(Sim2dSlam, BatchAndJosephFormsAreAsAccurate) {
  sim::Sim2dConfig config;
  config.seed = 3;
  config.steps = 1000;
  const RunFigures sequential = run(config, matched_slam_config(config));
  RangeBearingSlamConfig batch = matched_slam_config(config);
  batch.batch_update = true;
  RangeBearingSlamConfig joseph = matched_slam_config(config);
  joseph.covariance_form = CovarianceUpdateForm::kJoseph;
  const RunFigures b = run(config, batch);
  const RunFigures j = run(config, joseph);
  // Joseph is the same estimator: identical to rounding. Batch linearises all of a
  // scan's readings at one mean, so it differs slightly but not in accuracy class.
  EXPECT_NEAR(j.ate_rmse, sequential.ate_rmse, 1e-6);
  EXPECT_LT(b.ate_rmse, 1.25 * sequential.ate_rmse);
  EXPECT_LT(b.landmark_rmse, 1.25 * sequential.landmark_rmse);
}

TEST(Sim2dSlam, GateRejectsInjectedOutliers) {
  sim::Sim2dConfig config;
  config.seed = 5;
  config.steps = 1000;
  const RunFigures clean = run(config, matched_slam_config(config));
  config.outlier_probability = 0.05;
  const RunFigures noisy = run(config, matched_slam_config(config));
  ASSERT_GT(noisy.outliers, 200);
  // Garbage readings are uniform over the sensor's footprint: nearly all fall far
  // outside a landmark's 99.99 % gate. Some land inside by chance; let 20 % through.
  EXPECT_GT(static_cast<double>(noisy.rejected), 0.8 * static_cast<double>(noisy.outliers));
  // ... and few good readings with them: a landmark corrupted by an accepted outlier
  // gets its good readings rejected until it is removed and re-initialised.
  EXPECT_LT(static_cast<double>(noisy.rejected), 1.2 * static_cast<double>(noisy.outliers));
  // The filter stays as accurate as it claims (same 2x bound as the clean run), and no
  // worse than twice the clean run on the same world.
  EXPECT_LT(noisy.ate_rmse, 2.0 * noisy.predicted_sigma_rms);
  EXPECT_LT(noisy.ate_rmse, 2.0 * clean.ate_rmse);
}

// The consistency claim of the issue: over 50 Monte-Carlo runs of 500 steps, the
// averaged pose NEES lies inside its two-sided 95 % chi-square band at >= 90 % of steps.
TEST(Sim2dSlam, MonteCarloNeesInsideBand) {
  sim::Sim2dConfig config;
  config.seed = 1;
  config.steps = 500;
  const ConsistencyStudy study = run_consistency_study(config, 50);
  RecordProperty("fraction_inside", std::to_string(study.report.fraction_inside));
  EXPECT_NEAR(study.nees_band.lower, 2.360, 1e-3);  // chi2(150) quantiles / 50
  EXPECT_NEAR(study.nees_band.upper, 3.716, 1e-3);
  EXPECT_GE(study.report.fraction_inside, 0.90);
  EXPECT_LT(study.report.max_ratio_to_upper, 1.5);
  EXPECT_EQ(study.report.lasting_exit_step, -1);
}

// A filter that believes its sensor is 3x better than it is must fail the same
// test: the study can tell a consistent filter from an inconsistent one.
TEST(Sim2dSlam, MonteCarloDetectsOverconfidentFilter) {
  sim::Sim2dConfig config;
  config.seed = 1;
  config.steps = 300;
  config.sigma_range = 0.3;
  config.sigma_bearing = 0.05;
  ConsistencyStudy honest = run_consistency_study(config, 20);
  EXPECT_GE(honest.report.fraction_inside, 0.85);
  // Same worlds, but the filter is told the sensor noise is a third of the truth.
  // (run_consistency_study matches the noise, so build the runs by hand.)
  std::vector<double> average(static_cast<std::size_t>(config.steps), 0.0);
  for (int r = 0; r < 20; ++r) {
    sim::Sim2dConfig c = config;
    c.seed = config.seed + static_cast<std::uint64_t>(r);
    RangeBearingSlamConfig slam = matched_slam_config(c);
    slam.sigma_range /= 3.0;
    slam.sigma_bearing /= 3.0;
    slam.gate_probability = 1.0 - 1e-12;  // keep every reading: the point is the covariance
    const Sim2dSlamResult result = run_sim2d_slam(sim::simulate_2d(c), slam);
    for (std::size_t k = 0; k < average.size(); ++k) average[k] += result.pose_nees[k] / 20.0;
  }
  const eval::BandReport over = eval::band_report(average, eval::average_nees_band(3, 20));
  EXPECT_LT(over.fraction_inside, 0.5);
}

}  // namespace
}  // namespace ekfslam::pipelines
