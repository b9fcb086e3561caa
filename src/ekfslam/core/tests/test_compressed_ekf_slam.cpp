// The compressed EKF run side by side with the full EkfSlam: random sequences of
// predictions, augmentations, updates inside and outside the active set, removals,
// flushes and reads, and a 2D range-bearing simulation. Both must agree to rounding
// at every step, whatever the active-set policy.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/core/compressed_ekf_slam.hpp"
#include "ekfslam/core/ekf_slam.hpp"
#include "ekfslam/models/range_bearing_2d.hpp"
#include "ekfslam/models/unicycle.hpp"
#include "ekfslam/sim/world2d.hpp"

namespace ekfslam {
namespace {

using Eigen::Index;
using Eigen::MatrixXd;
using Eigen::VectorXd;

constexpr double kTolerance = 1e-9;

MatrixXd random_matrix(Index r, Index c, std::mt19937& rng) {
  std::normal_distribution<double> normal;
  MatrixXd A(r, c);
  for (Index i = 0; i < A.size(); ++i) A.data()[i] = normal(rng);
  return A;
}

MatrixXd random_spd(Index n, std::mt19937& rng) {
  const MatrixXd A = random_matrix(n, n, rng);
  return A * A.transpose() / static_cast<double>(n) + 0.1 * MatrixXd::Identity(n, n);
}

// Largest |difference| of two covariance blocks on the scale of the reference's
// standard deviations: |dP_ij| / sqrt(P_ii P_jj) (a correlation-scale error), with
// the diagonals of the whole reference covariance.
double covariance_error(const MatrixXd& expected, const MatrixXd& actual, const VectorXd& sd_rows,
                        const VectorXd& sd_cols) {
  if (expected.rows() != actual.rows() || expected.cols() != actual.cols()) return INFINITY;
  double worst = 0.0;
  for (Index j = 0; j < expected.cols(); ++j) {
    for (Index i = 0; i < expected.rows(); ++i) {
      const double scale = std::max(sd_rows(i) * sd_cols(j), 1e-300);
      worst = std::max(worst, std::abs(expected(i, j) - actual(i, j)) / scale);
    }
  }
  return worst;
}

double mean_error(const VectorXd& expected, const VectorXd& actual, const VectorXd& sd) {
  if (expected.size() != actual.size()) return INFINITY;
  double worst = 0.0;
  for (Index i = 0; i < expected.size(); ++i) {
    worst = std::max(worst, std::abs(expected(i) - actual(i)) / (std::abs(expected(i)) + sd(i)));
  }
  return worst;
}

struct Agreement {
  double mean = 0.0;
  double covariance = 0.0;
  double reads = 0.0;
  void merge(const Agreement& o) {
    mean = std::max(mean, o.mean);
    covariance = std::max(covariance, o.covariance);
    reads = std::max(reads, o.reads);
  }
};

// Whole-state agreement; the compressed filter is read through const methods only.
Agreement compare_state(const EkfSlam& full, const CompressedEkfSlam& compressed) {
  Agreement a;
  EXPECT_EQ(full.dim(), compressed.dim());
  EXPECT_EQ(full.landmark_count(), compressed.landmark_count());
  for (std::size_t k = 0; k < full.landmarks().size() && k < compressed.landmarks().size(); ++k) {
    EXPECT_EQ(full.landmarks()[k].id, compressed.landmarks()[k].id);
    EXPECT_EQ(full.landmarks()[k].offset, compressed.landmarks()[k].offset);
  }
  const MatrixXd P = full.covariance();
  const VectorXd sd = P.diagonal().cwiseSqrt();
  a.covariance = covariance_error(P, compressed.covariance(), sd, sd);
  a.mean = mean_error(full.mean(), compressed.mean(), sd);
  return a;
}

LinearizedObservation random_observation(const EkfSlam& full, std::mt19937& rng) {
  std::uniform_int_distribution<int> kind(0, 9);
  const int k = kind(rng);
  const auto& slots = full.landmarks();
  std::uniform_int_distribution<std::size_t> pick(0, slots.size() - 1);
  LinearizedObservation obs;
  const Index m = k == 9 ? 3 : 2;
  obs.innovation = 0.3 * random_matrix(m, 1, rng);
  obs.R = random_spd(m, rng);
  if (k < 7 || slots.size() < 2) {  // platform + one landmark, as a range-bearing reading
    const auto& s = slots[pick(rng)];
    obs.H = {{0, 0, random_matrix(m, 3, rng)}, {0, s.offset, random_matrix(m, s.dim, rng)}};
  } else if (k == 7) {  // one landmark alone (e.g. a GPS-referenced beacon)
    const auto& s = slots[pick(rng)];
    obs.H = {{0, s.offset, random_matrix(m, s.dim, rng)}};
  } else {  // platform and two landmarks (a relative observation)
    const auto& s1 = slots[pick(rng)];
    const auto& s2 = slots[pick(rng)];
    obs.H = {{0, 0, random_matrix(m, 3, rng)},
             {0, s1.offset, random_matrix(m, s1.dim, rng)},
             {0, s2.offset, random_matrix(m, s2.dim, rng)}};
  }
  return obs;
}

// Reads of random blocks through both filters; the compressed one must not flush.
double compare_reads(const EkfSlam& full, const CompressedEkfSlam& compressed, std::mt19937& rng) {
  const std::size_t flushes = compressed.statistics().flushes;
  const std::vector<LandmarkId> active = compressed.active_landmarks();
  const MatrixXd P = full.covariance();
  const VectorXd sd = P.diagonal().cwiseSqrt();
  const Index n = full.dim();
  double worst = 0.0;
  std::uniform_int_distribution<Index> index(0, n - 1);
  for (int t = 0; t < 4; ++t) {
    const Index r = index(rng), c = index(rng);
    const Index rows = std::min<Index>(1 + index(rng) % 5, n - r);
    const Index cols = std::min<Index>(1 + index(rng) % 5, n - c);
    worst = std::max(worst, covariance_error(full.covariance_block(r, c, rows, cols),
                                             compressed.covariance_block(r, c, rows, cols),
                                             sd.segment(r, rows), sd.segment(c, cols)));
  }
  const Index c = index(rng);
  const Index cols = std::min<Index>(3, n - c);
  worst = std::max(worst, covariance_error(full.covariance_columns(c, cols),
                                           compressed.covariance_columns(c, cols), sd,
                                           sd.segment(c, cols)));
  if (full.landmark_count() > 0) {
    for (int t = 0; t < 3; ++t) {
      std::uniform_int_distribution<std::size_t> pick(0, full.landmark_count() - 1);
      const LandmarkSlot& s = full.landmarks()[pick(rng)];
      const VectorXd lsd = sd.segment(s.offset, s.dim);
      // (Against the assembled P: EkfSlam::landmark_covariance returns the raw block of
      // its storage, whose upper triangle is stale after updates.)
      worst = std::max(worst, covariance_error(P.block(s.offset, s.offset, s.dim, s.dim),
                                               compressed.landmark_covariance(s.id), lsd, lsd));
      worst = std::max(worst, mean_error(full.landmark_mean(s.id), compressed.landmark_mean(s.id),
                                         lsd));
    }
    const LinearizedObservation obs = random_observation(full, rng);
    const MatrixXd S = full.innovation_covariance(obs);
    const VectorXd ssd = S.diagonal().cwiseSqrt();
    worst = std::max(worst, covariance_error(S, compressed.innovation_covariance(obs), ssd, ssd));
    const double d_full = full.mahalanobis_squared(obs);
    worst = std::max(worst, std::abs(d_full - compressed.mahalanobis_squared(obs)) / (1.0 + d_full));
    const PreparedUpdate pf = full.prepare_update(obs);
    const PreparedUpdate pc = compressed.prepare_update(obs);
    worst = std::max(worst, std::abs(pf.mahalanobis_squared - pc.mahalanobis_squared) /
                                (1.0 + pf.mahalanobis_squared));
  }
  EXPECT_EQ(compressed.statistics().flushes, flushes) << "a read flushed";
  EXPECT_EQ(compressed.active_landmarks(), active) << "a read changed the active set";
  return worst;
}

struct SequenceCase {
  const char* name;
  unsigned seed;
  CompressedEkfOptions options;
};

Agreement run_random_sequence(const SequenceCase& c, int steps, CompressedEkfStatistics* stats) {
  std::mt19937 rng(c.seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  EkfSlam full(3);
  CompressedEkfSlam compressed(3, c.options);
  const VectorXd x0 = random_matrix(3, 1, rng);
  const MatrixXd P0 = random_spd(3, rng);
  full.set_platform(x0, P0);
  compressed.set_platform(x0, P0);
  LandmarkId next_id = 10;
  Agreement worst;
  for (int step = 0; step < steps; ++step) {
    const double u = unit(rng);
    const std::size_t count = full.landmark_count();
    const char* op = "";
    if (count < 3 || (u < 0.14 && count < 28)) {
      op = "add";
      // Add: usually from the platform; sometimes also from an existing landmark
      // (active or not), which needs its true cross-covariance with everything.
      const Index d = unit(rng) < 0.75 ? 2 : 3;
      const VectorXd mean = 3.0 * random_matrix(d, 1, rng);
      std::vector<JacobianBlock> G_x = {{0, 0, random_matrix(d, 3, rng)}};
      if (count > 0 && unit(rng) < 0.25) {
        std::uniform_int_distribution<std::size_t> pick(0, count - 1);
        const LandmarkSlot& s = full.landmarks()[pick(rng)];
        G_x.push_back({0, s.offset, 0.5 * random_matrix(d, s.dim, rng)});
      }
      const MatrixXd G_z = random_matrix(d, d, rng);
      const MatrixXd R = random_spd(d, rng);
      full.add_landmark(next_id, mean, G_x, G_z, R);
      compressed.add_landmark(next_id, mean, G_x, G_z, R);
      ++next_id;
    } else if (u < 0.34) {
      op = "predict";
      const VectorXd x = full.platform_mean() + 0.2 * random_matrix(3, 1, rng);
      const MatrixXd F = MatrixXd::Identity(3, 3) + 0.1 * random_matrix(3, 3, rng);
      const MatrixXd Q = 0.05 * random_spd(3, rng);
      full.predict(x, F, Q);
      compressed.predict(x, F, Q);
    } else if (u < 0.70) {
      op = "update";
      const LinearizedObservation obs = random_observation(full, rng);
      const double v = unit(rng);
      if (v < 0.15) {
        full.update(obs, CovarianceUpdateForm::kJoseph);
        compressed.update(obs, CovarianceUpdateForm::kJoseph);
      } else if (v < 0.35) {
        const auto a = full.update_gated(obs, 0.9);
        const auto b = compressed.update_gated(obs, 0.9);
        EXPECT_EQ(a.has_value(), b.has_value());
      } else if (v < 0.45) {
        const PreparedUpdate pf = full.prepare_update(obs);
        const PreparedUpdate pc = compressed.prepare_update(obs);
        EXPECT_NEAR(pf.mahalanobis_squared, pc.mahalanobis_squared,
                    1e-9 * (1.0 + pf.mahalanobis_squared));
        full.apply_update(pf);
        compressed.apply_update(pc);
      } else if (v < 0.55) {
        const LinearizedObservation batch =
            stack_observations({obs, random_observation(full, rng)});
        full.update(batch);
        compressed.update(batch);
      } else {
        full.update(obs);
        compressed.update(obs);
      }
    } else if (u < 0.78) {
      std::uniform_int_distribution<std::size_t> pick(0, count - 1);
      op = "remove";
      // Prefer active landmarks half of the time, to exercise ghosts.
      LandmarkId id = full.landmarks()[pick(rng)].id;
      const auto active = compressed.active_landmarks();
      if (!active.empty() && unit(rng) < 0.5) {
        id = active[std::uniform_int_distribution<std::size_t>(0, active.size() - 1)(rng)];
      }
      full.remove_landmark(id);
      compressed.remove_landmark(id);
    } else if (u < 0.88) {
      op = "reads";
      worst.reads = std::max(worst.reads, compare_reads(full, compressed, rng));
    } else if (u < 0.91) {
      op = "flush";
      compressed.flush();
      EXPECT_EQ(compressed.compressed_dim(), compressed.active_dim());  // z restarts as A
    } else if (u < 0.94) {
      op = "set_active";
      std::vector<LandmarkId> ids;
      for (const auto& s : full.landmarks()) {
        if (unit(rng) < 0.3) ids.push_back(s.id);
      }
      compressed.set_active_landmarks(ids);
      std::vector<LandmarkId> got = compressed.active_landmarks();
      std::sort(got.begin(), got.end());
      std::sort(ids.begin(), ids.end());
      EXPECT_EQ(got, ids);
    } else if (u < 0.96) {
      std::uniform_int_distribution<std::size_t> pick(0, count - 1);
      op = "activate";
      const LandmarkId id = full.landmarks()[pick(rng)].id;
      compressed.activate(id);
      EXPECT_TRUE(compressed.is_active(id));
    } else if (u < 0.98) {
      op = "set_mean_entry";
      // Overwrite a mean entry (a heading wrap, or a landmark entry of B).
      const Index i = std::uniform_int_distribution<Index>(0, full.dim() - 1)(rng);
      const double value = full.mean()(i) + 0.01;
      full.set_mean_entry(i, value);
      compressed.set_mean_entry(i, value);
    } else {
      op = "set_platform";
      const VectorXd x = random_matrix(3, 1, rng);
      const MatrixXd P = random_spd(3, rng);
      full.set_platform(x, P);
      compressed.set_platform(x, P);
    }
    const Agreement a = compare_state(full, compressed);
    if (std::getenv("CEKF_DEBUG")) std::printf("step %d %s flushes %zu joins %zu nk %ld err %.1e\n", step, op, compressed.statistics().flushes, compressed.statistics().joins, static_cast<long>(compressed.active_dim()), a.covariance);
    EXPECT_LT(a.mean, kTolerance) << c.name << " step " << step << " after " << op;
    EXPECT_LT(a.covariance, kTolerance) << c.name << " step " << step << " after " << op;
    worst.merge(a);
    if (a.mean >= kTolerance || a.covariance >= kTolerance) break;
  }
  // And after a final flush the stored state is the full EKF's.
  compressed.flush();
  const Agreement a = compare_state(full, compressed);
  EXPECT_LT(a.mean, kTolerance);
  EXPECT_LT(a.covariance, kTolerance);
  worst.merge(a);
  EXPECT_LT(worst.reads, kTolerance) << c.name;
  if (stats) *stats = compressed.statistics();
  return worst;
}

CompressedEkfOptions automatic(std::size_t max_active, std::size_t keep) {
  CompressedEkfOptions o;
  o.max_active_landmarks = max_active;
  o.keep_recent_landmarks = keep;
  return o;
}

CompressedEkfOptions manual() {
  CompressedEkfOptions o;
  o.policy = ActiveSetPolicy::kManual;
  return o;
}

CompressedEkfOptions paper() {
  CompressedEkfOptions o = automatic(8, 4);
  o.flush_on_outside_update = true;
  return o;
}

TEST(CompressedEkfSlam, RandomSequencesAgreeWithFullEkf) {
  const SequenceCase cases[] = {
      {"automatic 6/3", 1, automatic(6, 3)},  {"automatic 6/3", 2, automatic(6, 3)},
      {"automatic 12/6", 3, automatic(12, 6)}, {"automatic 40/20", 4, automatic(40, 20)},
      {"manual", 5, manual()},                 {"manual", 6, manual()},
      {"paper 8/4", 7, paper()},               {"paper 8/4", 8, paper()},
  };
  Agreement worst;
  for (const auto& c : cases) {
    CompressedEkfStatistics stats;
    const Agreement a = run_random_sequence(c, 400, &stats);
    std::printf("[ figures  ] %-16s seed %u: mean %.2e  covariance %.2e  reads %.2e  (flushes %zu, "
                "local updates %zu, joins %zu, removals in A %zu)\n",
                c.name, c.seed, a.mean, a.covariance, a.reads, stats.flushes, stats.local_updates,
                stats.joins, stats.active_removals);
    EXPECT_GT(stats.local_updates, 50u) << c.name;
    worst.merge(a);
  }
  std::printf("[ figures  ] worst over all sequences: mean %.2e  covariance %.2e  reads %.2e\n",
              worst.mean, worst.covariance, worst.reads);
}

// A filter with `count` 2D landmarks around the platform, built identically in both.
template <typename Filter>
void populate(Filter& filter, int count, unsigned seed) {
  std::mt19937 rng(seed);
  filter.set_platform(Eigen::Vector3d(0.5, -0.2, 0.1), Eigen::Vector3d(0.01, 0.02, 0.003).asDiagonal());
  for (int i = 0; i < count; ++i) {
    filter.add_landmark(i, 5.0 * random_matrix(2, 1, rng), random_matrix(2, 3, rng),
                        random_matrix(2, 2, rng), random_spd(2, rng));
  }
}

LinearizedObservation observation_of(const EkfSlam& full, LandmarkId id, std::mt19937& rng) {
  const LandmarkSlot& s = full.landmark(id);
  LinearizedObservation obs;
  obs.innovation = 0.1 * random_matrix(2, 1, rng);
  obs.H = {{0, 0, random_matrix(2, 3, rng)}, {0, s.offset, random_matrix(2, 2, rng)}};
  obs.R = random_spd(2, rng);
  return obs;
}

TEST(CompressedEkfSlam, ReadsOfInactiveBlocksDoNotFlush) {
  EkfSlam full(3);
  CompressedEkfSlam compressed(3, manual());
  populate(full, 30, 11);
  populate(compressed, 30, 11);
  compressed.set_active_landmarks({0, 1, 2});
  std::mt19937 rng(12);
  for (int i = 0; i < 20; ++i) {
    const LinearizedObservation obs = observation_of(full, i % 3, rng);
    full.update(obs);
    compressed.update(obs);
  }
  EXPECT_EQ(compressed.statistics().flushes, 1u);  // the one of set_active_landmarks
  EXPECT_EQ(compressed.statistics().local_updates, 20u);
  EXPECT_EQ(compressed.statistics().joins, 0u);
  const MatrixXd P = full.covariance();
  const VectorXd sd = P.diagonal().cwiseSqrt();
  const std::vector<LandmarkId> ids = {0, 5, 17, 29};
  for (const LandmarkId a : ids) {
    const LandmarkSlot& sa = full.landmark(a);
    EXPECT_LT(covariance_error(P.block(sa.offset, sa.offset, 2, 2), compressed.landmark_covariance(a),
                               sd.segment(sa.offset, 2), sd.segment(sa.offset, 2)),
              kTolerance);
    EXPECT_LT(mean_error(full.landmark_mean(a), compressed.landmark_mean(a), sd.segment(sa.offset, 2)),
              kTolerance);
    for (const LandmarkId b : ids) {
      const LandmarkSlot& sb = full.landmark(b);
      EXPECT_LT(covariance_error(full.covariance_block(sa.offset, sb.offset, 2, 2),
                                 compressed.covariance_block(sa.offset, sb.offset, 2, 2),
                                 sd.segment(sa.offset, 2), sd.segment(sb.offset, 2)),
                kTolerance);
    }
  }
  EXPECT_LT(covariance_error(full.covariance_columns(9, 4), compressed.covariance_columns(9, 4), sd,
                             sd.segment(9, 4)),
            kTolerance);
  // Any entries in any order, active (platform, landmarks 0-2) and inactive mixed, as
  // the association's marginal of the pose and its candidate landmarks.
  const std::vector<Index> entries = {0, 1, 2, 40, 41, 3, 4, 7, 22, 23, 61, 62, 8};
  const MatrixXd gathered = compressed.covariance_of(entries);
  const auto pick = [&](const VectorXd& v) {
    VectorXd out(static_cast<Index>(entries.size()));
    for (std::size_t k = 0; k < entries.size(); ++k) out(static_cast<Index>(k)) = v(entries[k]);
    return out;
  };
  EXPECT_LT(covariance_error(P(entries, entries), gathered, pick(sd), pick(sd)), kTolerance);
  EXPECT_EQ((gathered - gathered.transpose()).cwiseAbs().maxCoeff(), 0.0);  // exactly symmetric
  EXPECT_THROW(compressed.covariance_of({0, compressed.dim()}), std::out_of_range);
  EXPECT_EQ(compressed.statistics().flushes, 1u);
  EXPECT_EQ(compressed.active_landmarks(), (std::vector<LandmarkId>{0, 1, 2}));
  EXPECT_EQ(compressed.active_dim(), 9);
}

TEST(CompressedEkfSlam, UpdateOutsideActiveSetJoinsWithoutFlush) {
  EkfSlam full(3);
  CompressedEkfSlam compressed(3, manual());
  populate(full, 20, 21);
  populate(compressed, 20, 21);
  compressed.set_active_landmarks({3});
  std::mt19937 rng(22);
  for (const LandmarkId id : {3, 3, 7, 3, 12, 7}) {
    const LinearizedObservation obs = observation_of(full, id, rng);
    full.update(obs);
    compressed.update(obs);
  }
  EXPECT_EQ(compressed.statistics().flushes, 1u);
  EXPECT_EQ(compressed.statistics().joins, 2u);
  EXPECT_EQ(compressed.active_landmarks(), (std::vector<LandmarkId>{3, 7, 12}));
  const Agreement a = compare_state(full, compressed);
  EXPECT_LT(a.mean, kTolerance);
  EXPECT_LT(a.covariance, kTolerance);
}

TEST(CompressedEkfSlam, AutomaticPolicyFlushesWhenTheActiveSetIsFull) {
  EkfSlam full(3);
  CompressedEkfSlam compressed(3, automatic(5, 2));
  populate(full, 20, 31);
  populate(compressed, 20, 31);
  compressed.flush();  // rebuild from the LRU: the 2 most recently added
  EXPECT_EQ(compressed.active_landmarks().size(), 2u);
  std::mt19937 rng(32);
  std::size_t flushes = compressed.statistics().flushes;
  for (LandmarkId id = 0; id < 12; ++id) {
    const LinearizedObservation obs = observation_of(full, id, rng);
    full.update(obs);
    compressed.update(obs);
    EXPECT_LE(compressed.active_landmarks().size(), 5u);
    EXPECT_TRUE(compressed.is_active(id));
  }
  EXPECT_GT(compressed.statistics().flushes, flushes + 2);
  flushes = compressed.statistics().flushes;
  // After the last flush A holds the recently updated landmarks; updating them again is local.
  const std::vector<LandmarkId> active = compressed.active_landmarks();
  for (const LandmarkId id : active) {
    const LinearizedObservation obs = observation_of(full, id, rng);
    full.update(obs);
    compressed.update(obs);
  }
  EXPECT_EQ(compressed.statistics().flushes, flushes);
  const Agreement a = compare_state(full, compressed);
  EXPECT_LT(a.mean, kTolerance);
  EXPECT_LT(a.covariance, kTolerance);
}

TEST(CompressedEkfSlam, SelectActiveCallbackChoosesTheActiveSet) {
  CompressedEkfOptions options = automatic(4, 2);
  options.select_active = [](const CompressedEkfSlam& f) {
    // The landmarks within 4 m of the platform.
    std::vector<LandmarkId> ids;
    for (const auto& s : f.landmarks()) {
      if ((f.landmark_mean(s.id) - f.platform_mean().head(2)).norm() < 4.0) ids.push_back(s.id);
    }
    return ids;
  };
  EkfSlam full(3);
  CompressedEkfSlam compressed(3, options);
  populate(full, 25, 41);
  populate(compressed, 25, 41);
  compressed.flush();
  for (const auto& s : full.landmarks()) {
    const bool near = (full.landmark_mean(s.id) - full.platform_mean().head(2)).norm() < 4.0;
    EXPECT_EQ(compressed.is_active(s.id), near) << s.id;
  }
  const Agreement a = compare_state(full, compressed);
  EXPECT_LT(a.covariance, kTolerance);
}

TEST(CompressedEkfSlam, RemovingActiveLandmarksKeepsTheirCoordinatesUntilTheFlush) {
  EkfSlam full(3);
  CompressedEkfSlam compressed(3, manual());
  populate(full, 15, 51);
  populate(compressed, 15, 51);
  compressed.set_active_landmarks({2, 4, 6, 8});
  std::mt19937 rng(52);
  for (int i = 0; i < 10; ++i) {
    const LinearizedObservation obs = observation_of(full, 2 * (i % 4 + 1), rng);
    full.update(obs);
    compressed.update(obs);
  }
  const std::size_t flushes = compressed.statistics().flushes;
  for (const LandmarkId id : {4, 11, 8}) {  // two active, one not
    full.remove_landmark(id);
    compressed.remove_landmark(id);
  }
  EXPECT_EQ(compressed.statistics().flushes, flushes);
  EXPECT_EQ(compressed.statistics().active_removals, 2u);
  EXPECT_EQ(compressed.active_dim(), 3 + 2 * 2);
  EXPECT_EQ(compressed.compressed_dim(), 3 + 4 * 2);  // B still owes the removed ones
  EXPECT_EQ(compressed.active_landmarks(), (std::vector<LandmarkId>{2, 6}));
  for (int i = 0; i < 6; ++i) {
    const LinearizedObservation obs = observation_of(full, i % 2 == 0 ? 2 : 6, rng);
    full.update(obs);
    compressed.update(obs);
    Agreement a = compare_state(full, compressed);
    EXPECT_LT(a.mean, kTolerance);
    EXPECT_LT(a.covariance, kTolerance);
  }
  compressed.flush();
  EXPECT_EQ(compressed.compressed_dim(), compressed.active_dim());
  EXPECT_EQ(compressed.active_landmarks(), (std::vector<LandmarkId>{2, 6}));  // manual keeps A
  const Agreement a = compare_state(full, compressed);
  EXPECT_LT(a.mean, kTolerance);
  EXPECT_LT(a.covariance, kTolerance);
}

TEST(CompressedEkfSlam, PaperModeFlushesOnEveryUpdateOutsideTheActiveSet) {
  CompressedEkfOptions options = manual();
  options.flush_on_outside_update = true;
  EkfSlam full(3);
  CompressedEkfSlam compressed(3, options);
  populate(full, 10, 61);
  populate(compressed, 10, 61);
  compressed.set_active_landmarks({0});
  const std::size_t base = compressed.statistics().flushes;
  std::mt19937 rng(62);
  for (const LandmarkId id : {0, 1, 1, 0, 2, 5}) {
    const LinearizedObservation obs = observation_of(full, id, rng);
    full.update(obs);
    compressed.update(obs);
  }
  EXPECT_EQ(compressed.statistics().flushes, base + 3);  // 1, 2 and 5 were outside
  EXPECT_EQ(compressed.statistics().joins, 0u);
  EXPECT_EQ(compressed.active_landmarks().size(), 4u);  // manual: A keeps growing
  const Agreement a = compare_state(full, compressed);
  EXPECT_LT(a.mean, kTolerance);
  EXPECT_LT(a.covariance, kTolerance);
}

TEST(CompressedEkfSlam, GrowsBeyondInitialCapacities) {
  EkfSlam full(3);
  CompressedEkfSlam compressed(3, manual());  // A grows to 150 landmarks: 303 entries
  populate(full, 150, 71);
  populate(compressed, 150, 71);
  EXPECT_EQ(compressed.active_dim(), 303);
  EXPECT_EQ(compressed.compressed_dim(), 3);  // new landmarks add no coordinates
  std::mt19937 rng(72);
  for (int i = 0; i < 30; ++i) {
    const LinearizedObservation obs = observation_of(full, (i * 37) % 150, rng);
    full.update(obs);
    compressed.update(obs);
  }
  Agreement a = compare_state(full, compressed);
  EXPECT_LT(a.mean, kTolerance);
  EXPECT_LT(a.covariance, kTolerance);
  compressed.set_active_landmarks({});
  a = compare_state(full, compressed);
  EXPECT_LT(a.mean, kTolerance);
  EXPECT_LT(a.covariance, kTolerance);
}

TEST(CompressedEkfSlam, RejectsBadInputLikeEkfSlam) {
  CompressedEkfSlam filter(3);
  EXPECT_THROW(CompressedEkfSlam(0), std::invalid_argument);
  populate(filter, 4, 81);
  EXPECT_THROW(filter.landmark(99), std::out_of_range);
  EXPECT_THROW(filter.landmark_mean(99), std::out_of_range);
  EXPECT_THROW(filter.remove_landmark(99), std::out_of_range);
  EXPECT_THROW(filter.set_active_landmarks({1, 99}), std::out_of_range);
  EXPECT_THROW(filter.activate(99), std::out_of_range);
  EXPECT_THROW(filter.covariance_block(0, 0, 100, 1), std::out_of_range);
  EXPECT_THROW(filter.covariance_columns(filter.dim(), 1), std::out_of_range);
  EXPECT_THROW(filter.add_landmark(1, VectorXd::Zero(2), MatrixXd::Zero(2, 3),
                                   MatrixXd::Identity(2, 2), MatrixXd::Identity(2, 2)),
               std::invalid_argument);
  EXPECT_THROW(filter.predict(VectorXd::Zero(2), MatrixXd::Identity(3, 3), MatrixXd::Zero(3, 3)),
               std::invalid_argument);
  EXPECT_THROW(filter.set_platform(VectorXd::Zero(3), MatrixXd::Zero(2, 2)), std::invalid_argument);
  LinearizedObservation obs;
  obs.innovation = VectorXd::Zero(2);
  obs.R = MatrixXd::Identity(2, 2);
  obs.H = {{0, filter.dim() - 1, MatrixXd::Identity(2, 2)}};
  EXPECT_THROW(filter.prepare_update(obs), std::invalid_argument);
  obs.H = {{0, 0, MatrixXd::Zero(2, 3)}};
  obs.R = MatrixXd::Zero(2, 2);
  EXPECT_THROW(filter.prepare_update(obs), std::runtime_error);
  obs.R = MatrixXd::Identity(3, 3);
  EXPECT_THROW(filter.update(obs), std::invalid_argument);
}

// Known-correspondence range-bearing SLAM in the simulator, the same loop on both
// filters: every pose and, at the end, the whole map must agree.
template <typename Filter>
double run_simulation_step(Filter& filter, const sim::Sim2dConfig& config,
                           const sim::SimulatedStep& step,
                           CovarianceUpdateForm form = CovarianceUpdateForm::kStandard) {
  const models::RangeBearingSensor sensor;
  const Eigen::Matrix2d R =
      Eigen::Vector2d(config.sigma_range * config.sigma_range,
                      config.sigma_bearing * config.sigma_bearing)
          .asDiagonal();
  Eigen::Matrix3d F;
  Eigen::Matrix<double, 3, 2> G;
  const Eigen::Vector3d next =
      models::unicycle_predict(filter.platform_mean(), step.odometry, config.dt, &F, &G);
  const Eigen::Vector2d sigma(config.sigma_speed, config.sigma_turn_rate);
  filter.predict(next, F, G * sigma.cwiseAbs2().asDiagonal() * G.transpose());
  double nis = 0.0;
  for (const auto& reading : step.readings) {
    const LandmarkId id = reading.landmark_index;
    if (!filter.has_landmark(id)) {
      Eigen::Matrix<double, 2, 3> G_pose;
      Eigen::Matrix2d G_z;
      const Eigen::Vector2d p =
          sensor.inverse(filter.platform_mean(), reading.range_bearing, &G_pose, &G_z);
      filter.add_landmark(id, p, G_pose, G_z, R);
      continue;
    }
    Eigen::Matrix<double, 2, 3> J_pose;
    Eigen::Matrix2d J_landmark;
    const Eigen::Vector2d predicted = sensor.observe(
        filter.platform_mean(), filter.landmark_mean(id), &J_pose, &J_landmark);
    LinearizedObservation obs;
    obs.innovation = models::RangeBearingSensor::residual(reading.range_bearing, predicted);
    obs.H = {{0, 0, J_pose}, {0, filter.landmark(id).offset, J_landmark}};
    obs.R = R;
    const auto d2 = filter.update_gated(std::move(obs), 0.9999, form);
    if (d2) nis += *d2;
    filter.set_mean_entry(2, wrap_angle(filter.platform_mean()(2)));
  }
  return nis;
}

TEST(CompressedEkfSlam, RangeBearingSimulationGivesTheSameEstimates) {
  sim::Sim2dConfig config;
  config.seed = 5;
  config.steps = 4000;  // two and a half loops: landmarks leave A and come back
  config.landmark_count = 120;
  config.world_half_size = 40.0;
  config.loop_radius = 28.0;
  config.max_range = 8.0;
  const sim::Simulation2d simulation = sim::simulate_2d(config);
  const Eigen::Matrix3d P0 = Eigen::Vector3d(1e-4, 1e-4, 1e-6).asDiagonal();
  // The scale of rounding in this run: a full EKF started one ulp away in x drifts
  // from the reference by re-linearising at slightly different means.
  double baseline = 0.0, baseline_joseph = 0.0;
  {
    EkfSlam full(3), joseph(3);
    full.set_platform(simulation.world.initial_pose, P0);
    joseph.set_platform(simulation.world.initial_pose, P0);
    for (const auto& step : simulation.steps) {
      run_simulation_step(full, config, step);
      run_simulation_step(joseph, config, step, CovarianceUpdateForm::kJoseph);
      const VectorXd sd = full.platform_covariance().diagonal().cwiseSqrt();
      baseline_joseph = std::max(baseline_joseph, mean_error(full.platform_mean(), joseph.platform_mean(), sd));
      if (std::getenv("CEKF_DEBUG") && static_cast<int>(step.time * 10) % 2000 == 0) std::printf("joseph t %.0f e %.2e\n", step.time, baseline_joseph);
    }
  }
  {
    EkfSlam full(3), nudged(3);
    Eigen::Vector3d x0 = simulation.world.initial_pose;
    full.set_platform(x0, P0);
    x0.x() = std::nextafter(x0.x(), 1e300);
    nudged.set_platform(x0, P0);
    for (const auto& step : simulation.steps) {
      run_simulation_step(full, config, step);
      run_simulation_step(nudged, config, step);
      const VectorXd sd = full.platform_covariance().diagonal().cwiseSqrt();
      baseline = std::max(baseline, mean_error(full.platform_mean(), nudged.platform_mean(), sd));
    }
  }
  for (const CompressedEkfOptions& options : {automatic(16, 8), automatic(40, 20), paper()}) {
    EkfSlam full(3);
    CompressedEkfSlam compressed(3, options);
    full.set_platform(simulation.world.initial_pose, P0);
    compressed.set_platform(simulation.world.initial_pose, P0);
    double worst_pose = 0.0, worst_pose_m = 0.0;
    for (const auto& step : simulation.steps) {
      const double nis_full = run_simulation_step(full, config, step);
      const double nis_compressed = run_simulation_step(compressed, config, step);
      EXPECT_NEAR(nis_full, nis_compressed, 1e-7 * (1.0 + nis_full));
      const VectorXd sd = full.platform_covariance().diagonal().cwiseSqrt();
      const double e = mean_error(full.platform_mean(), compressed.platform_mean(), sd);
      worst_pose = std::max(worst_pose, e);
      worst_pose_m = std::max(
          worst_pose_m, (full.platform_mean() - compressed.platform_mean()).cwiseAbs().maxCoeff());
      EXPECT_LT(e, kTolerance) << "step time " << step.time;
      if (std::getenv("CEKF_DEBUG") && static_cast<int>(step.time * 10) % 2000 == 0) std::printf("t %.0f e %.2e\n", step.time, e);
    }
    const Agreement before = compare_state(full, compressed);
    compressed.flush();
    const Agreement after = compare_state(full, compressed);
    const auto& stats = compressed.statistics();
    std::printf("[ figures  ] sim2d (A <= %zu%s): %zu landmarks, %zu updates; worst pose error %.2e "
                "(%.2e m; a full EKF nudged one ulp: %.2e); final state before flush mean %.2e cov "
                "%.2e, after flush mean %.2e cov %.2e (flushes %zu, joins %zu)\n",
                options.max_active_landmarks, options.flush_on_outside_update ? ", paper" : "",
                full.landmark_count(), stats.local_updates, worst_pose, worst_pose_m, baseline,
                before.mean, before.covariance, after.mean, after.covariance, stats.flushes,
                stats.joins);
    EXPECT_LT(before.mean, kTolerance);
    EXPECT_LT(before.covariance, kTolerance);
    EXPECT_LT(after.mean, kTolerance);
    EXPECT_LT(after.covariance, kTolerance);
    EXPECT_GE(stats.flushes, 2u);
    EXPECT_GT(stats.local_updates, 5000u);
  }
}

}  // namespace
}  // namespace ekfslam
