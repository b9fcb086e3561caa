// The association refinement on a simulated run with Dataset6's difficulty: pairs of
// landmarks 0.2 m apart, a camera with MRCLAM's noise, and starting labels that absorbed
// a neighbour's readings (as the online beam does). The refinement must undo most of
// it, hold only a minority of the readings, and refuse bad input.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include <Eigen/LU>

#include "ekfslam/models/range_bearing_2d.hpp"
#include "ekfslam/models/unicycle.hpp"
#include "ekfslam/pipelines/mrclam/mrclam_refinement.hpp"

namespace ekfslam::pipelines {
namespace {

constexpr double kImageInterval = 0.2;  // s

struct SimulatedRun {
  MrclamRefinementInput input;
  std::vector<std::vector<int>> truth;  // the true landmark of each reading
  std::vector<Eigen::Vector3d> true_poses;  // per image
  std::vector<Eigen::Vector2d> true_landmarks;
};

Eigen::Matrix2d camera_noise(const Eigen::Vector2d& z) {
  const double sr = 0.01 + 0.015 * z.x();
  return Eigen::Vector2d(sr * sr, 0.009 * 0.009).asDiagonal();
}

// Four pairs of landmarks (0.2 m apart) outside a 3 m circle that the robot drives
// three times, looking outwards, seen within 5 m and +-0.8 rad; 1800 images at 5 Hz. The starting labels: the true ones, except that for
// the first 40 % of the run every reading of a pair's second member is labelled as the
// first (an unmapped neighbour absorbed), and the map is the online-like mixture.
SimulatedRun simulate(unsigned seed, double spacing = 0.2, double bump = 0.0) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> unit(0.0, 1.0);
  std::vector<Eigen::Vector2d> landmarks;
  for (int pair = 0; pair < 4; ++pair) {
    const double angle = M_PI / 4 + pair * M_PI / 2;
    const Eigen::Vector2d centre(4.5 * std::cos(angle), 4.5 * std::sin(angle));
    const Eigen::Vector2d along(-std::sin(angle), std::cos(angle));
    landmarks.push_back(centre - 0.5 * spacing * along);
    landmarks.push_back(centre + 0.5 * spacing * along);
  }
  SimulatedRun sim;
  Eigen::Vector3d truth(3.0, 0.0, M_PI / 2);
  sim.input.start_pose = truth;
  sim.input.start_covariance = Eigen::Matrix3d::Identity() * 1e-6;
  sim.input.reading_noise = camera_noise;
  const Eigen::Vector2d control(0.15, 0.05);  // the 3 m circle, once in 126 s
  const Eigen::Vector2d sigma_u(0.02, 0.02);
  const models::RangeBearingSensor sensor;
  Eigen::Vector3d odometry = truth;
  const int images = 1800;
  for (int image = 0; image < images; ++image) {
    MrclamScanRecord scan;
    scan.time = kImageInterval * (image + 1);
    const Eigen::Vector2d noisy = control + Eigen::Vector2d(sigma_u.x() * unit(rng), sigma_u.y() * unit(rng));
    Eigen::Matrix3d F;
    Eigen::Matrix<double, 3, 2> G;
    scan.odometry_delta = models::unicycle_predict(Eigen::Vector3d::Zero(), noisy, kImageInterval, &F, &G);
    scan.odometry_covariance = G * sigma_u.cwiseAbs2().asDiagonal() * G.transpose();
    truth = models::unicycle_predict(truth, control, kImageInterval);
    if (image % 150 == 75) truth.z() += bump;  // a turn the odometry did not log (a slip)
    odometry = models::unicycle_predict(odometry, noisy, kImageInterval);
    scan.pose = odometry;
    // The camera looks outwards, to the robot's right (the landmarks lie outside the circle).
    const Eigen::Vector3d camera(truth.x(), truth.y(), truth.z() - M_PI / 2);
    std::vector<int> seen;
    std::vector<LandmarkId> labels;
    for (std::size_t l = 0; l < landmarks.size(); ++l) {
      Eigen::Vector2d z = sensor.observe(camera, landmarks[l]);
      if (z.x() > 5.0 || std::abs(z.y()) > 0.8) continue;
      const Eigen::Matrix2d R = camera_noise(z);
      z += Eigen::Vector2d(std::sqrt(R(0, 0)) * unit(rng), std::sqrt(R(1, 1)) * unit(rng));
      // Back to the body frame's bearing: the refinement's sensor sits on the body axis.
      z.y() -= M_PI / 2;
      scan.z.push_back(z);
      seen.push_back(static_cast<int>(l));
      const bool absorbed = l % 2 == 1 && image < 0.4 * images;
      labels.push_back(static_cast<LandmarkId>(absorbed ? l - 1 : l));
    }
    sim.input.scans.push_back(scan);
    sim.true_poses.push_back(truth);
    sim.input.labels.push_back(labels);
    sim.truth.push_back(seen);
  }
  sim.true_landmarks = landmarks;
  for (std::size_t l = 0; l < landmarks.size(); ++l) {
    // Online-like: the first member sits between the two, the second is where it is.
    const Eigen::Vector2d start = l % 2 == 0 ? 0.5 * (landmarks[l] + landmarks[l + 1]) : landmarks[l];
    sim.input.landmarks.emplace_back(static_cast<LandmarkId>(l), start + Eigen::Vector2d(0.03, -0.02));
  }
  return sim;
}

struct LabelFigures {
  long paired = 0, wrong = 0, held = 0;
};

LabelFigures score(const MrclamReadingLabels& labels, const std::vector<std::vector<int>>& truth) {
  LabelFigures f;
  for (std::size_t s = 0; s < labels.size(); ++s) {
    for (std::size_t k = 0; k < labels[s].size(); ++k) {
      if (labels[s][k] == kHeldReading) {
        ++f.held;
        continue;
      }
      ++f.paired;
      f.wrong += labels[s][k] != truth[s][k] ? 1 : 0;
    }
  }
  return f;
}

// The same abstaining test as the refinement's E step, from the true poses and landmarks:
// what the refinement could reach if it recovered them exactly.
LabelFigures oracle(const SimulatedRun& sim) {
  const models::RangeBearingSensor sensor;
  const double gate = 13.8155, margin = 2.0 * std::log(10.0);  // chi2(0.999, 2); ratio 10
  MrclamReadingLabels labels = sim.input.labels;
  for (std::size_t s = 0; s < labels.size(); ++s) {
    for (std::size_t k = 0; k < labels[s].size(); ++k) {
      const Eigen::Vector2d& z = sim.input.scans[s].z[k];
      const Eigen::Matrix2d information = camera_noise(z).inverse();
      double best = 1e300, runner_up = 1e300;
      LandmarkId best_id = kHeldReading;
      for (std::size_t l = 0; l < sim.true_landmarks.size(); ++l) {
        const Eigen::Vector2d e =
            models::RangeBearingSensor::residual(z, sensor.observe(sim.true_poses[s], sim.true_landmarks[l]));
        const double d2 = e.dot(information * e);
        if (d2 < best) {
          runner_up = best;
          best = d2;
          best_id = static_cast<LandmarkId>(l);
        } else if (d2 < runner_up) {
          runner_up = d2;
        }
      }
      labels[s][k] = best <= gate && runner_up - best >= margin ? best_id : kHeldReading;
    }
  }
  return score(labels, sim.truth);
}

TEST(MrclamRefinement, UndoesAbsorbedNeighboursOnSimulatedPairs) {
  const SimulatedRun sim = simulate(5);
  const LabelFigures before = score(sim.input.labels, sim.truth);
  ASSERT_GT(before.paired, 500);
  const double before_wrong = static_cast<double>(before.wrong) / static_cast<double>(before.paired);
  EXPECT_GT(before_wrong, 0.15);  // the set-up: a fifth of the labels are a neighbour's
  const MrclamRefinementResult refined = refine_mrclam_associations(sim.input);
  const LabelFigures after = score(refined.labels, sim.truth);
  const double after_wrong = static_cast<double>(after.wrong) / static_cast<double>(after.paired);
  const double held = static_cast<double>(after.held) / static_cast<double>(after.held + after.paired);
  // At 4.5 m the pair members are ~3 bearing sigmas apart: the abstaining test pairs
  // most readings, and a wrong pairing needs a > 3 sigma error in the right direction.
  const LabelFigures floor = oracle(sim);
  const double floor_wrong = static_cast<double>(floor.wrong) / static_cast<double>(floor.paired);
  std::printf("simulated pairs: wrong %.2f %% -> %.2f %% (%ld of %ld paired), %.1f %% held, %d rounds; "
              "from the truth %.2f %% (%ld of %ld)\n",
              100.0 * before_wrong, 100.0 * after_wrong, after.wrong, after.paired, 100.0 * held, refined.rounds,
              100.0 * floor_wrong, floor.wrong, floor.paired);
  // As good as the same test from the true poses and map, within half a point.
  EXPECT_LT(after_wrong, floor_wrong + 0.005) << "before " << before_wrong << " held " << held;
  EXPECT_LT(after_wrong, 0.1 * before_wrong);
  EXPECT_LT(held, 0.35);
  EXPECT_EQ(refined.held, after.held);
  EXPECT_EQ(refined.landmarks.size(), 8u);
  EXPECT_GE(refined.rounds, 2);
  EXPECT_EQ(refined.poses.size(), sim.input.scans.size());
}

TEST(MrclamRefinement, AmbiguitySweepHoldsWhatTheDataDoNotDecide) {
  // Pairs 0.15 m apart (at 4.5 m, 2 bearing sigmas) and every 30 s a 0.04 rad turn the
  // odometry did not log, as MRCLAM's robots do (Vicon against the log): around a slip a
  // relabelling fits about as well as the truth, and the refinement keeps some wrong
  // labels. The sweep holds the readings a relabelling within the likelihood ratio labels
  // otherwise, so fewer of the paired readings are wrong.
  const SimulatedRun sim = simulate(5, 0.15, 0.04);
  MrclamRefinementOptions plain;
  plain.flip_sweeps = 1;
  MrclamRefinementOptions sweep = plain;
  sweep.ambiguity_ratio = 30.0;
  const MrclamRefinementResult a = refine_mrclam_associations(sim.input, plain);
  const MrclamRefinementResult b = refine_mrclam_associations(sim.input, sweep);
  const LabelFigures fa = score(a.labels, sim.truth), fb = score(b.labels, sim.truth);
  const auto wrong = [](const LabelFigures& f) { return static_cast<double>(f.wrong) / static_cast<double>(f.paired); };
  std::printf("pairs 0.15 m apart, slips: wrong %.2f %% (%ld held) -> %.2f %% (%ld held, %ld by the sweep)\n", 100.0 * wrong(fa),
              fa.held, 100.0 * wrong(fb), fb.held, b.ambiguous_held);
  EXPECT_EQ(b.held, fb.held);
  EXPECT_EQ(fb.held, fa.held + b.ambiguous_held);  // the same rounds, then the sweep
  EXPECT_GT(b.ambiguous_held, 0);
  EXPECT_GT(wrong(fa), 0.005);  // the set-up: measured 1.19 %, 0.70 % with the sweep
  EXPECT_LT(wrong(fb), 0.7 * wrong(fa));
  MrclamRefinementOptions spans = sweep;
  spans.ambiguity_span_segments = 3;
  const MrclamRefinementResult c = refine_mrclam_associations(sim.input, spans);
  const LabelFigures fc = score(c.labels, sim.truth);
  std::printf("  over segments split where the neighbours in view change: %.2f %% (%ld of %ld held, %ld by the sweep, "
              "%ld alternatives against %ld)\n",
              100.0 * wrong(fc), fc.held, fc.held + fc.paired, c.ambiguous_held, c.ambiguity_alternatives_tried, b.ambiguity_alternatives_tried);
  EXPECT_EQ(fc.held, fa.held + c.ambiguous_held);
  // Measured: 0.00 % wrong with 74 of 1454 readings held (0.70 % with 34 over whole
  // tracks). Bounds: half the whole-track figure, and holds still few (10 %).
  EXPECT_LE(wrong(fc), 0.5 * wrong(fb));
  EXPECT_LT(static_cast<double>(fc.held) / static_cast<double>(fc.held + fc.paired), 0.10);
}

TEST(MrclamRefinement, MergesLandmarksThatStandForOne) {
  SimulatedRun sim = simulate(9);
  // A duplicate of landmark 0, 2 cm away, holding some of its readings.
  sim.input.landmarks.emplace_back(100, sim.input.landmarks.front().second + Eigen::Vector2d(0.02, 0.0));
  int moved = 0;
  for (auto& row : sim.input.labels) {
    for (auto& label : row) {
      if (label == 0 && (moved++ % 2) == 0) label = 100;
    }
  }
  const MrclamRefinementResult refined = refine_mrclam_associations(sim.input);
  EXPECT_GE(refined.merged, 1);
  EXPECT_EQ(refined.landmarks.size(), 8u);
}

TEST(MrclamRefinement, RejectsBadInput) {
  SimulatedRun sim = simulate(3);
  MrclamRefinementInput bad = sim.input;
  bad.labels.pop_back();
  EXPECT_THROW(refine_mrclam_associations(bad), std::invalid_argument);
  bad = sim.input;
  bad.labels[10].push_back(0);
  EXPECT_THROW(refine_mrclam_associations(bad), std::invalid_argument);
  MrclamRefinementOptions options;
  options.ambiguity_ratio = 0.5;  // a ratio is > 1 (or 0, off)
  EXPECT_THROW(refine_mrclam_associations(sim.input, options), std::invalid_argument);
  options = {};
  options.ambiguity_span_segments = -1;
  EXPECT_THROW(refine_mrclam_associations(sim.input, options), std::invalid_argument);
  options = {};
  options.abstain_ratio = 1.0;
  EXPECT_THROW(refine_mrclam_associations(sim.input, options), std::invalid_argument);
  options = {};
  options.rounds = 0;
  EXPECT_THROW(refine_mrclam_associations(sim.input, options), std::invalid_argument);
  bad = sim.input;
  bad.reading_noise = nullptr;
  EXPECT_THROW(refine_mrclam_associations(bad), std::invalid_argument);
  // A label naming a landmark the map no longer has is held, not an error.
  bad = sim.input;
  bad.labels[10].front() = 555;
  EXPECT_NO_THROW(refine_mrclam_associations(bad));
}

}  // namespace
}  // namespace ekfslam::pipelines
