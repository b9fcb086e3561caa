// Data association: individual compatibility, NN, GNN (Hungarian) and JCBB, on
// hand-built scenes where the right answer is known and on random scenes checked
// against brute-force enumeration.

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/LU>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <random>

#include "ekfslam/association/assignment.hpp"
#include "ekfslam/association/associate.hpp"
#include "ekfslam/association/k_best.hpp"
#include "ekfslam/core/chi_square.hpp"
#include "ekfslam/models/range_bearing_2d.hpp"

namespace ekfslam::association {
namespace {

using Eigen::Matrix2d;
using Eigen::Matrix3d;
using Eigen::MatrixXd;
using Eigen::Vector2d;
using Eigen::Vector3d;

// A planar scene: an uncertain pose, landmarks with independent uncertainty, and
// range-bearing readings taken from a true pose that may differ from the estimate.
struct Scene {
  EkfSlam filter{3};
  models::RangeBearingSensor sensor;
  Matrix2d R = Vector2d(0.1 * 0.1, 0.01 * 0.01).asDiagonal();
  std::vector<LandmarkId> ids;
  std::vector<Vector2d> readings;

  Scene(const Vector3d& pose, const Vector3d& pose_sigma) {
    filter.set_platform(pose, pose_sigma.cwiseAbs2().asDiagonal());
  }
  void add_landmark(LandmarkId id, const Vector2d& mean, double sigma) {
    filter.add_landmark(id, mean, Eigen::Matrix<double, 2, 3>::Zero(), Matrix2d::Identity(),
                        Matrix2d::Identity() * sigma * sigma);
    ids.push_back(id);
  }
  void read(const Vector3d& true_pose, const Vector2d& true_landmark) {
    readings.push_back(sensor.observe(true_pose, true_landmark));
  }
  std::optional<LinearizedObservation> linearize(std::size_t i, LandmarkId id) const {
    const auto& slot = filter.landmark(id);
    Eigen::Matrix<double, 2, 3> Jp;
    Matrix2d Jl;
    const Vector2d mean = filter.mean().segment<2>(slot.offset);
    if ((mean - filter.platform_mean().head<2>()).norm() < 1e-6) return std::nullopt;
    const Vector2d predicted = sensor.observe(filter.platform_mean(), mean, &Jp, &Jl);
    LinearizedObservation obs;
    obs.innovation = models::RangeBearingSensor::residual(readings[i], predicted);
    obs.H = {{0, 0, Jp}, {0, slot.offset, Jl}};
    obs.R = R;
    return obs;
  }
  CompatibilityTable table(const CompatibilityOptions& options = {}) const {
    return individual_compatibility(
        filter, readings.size(), ids,
        [this](std::size_t i, LandmarkId id) { return linearize(i, id); }, options);
  }
};

// A table built by hand: only distances and landmarks matter to NN and GNN.
CompatibilityTable hand_table(const std::vector<std::vector<std::pair<LandmarkId, double>>>& rows) {
  CompatibilityTable table;
  for (const auto& row : rows) {
    std::vector<Candidate> list;
    for (const auto& [id, d2] : row) {
      Candidate c;
      c.landmark = id;
      c.distance_squared = d2;
      c.observation.innovation = Eigen::Vector2d::Zero();  // 2 dof, for the gates
      list.push_back(c);
    }
    std::sort(list.begin(), list.end(), [](const Candidate& a, const Candidate& b) {
      return a.distance_squared < b.distance_squared;
    });
    table.candidates.push_back(list);
  }
  return table;
}

// ---------------------------------------------------------------------------
// Individual compatibility.

TEST(IndividualCompatibility, DistancesMatchTheFilterAndAreGatedAndSorted) {
  Scene scene(Vector3d(0, 0, 0), Vector3d(0.2, 0.2, 0.02));
  scene.add_landmark(10, Vector2d(8, 0), 0.1);
  scene.add_landmark(11, Vector2d(8, 0.6), 0.1);
  scene.add_landmark(12, Vector2d(-5, 5), 0.1);
  scene.read(Vector3d(0, 0, 0), Vector2d(8, 0.2));
  scene.read(Vector3d(0, 0, 0), Vector2d(3, 3));  // nothing there
  const CompatibilityTable table = scene.table();
  ASSERT_EQ(table.reading_count(), 2u);
  EXPECT_EQ(table.pairs_tested, 6u);
  ASSERT_EQ(table.candidates[0].size(), 2u);  // both close landmarks; not the far one
  EXPECT_EQ(table.candidates[0][0].landmark, 10);
  EXPECT_EQ(table.candidates[0][1].landmark, 11);
  EXPECT_LT(table.candidates[0][0].distance_squared, table.candidates[0][1].distance_squared);
  for (const Candidate& c : table.candidates[0]) {
    EXPECT_NEAR(c.distance_squared, scene.filter.mahalanobis_squared(c.observation), 1e-9);
    EXPECT_TRUE(c.S.isApprox(scene.filter.innovation_covariance(c.observation)));
    EXPECT_LE(c.distance_squared, chi_square_quantile(0.9999, 2.0));
  }
  EXPECT_TRUE(table.candidates[1].empty());

  // A tighter gate drops the farther candidate; the cap keeps only the best one.
  CompatibilityOptions tight;
  tight.gate_probability = chi_square_cdf(
      0.5 * (table.candidates[0][0].distance_squared + table.candidates[0][1].distance_squared),
      2.0);
  EXPECT_EQ(scene.table(tight).candidates[0].size(), 1u);
  CompatibilityOptions capped;
  capped.max_candidates_per_reading = 1;
  EXPECT_EQ(scene.table(capped).candidates[0].size(), 1u);
  EXPECT_EQ(scene.table(capped).candidates[0][0].landmark, 10);
}

TEST(IndividualCompatibility, PairFilterSkipsPairsBeforeLinearising) {
  Scene scene(Vector3d(0, 0, 0), Vector3d(0.2, 0.2, 0.02));
  scene.add_landmark(1, Vector2d(8, 0), 0.1);
  scene.add_landmark(2, Vector2d(8, 0.5), 0.1);
  scene.read(Vector3d(0, 0, 0), Vector2d(8, 0));
  int linearised = 0;
  CompatibilityOptions options;
  options.pair_filter = [](std::size_t, LandmarkId id) { return id != 2; };
  const CompatibilityTable table = individual_compatibility(
      scene.filter, 1, scene.ids,
      [&](std::size_t i, LandmarkId id) {
        ++linearised;
        return scene.linearize(i, id);
      },
      options);
  EXPECT_EQ(linearised, 1);
  EXPECT_EQ(table.pairs_filtered, 1u);
  EXPECT_EQ(table.pairs_tested, 1u);
  ASSERT_EQ(table.candidates[0].size(), 1u);
  EXPECT_EQ(table.candidates[0][0].landmark, 1);
  // A pair the model cannot produce (nullopt) is not a candidate.
  const CompatibilityTable none = individual_compatibility(
      scene.filter, 1, scene.ids,
      [](std::size_t, LandmarkId) { return std::optional<LinearizedObservation>{}; });
  EXPECT_TRUE(none.candidates[0].empty());
  EXPECT_EQ(none.pairs_tested, 0u);
}

// ---------------------------------------------------------------------------
// Nearest neighbour and GNN.

TEST(NearestNeighbour, PlainSharesALandmarkOneToOneGivesItToTheCloserReading) {
  // Both readings prefer landmark 1; reading 1 is closer to it.
  const CompatibilityTable table = hand_table({{{1, 3.0}, {2, 5.0}}, {{1, 1.0}, {3, 9.0}}});
  const Association plain = nearest_neighbour(table);
  EXPECT_EQ(plain.landmark_of_reading, (std::vector<LandmarkId>{1, 1}));
  EXPECT_EQ(plain.pairings, 2);
  EXPECT_DOUBLE_EQ(plain.distance_squared, 4.0);
  const Association exclusive = nearest_neighbour(table, true);
  // Reading 1 keeps landmark 1; reading 0 falls back to its next candidate.
  EXPECT_EQ(exclusive.landmark_of_reading, (std::vector<LandmarkId>{2, 1}));
  EXPECT_EQ(exclusive.candidate_of_reading, (std::vector<int>{1, 0}));
  EXPECT_DOUBLE_EQ(exclusive.distance_squared, 6.0);
  // With no fall-back the loser stays unpaired.
  const Association lone = nearest_neighbour(hand_table({{{1, 3.0}}, {{1, 1.0}}, {}}), true);
  EXPECT_EQ(lone.landmark_of_reading, (std::vector<LandmarkId>{kNoLandmark, 1, kNoLandmark}));
  EXPECT_EQ(lone.pairings, 1);
}

TEST(GlobalNearestNeighbour, FindsTheOptimalAssignmentWhereGreedyDoesNot) {
  // Greedy takes (0,A)=1 first and leaves reading 1 with B at 10: total 11.
  // The optimum swaps them: (0,B)=2 + (1,A)=1.5 = 3.5.
  const CompatibilityTable table = hand_table({{{1, 1.0}, {2, 2.0}}, {{1, 1.5}, {2, 10.0}}});
  const Association greedy = nearest_neighbour(table, true);
  EXPECT_DOUBLE_EQ(greedy.distance_squared, 11.0);
  const Association gnn = global_nearest_neighbour(table);
  EXPECT_EQ(gnn.landmark_of_reading, (std::vector<LandmarkId>{2, 1}));
  EXPECT_DOUBLE_EQ(gnn.distance_squared, 3.5);
  EXPECT_EQ(gnn.pairings, 2);
}

TEST(GlobalNearestNeighbour, OneLandmarkGoesToTheCloserOfTwoReadings) {
  // Two readings, one landmark, a reading without candidates: the closer reading
  // pairs, the others stay unpaired at the cost of their gate.
  const CompatibilityTable table = hand_table({{{7, 4.0}}, {{7, 6.0}}, {}});
  const Association gnn = global_nearest_neighbour(table);
  EXPECT_EQ(gnn.landmark_of_reading, (std::vector<LandmarkId>{7, kNoLandmark, kNoLandmark}));
  EXPECT_EQ(gnn.pairings, 1);
}

TEST(Assignment, HungarianMatchesBruteForceOnRandomMatrices) {
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> cost(0.0, 10.0);
  std::uniform_int_distribution<int> size(1, 6);
  for (int trial = 0; trial < 300; ++trial) {
    const int rows = size(rng);
    const int cols = size(rng);
    MatrixXd C(rows, cols);
    for (int r = 0; r < rows; ++r) {
      for (int c = 0; c < cols; ++c) C(r, c) = std::round(cost(rng) * 4.0) / 4.0;  // ties too
    }
    const std::vector<int> assignment = solve_assignment(C);
    ASSERT_EQ(assignment.size(), static_cast<std::size_t>(rows));
    double total = 0.0;
    std::vector<char> used(static_cast<std::size_t>(cols), 0);
    int assigned = 0;
    for (int r = 0; r < rows; ++r) {
      const int c = assignment[static_cast<std::size_t>(r)];
      if (c < 0) continue;
      ASSERT_LT(c, cols);
      ASSERT_FALSE(used[static_cast<std::size_t>(c)]) << "column used twice";
      used[static_cast<std::size_t>(c)] = 1;
      total += C(r, c);
      ++assigned;
    }
    ASSERT_EQ(assigned, std::min(rows, cols));
    // Brute force over injective maps of the smaller side into the larger.
    double best = std::numeric_limits<double>::infinity();
    const int small = std::min(rows, cols), large = std::max(rows, cols);
    std::vector<int> perm(static_cast<std::size_t>(large));
    for (int i = 0; i < large; ++i) perm[static_cast<std::size_t>(i)] = i;
    do {
      double sum = 0.0;
      for (int i = 0; i < small; ++i) {
        sum += rows <= cols ? C(i, perm[static_cast<std::size_t>(i)])
                            : C(perm[static_cast<std::size_t>(i)], i);
      }
      best = std::min(best, sum);
    } while (std::next_permutation(perm.begin(), perm.end()));
    EXPECT_NEAR(total, best, 1e-9) << "trial " << trial;
  }
  EXPECT_THROW(solve_assignment(MatrixXd::Constant(2, 2, std::nan(""))), std::invalid_argument);
  EXPECT_TRUE(solve_assignment(MatrixXd(0, 3)).empty());
  EXPECT_EQ(solve_assignment(MatrixXd(2, 0)), (std::vector<int>{-1, -1}));
}

// ---------------------------------------------------------------------------
// JCBB on hand-built scenes.

// Three landmarks in a row 1 m apart, a fourth off to the side; the robot is really
// 1 m to the right of its estimate (sigma 0.3 m), so every reading appears shifted
// by 1 m: A's reading sits on B, B's on C. Each reading taken alone is closest to the
// wrong landmark; only the four readings taken together reveal the common shift.
struct ShiftedRobot : Scene {
  ShiftedRobot() : Scene(Vector3d(0, 0, 0), Vector3d(0.3, 0.3, 0.01)) {
    add_landmark(100, Vector2d(10, 0), 0.05);  // A
    add_landmark(101, Vector2d(10, 1), 0.05);  // B
    add_landmark(102, Vector2d(10, 2), 0.05);  // C
    add_landmark(103, Vector2d(6, -6), 0.05);  // D
    const Vector3d true_pose(0, -1, 0);
    for (const Vector2d& l : {Vector2d(10, 0), Vector2d(10, 1), Vector2d(10, 2), Vector2d(6, -6)}) {
      read(true_pose, l);
    }
  }
  const std::vector<LandmarkId> truth{100, 101, 102, 103};
};

TEST(Jcbb, ShiftedRobotFoolsNearestNeighbourButNotJcbb) {
  const ShiftedRobot scene;
  const CompatibilityTable table = scene.table();
  // The setup: the true pairings are individually compatible but not the nearest.
  for (std::size_t i = 0; i < 3; ++i) {
    const auto& list = table.candidates[i];
    ASSERT_TRUE(std::any_of(list.begin(), list.end(),
                            [&](const Candidate& c) { return c.landmark == scene.truth[i]; }));
  }
  EXPECT_EQ(table.candidates[0][0].landmark, 101);  // A's reading looks like B
  EXPECT_EQ(table.candidates[1][0].landmark, 102);  // B's like C

  const Association nn = nearest_neighbour(table);
  EXPECT_EQ(nn.landmark_of_reading[0], 101);
  EXPECT_EQ(nn.landmark_of_reading[1], 102);
  EXPECT_EQ(nn.landmark_of_reading[2], 102);  // two readings on C
  const Association nn1 = nearest_neighbour(table, true);
  EXPECT_NE(nn1.landmark_of_reading, scene.truth);
  // GNN minimises the summed individual distances, which the shifted pairings win.
  const Association gnn = global_nearest_neighbour(table);
  EXPECT_NE(gnn.landmark_of_reading, scene.truth);
  // What NN proposes does not hold together: D says "shifted", A and B say "not".
  EXPECT_FALSE(jointly_compatible(scene.filter, table, nn1, 0.9999));

  const Association jcbb = joint_compatibility_branch_and_bound(scene.filter, table);
  EXPECT_EQ(jcbb.landmark_of_reading, scene.truth);
  EXPECT_EQ(jcbb.pairings, 4);
  EXPECT_TRUE(jcbb.complete);
  EXPECT_TRUE(jointly_compatible(scene.filter, table, jcbb, 0.9999));
  // The incremental joint distance is the one computed from scratch.
  EXPECT_NEAR(jcbb.distance_squared, joint_distance_squared(scene.filter, table, jcbb),
              1e-9 * jcbb.distance_squared);
  // The common shift costs one 1 m / 0.4 m deviation once, about 6, not four times.
  EXPECT_LT(jcbb.distance_squared, chi_square_quantile(0.99, 8.0));
  // Dispatch.
  EXPECT_EQ(associate(scene.filter, table, AssociationMethod::kJcbb).landmark_of_reading,
            scene.truth);
  EXPECT_EQ(
      associate(scene.filter, table, AssociationMethod::kNearestNeighbour).landmark_of_reading,
      nn.landmark_of_reading);
}

TEST(Jcbb, TwoCloseLandmarksSwappedByAHeadingError) {
  // Two landmarks 0.6 m apart at 10 m, side by side across the line of sight; the
  // heading estimate is off by 0.06 rad (3.4 deg, 0.6 m at 10 m). A third landmark
  // at 8 m on the other side shows the rotation too.
  Scene scene(Vector3d(0, 0, 0), Vector3d(0.05, 0.05, 0.05));
  scene.add_landmark(1, Vector2d(10, 0.0), 0.05);
  scene.add_landmark(2, Vector2d(10, 0.6), 0.05);
  scene.add_landmark(3, Vector2d(0, -8), 0.05);
  const Vector3d truth(0, 0, -0.06);
  scene.read(truth, Vector2d(10, 0.0));
  scene.read(truth, Vector2d(0, -8));
  const CompatibilityTable table = scene.table();
  ASSERT_EQ(table.candidates[0].size(), 2u);
  EXPECT_EQ(table.candidates[0][0].landmark, 2);  // rotated onto the neighbour
  EXPECT_EQ(nearest_neighbour(table).landmark_of_reading, (std::vector<LandmarkId>{2, 3}));
  const Association jcbb = joint_compatibility_branch_and_bound(scene.filter, table);
  EXPECT_EQ(jcbb.landmark_of_reading, (std::vector<LandmarkId>{1, 3}));
}

TEST(Jcbb, MaximisesPairingsThenMinimisesJointDistance) {
  // With a well-known pose, reading 0 is compatible with landmark 1 or 2; reading 1
  // only with 2. Pairing 0 with 2 (its nearest) forbids pairing 1: JCBB takes the
  // hypothesis with both.
  Scene scene(Vector3d(0, 0, 0), Vector3d(0.01, 0.01, 0.001));
  scene.add_landmark(1, Vector2d(5, 0.0), 0.1);
  scene.add_landmark(2, Vector2d(5, 0.3), 0.1);
  scene.read(Vector3d(0, 0, 0), Vector2d(5, 0.2));
  scene.read(Vector3d(0, 0, 0), Vector2d(5, 0.5));
  const CompatibilityTable table = scene.table();
  ASSERT_EQ(table.candidates[0].size(), 2u);
  ASSERT_EQ(table.candidates[0][0].landmark, 2);
  ASSERT_EQ(table.candidates[1].size(), 1u);
  const Association jcbb = joint_compatibility_branch_and_bound(scene.filter, table);
  EXPECT_EQ(jcbb.landmark_of_reading, (std::vector<LandmarkId>{1, 2}));
  // A reading with no candidate stays unpaired and costs nothing.
  scene.read(Vector3d(0, 0, 0), Vector2d(-3, 3));
  const Association more = joint_compatibility_branch_and_bound(scene.filter, scene.table());
  EXPECT_EQ(more.landmark_of_reading, (std::vector<LandmarkId>{1, 2, kNoLandmark}));
  // Nothing to associate.
  const Association empty =
      joint_compatibility_branch_and_bound(scene.filter, CompatibilityTable{});
  EXPECT_EQ(empty.pairings, 0);
  EXPECT_TRUE(empty.landmark_of_reading.empty());
}

// ---------------------------------------------------------------------------
// JCBB against brute force, and the node cap.

// A random cluttered scene: landmarks in a 6 m patch 8 m ahead, an uncertain pose
// off its estimate, readings of some landmarks plus clutter.
Scene random_scene(std::mt19937_64& rng, int landmarks, int seen, int clutter) {
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  const Vector3d sigma(0.3, 0.3, 0.03);
  Scene scene(Vector3d(0, 0, 0), sigma);
  std::vector<Vector2d> truth;
  for (int i = 0; i < landmarks; ++i) {
    const Vector2d p(8.0 + 3.0 * uniform(rng), 3.0 * uniform(rng));
    truth.push_back(p + 0.05 * Vector2d(normal(rng), normal(rng)));
    scene.add_landmark(i, p, 0.05);
  }
  const Vector3d true_pose(sigma.x() * normal(rng), sigma.y() * normal(rng),
                           sigma.z() * normal(rng));
  for (int i = 0; i < seen; ++i) {
    Vector2d z = scene.sensor.observe(true_pose, truth[static_cast<std::size_t>(i)]);
    z += Vector2d(0.1 * normal(rng), 0.01 * normal(rng));
    scene.readings.push_back(z);
  }
  for (int i = 0; i < clutter; ++i) {
    scene.readings.push_back(Vector2d(8.0 + 3.0 * uniform(rng), 0.35 * uniform(rng)));
  }
  std::shuffle(scene.readings.begin(), scene.readings.end(), rng);
  return scene;
}

struct Exhaustive {
  int pairings = -1;
  double d2 = std::numeric_limits<double>::infinity();
};

// Every one-to-one hypothesis over the candidates whose full joint test passes.
Exhaustive exhaustive(const Scene& scene, const CompatibilityTable& table, double probability) {
  Exhaustive best;
  Association h = empty_association(table);
  std::vector<LandmarkId> used;
  std::function<void(std::size_t)> visit = [&](std::size_t i) {
    if (i == table.reading_count()) {
      if (h.pairings < best.pairings) return;
      const double d2 = joint_distance_squared(scene.filter, table, h);
      const double dof = 2.0 * h.pairings;
      if (h.pairings > 0 && d2 > chi_square_quantile(probability, dof)) return;
      if (h.pairings > best.pairings || d2 < best.d2) best = {h.pairings, d2};
      return;
    }
    visit(i + 1);
    for (std::size_t c = 0; c < table.candidates[i].size(); ++c) {
      const LandmarkId id = table.candidates[i][c].landmark;
      if (std::find(used.begin(), used.end(), id) != used.end()) continue;
      used.push_back(id);
      h.candidate_of_reading[i] = static_cast<int>(c);
      h.landmark_of_reading[i] = id;
      ++h.pairings;
      visit(i + 1);
      --h.pairings;
      h.candidate_of_reading[i] = -1;
      h.landmark_of_reading[i] = kNoLandmark;
      used.pop_back();
    }
  };
  visit(0);
  return best;
}

TEST(Jcbb, MatchesExhaustiveSearchOnRandomScenes) {
  std::mt19937_64 rng(7);
  int trials = 0, same_pairings_plain = 0, same_pairings_look_ahead = 0, same_d2 = 0;
  int same_d2_ties = 0;
  int look_ahead_differs = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const Scene scene = random_scene(rng, 9, 5, 2);
    const CompatibilityTable table = scene.table();
    const Exhaustive truth = exhaustive(scene, table, 0.9999);
    JcbbOptions plain;
    plain.look_ahead = false;
    plain.max_nodes = 0;
    JcbbOptions ahead;
    ahead.max_nodes = 0;
    ahead.look_ahead = true;
    JcbbOptions ties = plain;
    ties.exhaustive_ties = true;
    const Association a = joint_compatibility_branch_and_bound(scene.filter, table, plain);
    const Association b = joint_compatibility_branch_and_bound(scene.filter, table, ahead);
    const Association t = joint_compatibility_branch_and_bound(scene.filter, table, ties);
    ++trials;
    for (const Association* x : {&a, &b, &t}) {
      // Always a jointly compatible, one-to-one hypothesis, never more pairings
      // than the exhaustive optimum, its distance as computed from scratch.
      ASSERT_TRUE(jointly_compatible(scene.filter, table, *x, 0.9999));
      ASSERT_LE(x->pairings, truth.pairings);
      ASSERT_TRUE(x->complete);
      ASSERT_NEAR(x->distance_squared, joint_distance_squared(scene.filter, table, *x), 1e-7);
      std::vector<LandmarkId> ids;
      for (const LandmarkId id : x->landmark_of_reading) {
        if (id != kNoLandmark) ids.push_back(id);
      }
      std::sort(ids.begin(), ids.end());
      ASSERT_EQ(std::adjacent_find(ids.begin(), ids.end()), ids.end());
    }
    same_pairings_plain += a.pairings == truth.pairings ? 1 : 0;
    same_pairings_look_ahead += b.pairings == truth.pairings ? 1 : 0;
    same_d2 += a.pairings == truth.pairings && a.distance_squared <= truth.d2 + 1e-9 ? 1 : 0;
    same_d2_ties += t.pairings == truth.pairings && t.distance_squared <= truth.d2 + 1e-9 ? 1 : 0;
    EXPECT_GE(t.pairings, a.pairings);
    look_ahead_differs += a.landmark_of_reading != b.landmark_of_reading ? 1 : 0;
  }
  RecordProperty("same_pairings_plain", same_pairings_plain);
  RecordProperty("same_pairings_look_ahead", same_pairings_look_ahead);
  RecordProperty("same_d2", same_d2);
  RecordProperty("same_d2_exhaustive_ties", same_d2_ties);
  RecordProperty("look_ahead_differs", look_ahead_differs);
  std::printf(
      "of %d: pairings optimal %d (plain) %d (look-ahead); lowest distance %d (plain) "
      "%d (exhaustive ties); look-ahead differs %d\n",
      trials, same_pairings_plain, same_pairings_look_ahead, same_d2, same_d2_ties,
      look_ahead_differs);
  // The paper's search tests each prefix of a hypothesis against the threshold for
  // its own dof, so in rare scenes the largest jointly compatible set has a prefix
  // that fails; and its "unpaired" branch is only explored when it can add pairings,
  // so ties are broken among the hypotheses visited. Measured on these 200 scenes:
  // pairings optimal in 196 (both variants), the lowest distance too in 157 with the
  // paper's rule and in 196 with exhaustive ties; the look-ahead changed 1 answer.
  // The bounds leave a couple of scenes' slack and fail if a bound or the
  // incremental test goes wrong (either makes the misses jump by tens).
  EXPECT_GE(same_pairings_plain, trials * 97 / 100);
  EXPECT_GE(same_pairings_look_ahead, trials * 97 / 100);
  EXPECT_GE(same_d2, trials * 75 / 100);
  EXPECT_GE(same_d2_ties, trials * 97 / 100);
  EXPECT_LE(look_ahead_differs, trials * 2 / 100);
}

TEST(Jcbb, NodeCapStopsACrowdedSearchAndFallsBackToTheFirstDescent) {
  // 16 landmarks in a 6 m patch, 14 readings of them and 4 of clutter, a pose
  // uncertain enough that each reading has several candidates.
  std::mt19937_64 rng(11);
  const Scene scene = random_scene(rng, 16, 14, 4);
  const CompatibilityTable table = scene.table();
  std::size_t candidates = 0;
  for (const auto& list : table.candidates) candidates += list.size();
  ASSERT_GT(candidates, 2 * table.reading_count());  // a crowded scan

  JcbbOptions uncapped;
  uncapped.max_nodes = 0;
  const Association full = joint_compatibility_branch_and_bound(scene.filter, table, uncapped);
  EXPECT_TRUE(full.complete);
  std::printf("crowded scene: %zu readings, %zu candidates, %zu nodes uncapped\n",
              table.reading_count(), candidates, full.nodes);
  ASSERT_GT(full.nodes, 100u);  // the case is not trivial

  JcbbOptions capped;
  capped.max_nodes = full.nodes / 3;
  const Association cut = joint_compatibility_branch_and_bound(scene.filter, table, capped);
  EXPECT_FALSE(cut.complete);
  EXPECT_LE(cut.nodes, capped.max_nodes + 1);
  EXPECT_TRUE(jointly_compatible(scene.filter, table, cut, 0.9999));
  EXPECT_LE(cut.pairings, full.pairings);

  // A cap of one node still completes the first descent: the sequential-
  // compatibility NN (fewest candidates first, each reading its nearest free
  // candidate that keeps the hypothesis jointly compatible).
  JcbbOptions one;
  one.max_nodes = 1;
  const Association first = joint_compatibility_branch_and_bound(scene.filter, table, one);
  EXPECT_FALSE(first.complete);
  EXPECT_EQ(first.nodes,
            static_cast<std::size_t>(std::count_if(table.candidates.begin(), table.candidates.end(),
                                                   [](const auto& l) { return !l.empty(); })) +
                1);
  std::vector<std::size_t> order;
  for (std::size_t i = 0; i < table.reading_count(); ++i) {
    if (table.has_candidate(i)) order.push_back(i);
  }
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return table.candidates[a].size() < table.candidates[b].size();
  });
  Association scnn = empty_association(table);
  std::vector<LandmarkId> used;
  for (const std::size_t i : order) {
    for (std::size_t c = 0; c < table.candidates[i].size(); ++c) {
      const LandmarkId id = table.candidates[i][c].landmark;
      if (std::find(used.begin(), used.end(), id) != used.end()) continue;
      scnn.candidate_of_reading[i] = static_cast<int>(c);
      scnn.landmark_of_reading[i] = id;
      ++scnn.pairings;
      if (jointly_compatible(scene.filter, table, scnn, 0.9999)) {
        used.push_back(id);
        break;
      }
      scnn.candidate_of_reading[i] = -1;
      scnn.landmark_of_reading[i] = kNoLandmark;
      --scnn.pairings;
    }
  }
  EXPECT_EQ(first.landmark_of_reading, scnn.landmark_of_reading);
  // More nodes never give a worse answer than the fall-back.
  EXPECT_GE(cut.pairings, first.pairings);
  EXPECT_GE(full.pairings, cut.pairings);
}

}  // namespace
}  // namespace ekfslam::association

