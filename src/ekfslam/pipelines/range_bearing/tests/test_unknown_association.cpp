// Range-bearing SLAM with unknown correspondences (observe_unknown): the bookkeeping
// of tentative, mapped and removed landmarks on a hand-built scene, then the 2D
// simulator scored against its true landmark indices.
//
// Worlds used below (all 60 m x 60 m, sensor 12 m, 180 deg field of view):
//   normal   80 landmarks, 10 Hz scans (the README run), 2000 steps;
//   crowded  400 landmarks: about 25 in view, many within a gate of each other;
//   sparse   400 landmarks, scans at 2 Hz and 3x the turn-rate noise: the pose
//            moves ~0.6 m sideways (at 12 m) between scans, every reading of a scan
//            shifted alike, the case joint compatibility is for.
// A single run's ATE swings by +-30 % with the random walk of the estimate (two
// methods that differ in a handful of associations end at different errors), so
// ATEs are compared as RMS over several seeds; association rates are stable per run.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <numbers>
#include <string>
#include <utility>

#include "ekfslam/pipelines/range_bearing/sim2d_unknown.hpp"

namespace ekfslam::pipelines {
namespace {

using Eigen::Vector2d;
using Eigen::Vector3d;

// ---------------------------------------------------------------------------
// Bookkeeping on a hand-built scene: a robot standing still, two landmarks.

struct StillRobot {
  RangeBearingSlamConfig config;
  models::RangeBearingSensor sensor;
  Vector3d pose{0, 0, 0};

