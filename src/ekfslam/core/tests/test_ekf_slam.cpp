// The sparse EKF-SLAM engine checked against the textbook dense Kalman filter on
// random linear-Gaussian problems, where both must agree to rounding error.

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <random>

#include "ekfslam/core/chi_square.hpp"
#include "ekfslam/core/ekf_slam.hpp"

namespace ekfslam {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;

MatrixXd random_spd(Eigen::Index n, std::mt19937& rng) {
  std::normal_distribution<double> normal;
  MatrixXd A(n, n);
  for (Eigen::Index i = 0; i < A.size(); ++i) A.data()[i] = normal(rng);
  return A * A.transpose() / static_cast<double>(n) + 0.1 * MatrixXd::Identity(n, n);
}

MatrixXd random_matrix(Eigen::Index r, Eigen::Index c, std::mt19937& rng) {
  std::normal_distribution<double> normal;
  MatrixXd A(r, c);
  for (Eigen::Index i = 0; i < A.size(); ++i) A.data()[i] = normal(rng);
  return A;
}

// A filter with a 3-dim platform and `count` landmarks of dimension `dim`, built
// through add_landmark so its covariance is a genuine SLAM covariance.
EkfSlam make_filter(int count, Eigen::Index dim, std::mt19937& rng) {
  EkfSlam filter(3);
  filter.set_platform(random_matrix(3, 1, rng), random_spd(3, rng));
  for (int i = 0; i < count; ++i) {
    filter.add_landmark(100 + i, random_matrix(dim, 1, rng), random_matrix(dim, 3, rng),
                        random_matrix(dim, dim, rng), random_spd(dim, rng));
  }
  return filter;
}

MatrixXd dense_jacobian(const LinearizedObservation& obs, Eigen::Index n) {
  MatrixXd H = MatrixXd::Zero(obs.size(), n);
  for (const auto& b : obs.H) H.block(b.row, b.col, b.J.rows(), b.J.cols()) += b.J;
  return H;
}

LinearizedObservation random_observation(const EkfSlam& filter, LandmarkId id, std::mt19937& rng) {
  const auto& slot = filter.landmark(id);
  LinearizedObservation obs;
  obs.innovation = random_matrix(2, 1, rng);
  obs.H = {{0, 0, random_matrix(2, 3, rng)}, {0, slot.offset, random_matrix(2, slot.dim, rng)}};
  obs.R = random_spd(2, rng);
  return obs;
}

TEST(ChiSquare, QuantilesMatchTables) {
  // Reference values from R's qchisq; dof 10 checked against the closed form
  // 1 - exp(-x/2) sum_{k<5} (x/2)^k / k!.
  EXPECT_NEAR(chi_square_quantile(0.95, 1), 3.841458820694124, 1e-10);
  EXPECT_NEAR(chi_square_quantile(0.95, 2), 5.991464547107979, 1e-10);
  EXPECT_NEAR(chi_square_quantile(0.975, 3), 9.348403604496146, 1e-10);
  EXPECT_NEAR(chi_square_quantile(0.025, 3), 0.2157952826238981, 1e-10);
  EXPECT_NEAR(chi_square_quantile(0.99, 10), 23.209251158954274, 1e-9);
  EXPECT_NEAR(chi_square_quantile(0.025, 150), 117.9845, 1e-3);
  EXPECT_NEAR(chi_square_quantile(0.975, 150), 185.8004, 1e-3);
  EXPECT_NEAR(chi_square_cdf(5.991464547107979, 2), 0.95, 1e-12);
  EXPECT_THROW(chi_square_quantile(1.0, 2), std::invalid_argument);
  EXPECT_THROW(chi_square_quantile(0.5, 0), std::invalid_argument);
}

TEST(EkfSlam, PredictMatchesDensePropagation) {
  std::mt19937 rng(1);
  EkfSlam filter = make_filter(5, 2, rng);
  const Eigen::Index n = filter.dim();
  const MatrixXd P0 = filter.covariance();
  const MatrixXd F = random_matrix(3, 3, rng);
  const MatrixXd Q = random_spd(3, rng);
  const VectorXd x_new = random_matrix(3, 1, rng);
  filter.predict(x_new, F, Q);
  MatrixXd F_full = MatrixXd::Identity(n, n);
  F_full.topLeftCorner(3, 3) = F;
  MatrixXd Q_full = MatrixXd::Zero(n, n);
  Q_full.topLeftCorner(3, 3) = Q;
  const MatrixXd expected = F_full * P0 * F_full.transpose() + Q_full;
  EXPECT_LT((filter.covariance() - expected).norm(), 1e-12 * expected.norm());
  EXPECT_LT((filter.platform_mean() - x_new).norm(), 1e-15);
}

TEST(EkfSlam, AugmentMatchesDenseInverseObservation) {
  std::mt19937 rng(2);
  EkfSlam filter = make_filter(4, 2, rng);
  const Eigen::Index n = filter.dim();
  const MatrixXd P0 = filter.covariance();
  const MatrixXd G_p = random_matrix(3, 3, rng);
  const MatrixXd G_z = random_matrix(3, 3, rng);
  const MatrixXd R = random_spd(3, rng);
  const VectorXd y = random_matrix(3, 1, rng);
  filter.add_landmark(7, y, G_p, G_z, R);
  MatrixXd G_x = MatrixXd::Zero(3, n);
  G_x.leftCols(3) = G_p;
  MatrixXd expected(n + 3, n + 3);
  expected << P0, P0 * G_x.transpose(), G_x * P0,
      G_x * P0 * G_x.transpose() + G_z * R * G_z.transpose();
  ASSERT_EQ(filter.dim(), n + 3);
  EXPECT_LT((filter.covariance() - expected).norm(), 1e-12 * expected.norm());
  EXPECT_EQ(filter.landmark(7).offset, n);
  EXPECT_LT((filter.landmark_mean(7) - y).norm(), 1e-15);
}

TEST(EkfSlam, AugmentFromLandmarkAndPlatformBlocks) {
  // An inverse model may depend on another landmark too (e.g. a relative landmark).
  std::mt19937 rng(3);
  EkfSlam filter = make_filter(3, 2, rng);
  const Eigen::Index n = filter.dim();
  const MatrixXd P0 = filter.covariance();
  const auto& anchor = filter.landmark(101);
  const MatrixXd G_p = random_matrix(2, 3, rng);
  const MatrixXd G_l = random_matrix(2, 2, rng);
  const MatrixXd G_z = random_matrix(2, 2, rng);
  const MatrixXd R = random_spd(2, rng);
  filter.add_landmark(9, VectorXd::Zero(2), {{0, 0, G_p}, {0, anchor.offset, G_l}}, G_z, R);
  MatrixXd G_x = MatrixXd::Zero(2, n);
  G_x.leftCols(3) = G_p;
  G_x.middleCols(anchor.offset, 2) = G_l;
  MatrixXd expected(n + 2, n + 2);
  expected << P0, P0 * G_x.transpose(), G_x * P0,
      G_x * P0 * G_x.transpose() + G_z * R * G_z.transpose();
  EXPECT_LT((filter.covariance() - expected).norm(), 1e-12 * expected.norm());
}

class UpdateForms : public ::testing::TestWithParam<CovarianceUpdateForm> {};

TEST_P(UpdateForms, SparseUpdateMatchesDenseKalmanUpdate) {
  std::mt19937 rng(4);
  for (int trial = 0; trial < 20; ++trial) {
    EkfSlam filter = make_filter(6, trial % 2 == 0 ? 2 : 3, rng);
    const Eigen::Index n = filter.dim();
    const VectorXd x0 = filter.mean();
    const MatrixXd P0 = filter.covariance();
    const LinearizedObservation obs = random_observation(filter, 102, rng);
    const MatrixXd H = dense_jacobian(obs, n);
    const MatrixXd S = H * P0 * H.transpose() + obs.R;
    const MatrixXd K = P0 * H.transpose() * S.inverse();
    const MatrixXd I_KH = MatrixXd::Identity(n, n) - K * H;
    const MatrixXd P_expected = I_KH * P0 * I_KH.transpose() + K * obs.R * K.transpose();
    const VectorXd x_expected = x0 + K * obs.innovation;
    const double d2 = filter.update(obs, GetParam());
    EXPECT_NEAR(d2, obs.innovation.dot(S.ldlt().solve(obs.innovation)), 1e-10);
    EXPECT_LT((filter.mean() - x_expected).norm(), 1e-10 * (1.0 + x_expected.norm()));
    EXPECT_LT((filter.covariance() - P_expected).norm(), 1e-10 * P_expected.norm());
  }
}

// A named function, not a lambda: gtest's macro already names its parameter `info`.
std::string update_form_name(const ::testing::TestParamInfo<CovarianceUpdateForm>& form) {
  return form.param == CovarianceUpdateForm::kJoseph ? "Joseph" : "Standard";
}

INSTANTIATE_TEST_SUITE_P(StandardAndJoseph, UpdateForms,
                         ::testing::Values(CovarianceUpdateForm::kStandard,
                                           CovarianceUpdateForm::kJoseph),
                         update_form_name);

TEST(EkfSlam, BlockReadsAreSymmetricAfterUpdates) {
  // Only the lower triangle of the storage is kept current; every block read must
  // mirror it (a landmark block read straight from storage once returned a stale
  // upper off-diagonal entry after the first update).
  std::mt19937 rng(11);
  EkfSlam filter = make_filter(4, 2, rng);
  for (int k = 0; k < 3; ++k) filter.update(random_observation(filter, 101 + k, rng));
  const MatrixXd P = filter.covariance();
  for (const auto& slot : filter.landmarks()) {
    const MatrixXd block = filter.landmark_covariance(slot.id);
    EXPECT_EQ((block - block.transpose()).norm(), 0.0);
    EXPECT_LT((block - P.block(slot.offset, slot.offset, slot.dim, slot.dim)).norm(), 1e-14);
  }
  EXPECT_LT((filter.platform_covariance() - P.topLeftCorner(3, 3)).norm(), 1e-14);
}

TEST(EkfSlam, BatchUpdateEqualsSequentialForLinearModels) {
  // For a linear model z = H x + v, one batch update and the same updates in sequence
  // (each innovation recomputed at the then-current mean) give the same posterior.
  std::mt19937 rng(5);
  EkfSlam batch_filter = make_filter(8, 2, rng);
  EkfSlam sequential = batch_filter;
  std::vector<LinearizedObservation> observations;
  std::vector<VectorXd> measurements;
  for (LandmarkId id : {100, 103, 107}) {
    observations.push_back(random_observation(batch_filter, id, rng));
    measurements.push_back(random_matrix(2, 1, rng));
  }
  auto innovation_at = [](const EkfSlam& f, const LinearizedObservation& obs, const VectorXd& z) {
    VectorXd predicted = VectorXd::Zero(z.size());
    for (const auto& b : obs.H) predicted += b.J * f.mean().segment(b.col, b.J.cols());
    return VectorXd(z - predicted);
  };
  std::vector<LinearizedObservation> batch = observations;
  for (std::size_t k = 0; k < batch.size(); ++k) {
    batch[k].innovation = innovation_at(batch_filter, batch[k], measurements[k]);
  }
  batch_filter.update(stack_observations(batch));
  for (std::size_t k = 0; k < observations.size(); ++k) {
    LinearizedObservation obs = observations[k];
    obs.innovation = innovation_at(sequential, obs, measurements[k]);
    sequential.update(obs);
  }
  EXPECT_LT((batch_filter.mean() - sequential.mean()).norm(), 1e-9);
  EXPECT_LT((batch_filter.covariance() - sequential.covariance()).norm(), 1e-9);
}

TEST(EkfSlam, InnovationCovarianceFromBlocksMatchesPrepared) {
  std::mt19937 rng(6);
  EkfSlam filter = make_filter(5, 2, rng);
  const LinearizedObservation obs = random_observation(filter, 104, rng);
  const PreparedUpdate prepared = filter.prepare_update(obs);
  EXPECT_LT((filter.innovation_covariance(obs) - prepared.S).norm(), 1e-12 * prepared.S.norm());
  EXPECT_NEAR(filter.mahalanobis_squared(obs), prepared.mahalanobis_squared, 1e-10);
}

TEST(EkfSlam, CovarianceStaysSymmetricAndPositiveOverManyUpdates) {
  std::mt19937 rng(7);
  EkfSlam filter = make_filter(30, 2, rng);
  for (int step = 0; step < 2000; ++step) {
    filter.predict(filter.platform_mean(), MatrixXd::Identity(3, 3), 1e-3 * MatrixXd::Identity(3, 3));
    const LandmarkId id = 100 + step % 30;
    LinearizedObservation obs = random_observation(filter, id, rng);
    obs.R *= 1e-4;  // strong, repeated information: the hard case for round-off
    filter.update(obs);
  }
  const MatrixXd P = filter.covariance();
  const Eigen::SelfAdjointEigenSolver<MatrixXd> eig(P);
  EXPECT_GT(eig.eigenvalues().minCoeff(), -1e-12 * eig.eigenvalues().maxCoeff());
}

TEST(EkfSlam, GateRejectsOutliersAndAcceptsInliers) {
  std::mt19937 rng(8);
  EkfSlam filter = make_filter(3, 2, rng);
  LinearizedObservation obs = random_observation(filter, 101, rng);
  const MatrixXd S = filter.innovation_covariance(obs);
  const Eigen::LLT<MatrixXd> llt(S);
  // An innovation at Mahalanobis distance^2 = 4 passes the 95 % gate (5.99) ...
  obs.innovation = llt.matrixL() * Eigen::Vector2d(2.0, 0.0);
  EkfSlam accepted = filter;
  const auto d2 = accepted.update_gated(obs, 0.95);
  ASSERT_TRUE(d2.has_value());
  EXPECT_NEAR(*d2, 4.0, 1e-9);
  // ... one at 36 does not, and leaves the filter untouched.
  obs.innovation = llt.matrixL() * Eigen::Vector2d(0.0, 6.0);
  EkfSlam rejected = filter;
  EXPECT_FALSE(rejected.update_gated(obs, 0.95).has_value());
  EXPECT_EQ((rejected.covariance() - filter.covariance()).norm(), 0.0);
}

TEST(EkfSlam, RemoveLandmarkDeletesItsRowsAndColumns) {
  std::mt19937 rng(9);
  EkfSlam filter = make_filter(5, 2, rng);
  filter.add_landmark(50, random_matrix(3, 1, rng), random_matrix(3, 3, rng),
                      random_matrix(3, 3, rng), random_spd(3, rng));
  const VectorXd x0 = filter.mean();
  const MatrixXd P0 = filter.covariance();
  const auto removed = filter.landmark(102);
  filter.remove_landmark(102);
  std::vector<Eigen::Index> keep;
  for (Eigen::Index i = 0; i < x0.size(); ++i) {
    if (i < removed.offset || i >= removed.offset + removed.dim) keep.push_back(i);
  }
  ASSERT_EQ(filter.dim(), static_cast<Eigen::Index>(keep.size()));
  for (std::size_t r = 0; r < keep.size(); ++r) {
    EXPECT_EQ(filter.mean()(static_cast<Eigen::Index>(r)), x0(keep[r]));
    for (std::size_t c = 0; c < keep.size(); ++c) {
      EXPECT_EQ(filter.covariance()(static_cast<Eigen::Index>(r), static_cast<Eigen::Index>(c)),
                P0(keep[r], keep[c]));
    }
  }
  EXPECT_FALSE(filter.has_landmark(102));
  EXPECT_EQ(filter.landmark(103).offset, removed.offset);
  EXPECT_EQ(filter.landmark(50).dim, 3);
  EXPECT_LT((filter.landmark_mean(50) - x0.tail(3)).norm(), 1e-15);
  EXPECT_THROW(filter.remove_landmark(102), std::out_of_range);
}

TEST(EkfSlam, GrowsBeyondInitialCapacityWithoutLosingState) {
  // 200 landmarks, far beyond the initial 64 spare entries: the filter's covariance
  // must equal the dense augmentation formula applied 200 times.
  std::mt19937 rng(10);
  EkfSlam filter(3);
  MatrixXd P = random_spd(3, rng);
  filter.set_platform(VectorXd::Zero(3), P);
  for (int i = 0; i < 200; ++i) {
    const MatrixXd G_p = random_matrix(2, 3, rng), G_z = random_matrix(2, 2, rng);
    const MatrixXd R = random_spd(2, rng);
    filter.add_landmark(i, random_matrix(2, 1, rng), G_p, G_z, R);
    const Eigen::Index n = P.rows();
    MatrixXd G_x = MatrixXd::Zero(2, n);
    G_x.leftCols(3) = G_p;
    MatrixXd grown(n + 2, n + 2);
    grown << P, P * G_x.transpose(), G_x * P, G_x * P * G_x.transpose() + G_z * R * G_z.transpose();
    P = grown;
  }
  EXPECT_EQ(filter.dim(), 3 + 400);
  EXPECT_LT((filter.covariance() - P).norm(), 1e-12 * P.norm());
  EXPECT_EQ(filter.landmark(199).offset, 3 + 2 * 199);
}

TEST(EkfSlam, CovarianceBlocksAndColumnsAreSymmetricReads) {
  std::mt19937 rng(12);
  EkfSlam filter = make_filter(6, 2, rng);
  const MatrixXd P = filter.covariance();
  EXPECT_EQ((filter.covariance_columns(5, 3) - P.middleCols(5, 3)).norm(), 0.0);
  EXPECT_EQ((filter.covariance_block(1, 7, 4, 3) - P.block(1, 7, 4, 3)).norm(), 0.0);
  EXPECT_EQ((filter.covariance_block(9, 2, 2, 5) - P.block(9, 2, 2, 5)).norm(), 0.0);
  EXPECT_EQ((filter.covariance_block(4, 3, 4, 4) - P.block(4, 3, 4, 4)).norm(), 0.0);
  EXPECT_THROW(filter.covariance_block(0, 0, 20, 2), std::out_of_range);
}

TEST(EkfSlam, RejectsBadInput) {
  std::mt19937 rng(11);
  EkfSlam filter = make_filter(2, 2, rng);
  EXPECT_THROW(EkfSlam(0), std::invalid_argument);
  EXPECT_THROW(filter.predict(VectorXd::Zero(2), MatrixXd::Identity(3, 3), MatrixXd::Identity(3, 3)),
               std::invalid_argument);
  EXPECT_THROW(filter.add_landmark(100, VectorXd::Zero(2), MatrixXd::Zero(2, 3),
                                   MatrixXd::Identity(2, 2), MatrixXd::Identity(2, 2)),
               std::invalid_argument);
  LinearizedObservation obs = random_observation(filter, 100, rng);
  obs.H[1].col = filter.dim() - 1;  // block runs off the end of the state
  EXPECT_THROW(filter.prepare_update(obs), std::invalid_argument);
  obs = random_observation(filter, 100, rng);
  obs.R = -MatrixXd::Identity(2, 2) * 1e6;
  EXPECT_THROW(filter.prepare_update(obs), std::runtime_error);
  EXPECT_THROW(filter.landmark(5), std::out_of_range);
}

}  // namespace
}  // namespace ekfslam