namespace ekfslam {
namespace {

// k_best_associations against brute force on a hand-built table: three readings, two
// of them competing for landmark 7, every alternative's cost written out.
TEST(KBestAssociations, CheapestFirstOneToOneAndCapped) {
  using association::Candidate;
  association::CompatibilityTable table;
  const auto candidate = [](LandmarkId id, double d2, double variance) {
    Candidate c;
    c.landmark = id;
    c.distance_squared = d2;
    c.S = Eigen::Matrix2d::Identity() * variance;
    return c;
  };
  table.candidates = {{candidate(7, 1.0, 1.0), candidate(8, 2.0, 1.0)},
                      {candidate(7, 0.5, 1.0)},
                      {candidate(9, 40.0, std::exp(1.0))}};  // beyond the cap; ln det S = 2
  const std::vector<double> no_landmark = {10.0, 10.0, 30.0};
  const double cap = 13.8;
  const auto best = association::k_best_associations(table, no_landmark, cap, 100);
  // Readings 0 and 1: 3 x 2 choices minus the one giving landmark 7 to both; reading 2: 2.
  ASSERT_EQ(best.size(), 10U);
  for (std::size_t i = 1; i < best.size(); ++i) EXPECT_LE(best[i - 1].cost, best[i].cost);
  // Cheapest: reading 0 -> 8 (2), reading 1 -> 7 (0.5), reading 2 -> 9 at the cap (13.8 + 2).
  EXPECT_EQ(best[0].association.landmark_of_reading, (std::vector<LandmarkId>{8, 7, 9}));
  EXPECT_NEAR(best[0].cost, 2.0 + 0.5 + cap + 2.0, 1e-12);
  EXPECT_EQ(best[0].association.pairings, 3);
  // Next: reading 0 new (10), reading 1 -> 7 (0.5), then 7 / new (11), 8 / new (12).
  EXPECT_EQ(best[1].association.landmark_of_reading, (std::vector<LandmarkId>{association::kNoLandmark, 7, 9}));
  EXPECT_NEAR(best[1].cost, 10.0 + 0.5 + cap + 2.0, 1e-12);
  EXPECT_EQ(best[2].association.landmark_of_reading, (std::vector<LandmarkId>{7, association::kNoLandmark, 9}));
  for (const auto& a : best) {
    const auto& ids = a.association.landmark_of_reading;
    EXPECT_FALSE(ids[0] == 7 && ids[1] == 7);
  }
  // The filter admits only associations leaving reading 2 unpaired; keep caps the count.
  const auto filtered = association::k_best_associations(
      table, no_landmark, cap, 2,
      [](const association::Association& a) { return a.landmark_of_reading[2] == association::kNoLandmark; });
  ASSERT_EQ(filtered.size(), 2U);
  EXPECT_EQ(filtered[0].association.landmark_of_reading,
            (std::vector<LandmarkId>{8, 7, association::kNoLandmark}));
  EXPECT_NEAR(filtered[0].cost, 2.0 + 0.5 + 30.0, 1e-12);
  // Bad input.
  EXPECT_THROW(association::k_best_associations(table, {1.0}, cap, 1), std::invalid_argument);
  EXPECT_THROW(association::k_best_associations(table, no_landmark, cap, 100, {}, 5), std::invalid_argument);  // 10 leaves

  // The caller's own pairing costs: making 0 -> 7 the cheapest option of reading 0 turns
  // the best association into 7 / new / new (reading 1 loses landmark 7).
  const std::vector<std::vector<double>> costs = {{-10.0, 2.0}, {0.5}, {cap + 2.0}};
  const auto own = association::k_best_associations(table, costs, no_landmark, 3);
  ASSERT_EQ(own.size(), 3U);
  EXPECT_EQ(own[0].association.landmark_of_reading, (std::vector<LandmarkId>{7, association::kNoLandmark, 9}));
  EXPECT_NEAR(own[0].cost, -10.0 + 10.0 + cap + 2.0, 1e-12);
  EXPECT_THROW(association::k_best_associations(table, {{1.0}, {0.5}, {1.0}}, no_landmark, 1), std::invalid_argument);
  EXPECT_THROW(association::k_best_associations(table, {{1.0, 2.0}}, no_landmark, 1), std::invalid_argument);
}

// The joint likelihood of a scan's assignment: the stacked innovation's own Gaussian,
// so a pose error shared by the readings counts once. Checked against a hand-stacked
// computation, against the one-reading sum when nothing is shared, and on two close
// landmarks seen from a shifted pose, where it tells a swap from a common offset.
TEST(JointAssociationCost, StackedGaussianSharedPoseErrorCountsOnce) {
  using namespace association;
  const auto assignment = [](const CompatibilityTable& table, const std::vector<LandmarkId>& ids) {
    Association a = empty_association(table);
    for (std::size_t k = 0; k < ids.size(); ++k) {
      for (std::size_t c = 0; c < table.candidates[k].size(); ++c) {
        if (table.candidates[k][c].landmark != ids[k]) continue;
        a.landmark_of_reading[k] = ids[k];
        a.candidate_of_reading[k] = static_cast<int>(c);
        ++a.pairings;
      }
    }
    return a;
  };
  const auto one_reading_costs = [](const CompatibilityTable& table, double cap) {
    std::vector<std::vector<double>> costs(table.reading_count());
    for (std::size_t k = 0; k < table.reading_count(); ++k) {
      for (const Candidate& c : table.candidates[k]) costs[k].push_back(pairing_cost(c.distance_squared, c.S, cap));
    }
    return costs;
  };
  const auto one_reading_sum = [](const CompatibilityTable& table, const Association& a,
                                  const std::vector<std::vector<double>>& costs) {
    double sum = 0.0;
    for (std::size_t k = 0; k < table.reading_count(); ++k) sum += costs[k][static_cast<std::size_t>(a.candidate_of_reading[k])];
    return sum;
  };
  const double cap = 1e9;
  // A landmark 0.4 m beside another at 10 m; the estimate is 0.2 m off across the line
  // of sight, within its 0.3 m sigma.
  Scene scene(Vector3d(0, 0, 0), Vector3d(0.3, 0.3, 0.01));
  scene.add_landmark(1, Vector2d(10, 0.0), 0.02);
  scene.add_landmark(2, Vector2d(10, 0.4), 0.02);
  const Vector3d truth(0, -0.2, 0);
  scene.read(truth, Vector2d(10, 0.0));
  scene.read(truth, Vector2d(10, 0.4));
  CompatibilityOptions options;
  options.gate_probability = 1.0 - 1e-12;
  const CompatibilityTable table = scene.table(options);
  ASSERT_EQ(table.candidates[0].size(), 2U);
  ASSERT_EQ(table.candidates[1].size(), 2U);
  const auto costs = one_reading_costs(table, cap);
  const std::vector<double> no_landmark(2, 100.0);
  const Association right = assignment(table, {1, 2});
  const Association swapped = assignment(table, {2, 1});
  const double joint_right = joint_association_cost(scene.filter, table, right, costs, no_landmark, cap);
  const double joint_swapped = joint_association_cost(scene.filter, table, swapped, costs, no_landmark, cap);
  // By hand: the stacked observation's Gaussian.
  const LinearizedObservation stacked = stack_pairings(table, right);
  const MatrixXd S = scene.filter.innovation_covariance(stacked);
  EXPECT_NEAR(joint_right, stacked.innovation.dot(S.ldlt().solve(stacked.innovation)) + std::log(S.determinant()), 1e-9);
  // Both readings say "0.2 m to the left": once jointly, twice summed. The swap's
  // opposite innovations are not a common offset, so jointly it costs more than
  // summed; the joint preference for the right labels is the larger.
  const double sum_right = one_reading_sum(table, right, costs);
  const double sum_swapped = one_reading_sum(table, swapped, costs);
  EXPECT_LT(joint_right, joint_swapped);
  EXPECT_GT(joint_swapped - joint_right, sum_swapped - sum_right + 1.0);
  std::printf("right / swapped: joint %.2f / %.2f, one-reading sum %.2f / %.2f\n", joint_right, joint_swapped,
              sum_right, sum_swapped);
  // One reading unpaired: its no-landmark cost plus the other's own Gaussian.
  Association one = right;
  one.landmark_of_reading[1] = kNoLandmark;
  one.candidate_of_reading[1] = -1;
  one.pairings = 1;
  EXPECT_NEAR(joint_association_cost(scene.filter, table, one, costs, no_landmark, cap), 100.0 + costs[0][static_cast<std::size_t>(right.candidate_of_reading[0])], 1e-9);
  // Beyond the cap a pairing keeps its one-reading cost.
  const double tiny_cap = 1e-6;
  const auto capped = one_reading_costs(table, tiny_cap);
  EXPECT_NEAR(joint_association_cost(scene.filter, table, right, capped, no_landmark, tiny_cap),
              one_reading_sum(table, right, capped), 1e-9);
  // An added noise block enters S.
  const auto extra = [](std::size_t, const Candidate&) -> MatrixXd { return Matrix2d::Identity() * 0.01; };
  MatrixXd S_extra = S;
  S_extra += MatrixXd::Identity(4, 4) * 0.01;
  EXPECT_NEAR(joint_association_cost(scene.filter, table, right, costs, no_landmark, cap, extra),
              stacked.innovation.dot(S_extra.ldlt().solve(stacked.innovation)) + std::log(S_extra.determinant()), 1e-9);

  // Nothing shared (a pose known exactly, independent landmarks): the joint cost is the sum.
  Scene independent(Vector3d(0, 0, 0), Vector3d(0, 0, 0));
  independent.add_landmark(1, Vector2d(10, 0.0), 0.02);
  independent.add_landmark(2, Vector2d(10, 0.4), 0.02);
  independent.read(truth, Vector2d(10, 0.0));
  independent.read(truth, Vector2d(10, 0.4));
  const CompatibilityTable table2 = independent.table(options);
  const auto costs2 = one_reading_costs(table2, cap);
  const Association right2 = assignment(table2, {1, 2});
  ASSERT_EQ(right2.pairings, 2);
  EXPECT_NEAR(joint_association_cost(independent.filter, table2, right2, costs2, no_landmark, cap),
              one_reading_sum(table2, right2, costs2), 1e-6);
  // Bad input.
  EXPECT_THROW(joint_association_cost(scene.filter, table, right, costs, {1.0}, cap), std::invalid_argument);
  EXPECT_THROW(joint_association_cost(scene.filter, table, right, std::vector<std::vector<double>>(2), no_landmark, cap),
               std::invalid_argument);
}

}  // namespace
}  // namespace ekfslam