  StillRobot() {
    config.max_range = 10.0;
    config.field_of_view = 2.0 * std::numbers::pi;
    config.confirmations_to_initialize = 2;
    config.tentative_window = 5;
    config.detection_min_visible = 10;
    config.min_detection_ratio = 0.3;
    config.probation_scans = 30;
  }
  Vector2d reading(const Vector2d& landmark) const { return sensor.observe(pose, landmark); }
};

TEST(ObserveUnknown, ReadingsGoTentativeThenIntoTheMapThenUpdateIt) {
  StillRobot scene;
  RangeBearingSlam slam(scene.config, scene.pose, Eigen::Matrix3d::Identity() * 1e-6);
  const Vector2d a(5, 0), b(0, 6);
  const std::vector<Vector2d> scan{scene.reading(a), scene.reading(b)};

  ScanStatistics s1 = slam.observe_unknown(scan);
  EXPECT_EQ(s1.tentative, 2);
  EXPECT_EQ(s1.assigned, (std::vector<LandmarkId>{-1, -1}));
  EXPECT_EQ(s1.tentative_ids, (std::vector<LandmarkId>{0, 1}));
  EXPECT_EQ(slam.filter().landmark_count(), 0u);
  ASSERT_EQ(slam.tentative_landmarks().size(), 2u);
  EXPECT_EQ(slam.tentative_landmarks()[0].id, 0);
  EXPECT_TRUE(slam.tentative_landmarks()[1].position.isApprox(b, 1e-9));

  ScanStatistics s2 = slam.observe_unknown(scan);  // the second agreeing reading
  EXPECT_EQ(s2.initialized, 2);
  EXPECT_EQ(s2.initialized_ids, (std::vector<LandmarkId>{0, 1}));
  EXPECT_EQ(s2.tentative_ids, (std::vector<LandmarkId>{0, 1}));  // same ids as tentatives
  EXPECT_EQ(slam.filter().landmark_count(), 2u);
  EXPECT_TRUE(slam.tentative_landmarks().empty());
  EXPECT_TRUE(slam.filter().landmark_mean(1).isApprox(b, 1e-9));

  for (const AssociationMethod method :
       {AssociationMethod::kNearestNeighbour, AssociationMethod::kNearestNeighbourOneToOne,
        AssociationMethod::kGlobalNearestNeighbour, AssociationMethod::kJcbb}) {
    ScanStatistics s = slam.observe_unknown(scan, method);
    EXPECT_EQ(s.updated, 2);
    EXPECT_EQ(s.assigned, (std::vector<LandmarkId>{0, 1}));
    EXPECT_EQ(s.tentative_ids, (std::vector<LandmarkId>{-1, -1}));
    EXPECT_EQ(s.rejected, 0);
    EXPECT_GT(s.pairs_tested, 0u);
  }
  // A reading whose noisy range fell below zero (a landmark under the sensor) is
  // rejected, not placed.
  const ScanStatistics bad = slam.observe_unknown({Vector2d(-0.05, 0.3), scan[0]});
  EXPECT_EQ(bad.rejected, 1);
  EXPECT_EQ(bad.assigned, (std::vector<LandmarkId>{-1, 0}));
  EXPECT_EQ(bad.tentative_ids, (std::vector<LandmarkId>{-1, -1}));
}

TEST(ObserveUnknown, LoneClutterExpiresAndRepeatedClutterIsRemovedAfterEnteringTheMap) {
  StillRobot scene;
  RangeBearingSlam slam(scene.config, scene.pose, Eigen::Matrix3d::Identity() * 1e-6);
  const Vector2d a(5, 0), ghost(-3, -3);
  const std::vector<Vector2d> clean{scene.reading(a)};
  std::vector<Vector2d> with_ghost{scene.reading(a), scene.reading(ghost)};
  slam.observe_unknown(clean);
  slam.observe_unknown(clean);
  ASSERT_TRUE(slam.filter().has_landmark(0));

  // A ghost seen once: tentative for `tentative_window` scans, then forgotten.
  ScanStatistics once = slam.observe_unknown(with_ghost);
  const LandmarkId lone = once.tentative_ids[1];
  ASSERT_GE(lone, 0);
  for (int k = 1; k < scene.config.tentative_window; ++k) slam.observe_unknown(clean);
  ASSERT_EQ(slam.tentative_landmarks().size(), 1u);
  slam.observe_unknown(clean);
  EXPECT_TRUE(slam.tentative_landmarks().empty());
  EXPECT_FALSE(slam.filter().has_landmark(lone));

  // A ghost seen twice enters the map, then is never seen again although in view:
  // after `detection_min_visible` scans in view with no reading it is removed.
  slam.observe_unknown(with_ghost);
  ScanStatistics twice = slam.observe_unknown(with_ghost);
  const LandmarkId ghost_id = twice.tentative_ids[1];
  ASSERT_EQ(twice.initialized_ids, (std::vector<LandmarkId>{ghost_id}));
  ASSERT_TRUE(slam.filter().has_landmark(ghost_id));
  int scans_until_removed = 0;
  for (int k = 1; k <= 20; ++k) {
    const ScanStatistics s = slam.observe_unknown(clean);
    EXPECT_EQ(s.assigned, (std::vector<LandmarkId>{0}));
    if (!s.removed_ids.empty()) {
      EXPECT_EQ(s.removed_ids, (std::vector<LandmarkId>{ghost_id}));
      scans_until_removed = k;
      break;
    }
  }
  EXPECT_EQ(scans_until_removed, scene.config.detection_min_visible);
  EXPECT_FALSE(slam.filter().has_landmark(ghost_id));
  EXPECT_TRUE(slam.filter().has_landmark(0));  // the real one, seen every scan, stays
}

// Conservative fusion: two landmarks 0.4 m apart at 5 m (4.6 bearing sigmas). A
// reading of one of them is fused; a reading half-way, equally likely for both, is
// withheld (not fused, not a new landmark) when ambiguity_likelihood_ratio is set.
TEST(ObserveUnknown, AmbiguousReadingBetweenTwoLandmarksIsWithheld) {
  for (const double ratio : {0.0, 10.0}) {
    SCOPED_TRACE("ratio " + std::to_string(ratio));
    StillRobot scene;
    scene.config.ambiguity_likelihood_ratio = ratio;
    RangeBearingSlam slam(scene.config, scene.pose, Eigen::Matrix3d::Identity() * 1e-6);
    const Vector2d a(5, 0), b(5, 0.4);
    const std::vector<Vector2d> both{scene.reading(a), scene.reading(b)};
    slam.observe_unknown(both);
    slam.observe_unknown(both);
    ASSERT_EQ(slam.filter().landmark_count(), 2u);

    const ScanStatistics on_a = slam.observe_unknown({scene.reading(a)}, AssociationMethod::kJcbb);
    EXPECT_EQ(on_a.updated, 1);
    EXPECT_EQ(on_a.withheld, 0);
    EXPECT_EQ(on_a.assigned, (std::vector<LandmarkId>{0}));

    const Vector2d mean_a = slam.filter().landmark_mean(0), mean_b = slam.filter().landmark_mean(1);
    const ScanStatistics between =
        slam.observe_unknown({scene.reading(0.5 * (a + b))}, AssociationMethod::kJcbb);
    EXPECT_EQ(between.tentative, 0);
    if (ratio > 0.0) {
      EXPECT_EQ(between.withheld, 1);
      EXPECT_EQ(between.updated, 0);
      EXPECT_EQ(between.assigned, (std::vector<LandmarkId>{-1}));
      EXPECT_TRUE(slam.filter().landmark_mean(0).isApprox(mean_a, 1e-12));
      EXPECT_TRUE(slam.filter().landmark_mean(1).isApprox(mean_b, 1e-12));
    } else {
      EXPECT_EQ(between.withheld, 0);
      EXPECT_EQ(between.updated, 1);
    }
  }
}

// Fusion gate: a reading 0.25 m beside the only mapped landmark (about 2 sigmas, inside
// the association gate) is held back and starts a tentative landmark instead of
// pulling the mapped one, unless the fusion gate is off.
TEST(ObserveUnknown, FusionGateSendsAnOffsetReadingToTheTentativeStage) {
  for (const double fusion : {1.0, 0.5}) {
    SCOPED_TRACE("fusion gate " + std::to_string(fusion));
    StillRobot scene;
    scene.config.fusion_gate_probability = fusion;
    RangeBearingSlam slam(scene.config, scene.pose, Eigen::Matrix3d::Identity() * 1e-6);
    const Vector2d a(5, 0);
    slam.observe_unknown({scene.reading(a)});
    slam.observe_unknown({scene.reading(a)});
    ASSERT_EQ(slam.filter().landmark_count(), 1u);
    const ScanStatistics offset = slam.observe_unknown({scene.reading(Vector2d(5, 0.25))});
    if (fusion < 1.0) {
      EXPECT_EQ(offset.withheld, 1);
      EXPECT_EQ(offset.updated, 0);
      EXPECT_EQ(offset.tentative, 1);
      EXPECT_GE(offset.tentative_ids[0], 1);
      EXPECT_TRUE(slam.filter().landmark_mean(0).isApprox(a, 1e-9));
    } else {
      EXPECT_EQ(offset.withheld, 0);
      EXPECT_EQ(offset.updated, 1);
      EXPECT_EQ(offset.tentative, 0);
    }
  }
}

TEST(ObserveUnknown, ProbationRemovesALandmarkNeverSeenAgainEvenOutOfView) {
  StillRobot scene;
  scene.config.detection_min_visible = 0;  // only probation
  scene.config.probation_scans = 8;
  RangeBearingSlam slam(scene.config, scene.pose, Eigen::Matrix3d::Identity() * 1e-6);
  const Vector2d a(5, 0), far(9.95, 0.5);  // at the edge of the 10 m range
  const std::vector<Vector2d> both{scene.reading(a), scene.reading(far)};
  const std::vector<Vector2d> clean{scene.reading(a)};
  slam.observe_unknown(both);
  ScanStatistics entered = slam.observe_unknown(both);
  ASSERT_EQ(entered.initialized, 2);
  const LandmarkId edge = entered.tentative_ids[1];
  for (int k = 1; k < 8; ++k) EXPECT_TRUE(slam.observe_unknown(clean).removed_ids.empty());
  EXPECT_EQ(slam.observe_unknown(clean).removed_ids, (std::vector<LandmarkId>{edge}));
  EXPECT_TRUE(slam.filter().has_landmark(0));  // detected every scan: passed probation
}

// ---------------------------------------------------------------------------
// The simulator.

sim::Sim2dConfig normal_world(std::uint64_t seed) {
  sim::Sim2dConfig c;
  c.seed = seed;
  return c;
}
sim::Sim2dConfig crowded_world(std::uint64_t seed, int steps) {
  sim::Sim2dConfig c;
  c.seed = seed;
  c.landmark_count = 400;
  c.steps = steps;
  return c;
}
sim::Sim2dConfig sparse_world(std::uint64_t seed) {
  sim::Sim2dConfig c;
  c.seed = seed;
  c.landmark_count = 400;
  c.steps = 300;
  c.dt = 0.5;
  c.sigma_turn_rate = 0.1;
  return c;
}

double known_ate(const sim::Simulation2d& simulation) {
  const Sim2dSlamResult r = run_sim2d_slam(simulation, matched_slam_config(simulation.config));
  double sse = 0.0;
  for (std::size_t k = 0; k < r.true_poses.size(); ++k) {
    sse += (r.estimated_poses[k] - r.true_poses[k]).head<2>().squaredNorm();
  }
  return std::sqrt(sse / static_cast<double>(r.true_poses.size()));
}

struct Scored {
  Sim2dUnknownResult result;
  AssociationScore score;
};
Scored run(const sim::Simulation2d& simulation, AssociationMethod method,
           RangeBearingSlamConfig config) {
  Scored s;
  s.result = run_sim2d_unknown(simulation, config, method);
  s.score = score_associations(simulation, s.result);
  return s;
}
Scored run(const sim::Simulation2d& simulation, AssociationMethod method) {
  return run(simulation, method, matched_unknown_config(simulation.config));
}

// The sparse-world runs two tests share (seeds 1-4), computed once per test binary:
// the simulations and their default-config runs are deterministic.
const sim::Simulation2d& sparse_simulation(std::uint64_t seed) {
  static std::map<std::uint64_t, sim::Simulation2d> cache;
  auto it = cache.find(seed);
  if (it == cache.end()) it = cache.emplace(seed, sim::simulate_2d(sparse_world(seed))).first;
  return it->second;
}
const Scored& sparse_run(std::uint64_t seed, AssociationMethod method) {
  static std::map<std::pair<std::uint64_t, int>, Scored> cache;
  const std::pair<std::uint64_t, int> key{seed, static_cast<int>(method)};
  auto it = cache.find(key);
  if (it == cache.end()) it = cache.emplace(key, run(sparse_simulation(seed), method)).first;
  return it->second;
}

void print(const char* what, const Scored& s, int steps) {
  std::printf(
      "%-28s wrong %5ld/%6ld = %.4f  paired-right %.4f  map %3d (clutter %d unmatched %d dup %d) "
      "ATE %.3f  assoc %.0f us/scan (max %.2f ms)  scan %.0f us  nodes max %zu capped %ld\n",
      what, s.score.wrong, s.score.assigned, s.score.wrong_rate(),
      static_cast<double>(s.score.good_paired) / static_cast<double>(s.score.good_readings),
      s.score.map_landmarks, s.score.clutter_landmarks, s.score.unmatched_landmarks,
      s.score.duplicate_landmarks, s.score.ate_rmse, 1e6 * s.result.association_seconds / steps,
      1e3 * s.result.max_association_seconds, 1e6 * s.result.filter_seconds / steps,
      s.result.max_nodes, s.result.capped_scans);
}

// The README world, six seeds. Bounds:
//  * wrong associations <= 1 % per run (the figure; measured 0.00-0.30 %,
//    the misses being pairs of true landmarks 0.3-0.6 m apart, closer than a
//    reading's 1-sigma at 12 m, which no method can tell apart);
//  * >= 95 % of the good readings paired with their own landmark (the rest are the
//    first sightings of each landmark in the tentative stage and ambiguous ones
//    left out; measured 97.2-98.7 %);
//  * every true landmark seen ends up in the map once: no duplicate, no clutter;
//  * ATE: RMS over the seeds within 20 % of the known-association run's (measured
//    +3 %), and no single run worse than 1.5x (run-to-run swing, see the top);
//  * JCBB makes fewer than half of NN's wrong associations over the seeds.
TEST(Sim2dUnknown, NormalWorldJcbbAssociatesLikeKnownCorrespondences) {
  double known_sq = 0.0, unknown_sq = 0.0;
  long nn_wrong = 0, jcbb_wrong = 0;
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    const sim::Simulation2d simulation = sim::simulate_2d(normal_world(seed));
    const Scored jcbb = run(simulation, AssociationMethod::kJcbb);
    const Scored nn = run(simulation, AssociationMethod::kNearestNeighbour);
    const double known = known_ate(simulation);
    print(("normal seed " + std::to_string(seed) + " jcbb").c_str(), jcbb, simulation.config.steps);
    print(("normal seed " + std::to_string(seed) + " nn").c_str(), nn, simulation.config.steps);
    std::printf("  known-association ATE %.3f\n", known);
    const AssociationScore& s = jcbb.score;
    EXPECT_LE(s.wrong_rate(), 0.01) << "seed " << seed;
    EXPECT_GE(static_cast<double>(s.good_paired), 0.95 * static_cast<double>(s.good_readings));
    EXPECT_EQ(s.duplicate_landmarks, 0) << "seed " << seed;
    EXPECT_EQ(s.clutter_landmarks, 0) << "seed " << seed;
    EXPECT_EQ(s.unmatched_landmarks, 0) << "seed " << seed;
    EXPECT_EQ(s.map_landmarks, s.true_landmarks_seen) << "seed " << seed;
    EXPECT_LT(s.ate_rmse, 1.5 * known) << "seed " << seed;
    EXPECT_EQ(jcbb.result.capped_scans, 0);
    known_sq += known * known;
    unknown_sq += s.ate_rmse * s.ate_rmse;
    nn_wrong += nn.score.wrong;
    jcbb_wrong += s.wrong;
  }
  const double ratio = std::sqrt(unknown_sq / known_sq);
  RecordProperty("ate_ratio_rms", std::to_string(ratio));
  std::printf("normal world: RMS ATE ratio unknown/known %.3f; wrong jcbb %ld nn %ld\n", ratio,
              jcbb_wrong, nn_wrong);
  EXPECT_LT(ratio, 1.2);
  EXPECT_LT(2 * jcbb_wrong, nn_wrong);
}

// Crowded world: NN pairs a reading with whichever of two nearby landmarks happens
// to be closer and lets two readings share one; JCBB's joint test keeps the scan's
// geometry. Measured (seed 1, 1000 steps): JCBB 0.76 %, GNN 0.78 %, NN one-to-one
// 0.89 %, NN 5.2 %. Bound: JCBB within the 1 % of the normal world and below a fifth
// of NN's rate; ATE within 1.5x of the known-association run (measured 1.36x on
// this seed, 1.16x RMS over six). The footprint pre-selection keeps the pairs scored
// per reading near the ~30 landmarks within reach, a tenth of the map.
TEST(Sim2dUnknown, CrowdedWorldJcbbBeatsNearestNeighbour) {
  constexpr int kSteps = 1000;
  const sim::Simulation2d simulation = sim::simulate_2d(crowded_world(1, kSteps));
  const Scored jcbb = run(simulation, AssociationMethod::kJcbb);
  const Scored nn = run(simulation, AssociationMethod::kNearestNeighbour);
  print("crowded jcbb", jcbb, kSteps);
  print("crowded nn", nn, kSteps);
  EXPECT_LE(jcbb.score.wrong_rate(), 0.01);
  EXPECT_LT(5.0 * jcbb.score.wrong_rate(), nn.score.wrong_rate());
  EXPECT_EQ(jcbb.score.duplicate_landmarks, 0);
  EXPECT_LT(jcbb.score.ate_rmse, 1.5 * known_ate(simulation));
  const double pairs_per_reading =
      static_cast<double>(jcbb.result.pairs_tested) / static_cast<double>(jcbb.result.readings);
  std::printf("pairs scored per reading %.1f of a map of %d\n", pairs_per_reading,
              jcbb.score.map_landmarks);
  EXPECT_LT(pairs_per_reading, 0.2 * jcbb.score.map_landmarks);
  // The optional Euclidean pre-filter (3 m around each reading's placement) cuts the
  // pairs scored severalfold without changing what is associated.
  RangeBearingSlamConfig radius = matched_unknown_config(simulation.config);
  radius.association_radius = 3.0;
  const Scored filtered = run(simulation, AssociationMethod::kJcbb, radius);
  print("crowded jcbb, 3 m pre-filter", filtered, kSteps);
  std::printf("pairs scored per reading with the pre-filter %.1f\n",
              static_cast<double>(filtered.result.pairs_tested) /
                  static_cast<double>(filtered.result.readings));
  EXPECT_LT(3 * filtered.result.pairs_tested, jcbb.result.pairs_tested);
  EXPECT_NEAR(filtered.score.wrong_rate(), jcbb.score.wrong_rate(), 0.001);
}

// Sparse scans with noisy turning: the whole scan is shifted by the pose error.
// Measured over seeds 1-3: wrong JCBB 1.1-1.3 %, GNN 2.0-5.4 %, NN one-to-one
// 3.5-6.9 %, NN 7-11 %; NN one-to-one and GNN duplicate tens of landmarks on
// seed 1 (initialised from readings they failed to pair). Bounds: JCBB at most 2 %
// per run and below 0.7x GNN, 0.5x NN one-to-one and 0.25x NN on the three seeds
// together; no duplicates.
TEST(Sim2dUnknown, SparseNoisyScansJcbbBeatsGreedyAndGlobalNearestNeighbour) {
  long wrong[4] = {0, 0, 0, 0}, assigned[4] = {0, 0, 0, 0};
  const AssociationMethod methods[4] = {
      AssociationMethod::kNearestNeighbour, AssociationMethod::kNearestNeighbourOneToOne,
      AssociationMethod::kGlobalNearestNeighbour, AssociationMethod::kJcbb};
  for (std::uint64_t seed = 1; seed <= 3; ++seed) {
    const sim::Simulation2d& simulation = sparse_simulation(seed);
    for (int m = 0; m < 4; ++m) {
      const Scored& s = sparse_run(seed, methods[m]);
      print(("sparse seed " + std::to_string(seed) + " " +
             std::string(association::method_name(methods[m])))
                .c_str(),
            s, simulation.config.steps);
      wrong[m] += s.score.wrong;
      assigned[m] += s.score.assigned;
      if (methods[m] == AssociationMethod::kJcbb) {
        EXPECT_LE(s.score.wrong_rate(), 0.02) << "seed " << seed;
        EXPECT_EQ(s.score.duplicate_landmarks, 0) << "seed " << seed;
      }
    }
  }
  auto rate = [&](int m) {
    return static_cast<double>(wrong[m]) / static_cast<double>(assigned[m]);
  };
  EXPECT_LT(rate(3), 0.25 * rate(0));
  EXPECT_LT(rate(3), 0.5 * rate(1));
  EXPECT_LT(rate(3), 0.7 * rate(2));
}

// Sequential or batched updates of a scan's pairings (the choice in
// RangeBearingSlamConfig::batch_update): sequential re-linearises each reading at
// the mean the previous ones left, the batch uses the prior mean for all. Measured
// on the sparse world, seeds 1-6: sequential made fewer wrong associations on every
// seed (total 1.1 % against 1.8 %; the batch run of seed 5 lost track and
// duplicated 73 landmarks), ATE mixed (run-to-run swing); on the normal world they
// are the same to 1 %. Sequential is the default; the bound: fewer wrong on seeds 1-4.
TEST(Sim2dUnknown, SequentialUpdatesAssociateBetterThanBatch) {
  long sequential = 0, batch = 0;
  for (std::uint64_t seed = 1; seed <= 4; ++seed) {
    const sim::Simulation2d& simulation = sparse_simulation(seed);
    RangeBearingSlamConfig config = matched_unknown_config(simulation.config);
    ASSERT_FALSE(config.batch_update);  // so sparse_run is the sequential run
    sequential += sparse_run(seed, AssociationMethod::kJcbb).score.wrong;
    config.batch_update = true;
    batch += run(simulation, AssociationMethod::kJcbb, config).score.wrong;
  }
  std::printf("sparse seeds 1-4: wrong sequential %ld batch %ld\n", sequential, batch);
  EXPECT_LT(sequential, batch);
}

// 5 % of the readings replaced by garbage uniform over the footprint (~500 over the
// run). The confirmation stage (2 agreeing readings within 10 scans) stops nearly
// all; the few garbage pairs that agree by chance (~2 %) enter and are removed by the
// seldom-seen rule or probation. Bounds: no clutter landmark left in the final map,
// no landmark away from every true one, wrong associations (garbage ones included)
// <= 1 %. Without the confirmation stage and the removals the same run keeps tens
// of clutter landmarks, so the test can tell.
TEST(Sim2dUnknown, ClutterDoesNotEnterTheMap) {
  for (std::uint64_t seed = 1; seed <= 2; ++seed) {
    sim::Sim2dConfig config = normal_world(seed);
    config.outlier_probability = 0.05;
    const sim::Simulation2d simulation = sim::simulate_2d(config);
    const Scored jcbb = run(simulation, AssociationMethod::kJcbb);
    print(("clutter seed " + std::to_string(seed) + " jcbb").c_str(), jcbb, config.steps);
    ASSERT_GT(jcbb.result.outliers, 400);
    EXPECT_EQ(jcbb.score.clutter_landmarks, 0) << "seed " << seed;
    EXPECT_EQ(jcbb.score.unmatched_landmarks, 0) << "seed " << seed;
    EXPECT_LE(jcbb.score.wrong_rate(), 0.01) << "seed " << seed;
    EXPECT_GT(jcbb.result.removed, 0);  // some did get in, and went again
    EXPECT_EQ(jcbb.score.map_landmarks, jcbb.score.true_landmarks_seen);

    RangeBearingSlamConfig open = matched_unknown_config(config);
    open.confirmations_to_initialize = 1;
    open.detection_min_visible = 0;
    open.probation_scans = 0;
    const Scored unguarded = run(simulation, AssociationMethod::kJcbb, open);
    print(("clutter seed " + std::to_string(seed) + " unguarded").c_str(), unguarded, config.steps);
    EXPECT_GT(unguarded.score.clutter_landmarks, 20);
  }
}

}  // namespace
}  // namespace ekfslam::pipelines
