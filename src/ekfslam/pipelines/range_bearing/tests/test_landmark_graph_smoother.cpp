// The batch smoother: its odometry factor's Jacobians against finite differences, a
// simulated loop whose smoothed poses and landmarks must beat dead reckoning by the
// margin the noise allows, the Huber weight against a gross outlier, and bad input.

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/models/unicycle.hpp"
#include "ekfslam/pipelines/range_bearing/landmark_graph_smoother.hpp"

namespace ekfslam::pipelines {
namespace {

TEST(RelativePose2d, JacobiansMatchFiniteDifferences) {
  const Eigen::Vector3d a(0.3, -1.2, 2.9), b(1.7, 0.4, -2.8);
  Eigen::Matrix3d J_a, J_b;
  relative_pose_2d(a, b, &J_a, &J_b);
  const double h = 1e-6;
  for (int i = 0; i < 3; ++i) {
    Eigen::Vector3d d = Eigen::Vector3d::Zero();
    d(i) = h;
    Eigen::Vector3d da = relative_pose_2d(a + d, b) - relative_pose_2d(a - d, b);
    Eigen::Vector3d db = relative_pose_2d(a, b + d) - relative_pose_2d(a, b - d);
    da.z() = wrap_angle(da.z());
    db.z() = wrap_angle(db.z());
    EXPECT_LT((da / (2 * h) - J_a.col(i)).norm(), 1e-7) << i;
    EXPECT_LT((db / (2 * h) - J_b.col(i)).norm(), 1e-7) << i;
  }
  // The relative pose composes back: b = a (+) relative.
  const Eigen::Vector3d r = relative_pose_2d(a, b);
  const double c = std::cos(a.z()), s = std::sin(a.z());
  EXPECT_NEAR(a.x() + c * r.x() - s * r.y(), b.x(), 1e-12);
  EXPECT_NEAR(a.y() + s * r.x() + c * r.y(), b.y(), 1e-12);
  EXPECT_NEAR(wrap_angle(a.z() + r.z()), b.z(), 1e-12);
}

struct SimulatedLoop {
  LandmarkGraph graph;
  std::vector<Eigen::Vector3d> true_poses;
  std::vector<Eigen::Vector2d> true_landmarks;
};

// A robot drives a circle of radius 4 m among 12 landmarks, with odometry noise
// (sigma_v 0.05 m/s, sigma_w 0.05 rad/s at 1 s steps) and range-bearing readings
// (sigma 0.05 m, 0.01 rad) of the landmarks within 5 m. Initial values: dead reckoning
// and landmarks placed from it.
SimulatedLoop simulate_loop(unsigned seed, int steps) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> unit(0.0, 1.0);
  SimulatedLoop sim;
  for (int i = 0; i < 12; ++i) {
    const double angle = 2.0 * M_PI * i / 12.0;
    const double radius = i % 2 == 0 ? 2.5 : 5.5;
    sim.true_landmarks.emplace_back(radius * std::cos(angle), radius * std::sin(angle));
  }
  const Eigen::Vector2d control(0.5, 0.125);  // a 4 m circle
  const Eigen::Vector2d sigma_u(0.05, 0.05);
  const Eigen::Vector2d sigma_z(0.05, 0.01);
  Eigen::Vector3d truth(4.0, 0.0, M_PI / 2), odometry = truth;
  sim.true_poses.push_back(truth);
  sim.graph.poses.push_back(odometry);
  sim.graph.prior_pose = truth;
  sim.graph.prior_covariance = Eigen::Matrix3d::Identity() * 1e-8;
  const models::RangeBearingSensor sensor;
  std::vector<bool> placed(sim.true_landmarks.size(), false);
  sim.graph.landmarks.assign(sim.true_landmarks.size(), Eigen::Vector2d::Zero());
  for (int step = 1; step <= steps; ++step) {
    const Eigen::Vector2d noisy = control + Eigen::Vector2d(sigma_u.x() * unit(rng), sigma_u.y() * unit(rng));
    const Eigen::Vector3d next_truth = models::unicycle_predict(truth, control, 1.0);
    Eigen::Matrix3d F;
    Eigen::Matrix<double, 3, 2> G;
    const Eigen::Vector3d delta = models::unicycle_predict(Eigen::Vector3d::Zero(), noisy, 1.0, &F, &G);
    odometry = models::unicycle_predict(odometry, noisy, 1.0);
    sim.graph.odometry.push_back({step - 1, step, delta,
                                  Eigen::Matrix3d(G * sigma_u.cwiseAbs2().asDiagonal() * G.transpose() +
                                                  Eigen::Matrix3d::Identity() * 1e-6)});
    truth = next_truth;
    sim.true_poses.push_back(truth);
    sim.graph.poses.push_back(odometry);
    for (std::size_t l = 0; l < sim.true_landmarks.size(); ++l) {
      if ((sim.true_landmarks[l] - truth.head<2>()).norm() > 5.0) continue;
      Eigen::Vector2d z = sensor.observe(truth, sim.true_landmarks[l]);
      z += Eigen::Vector2d(sigma_z.x() * unit(rng), sigma_z.y() * unit(rng));
      if (!placed[l]) {
        sim.graph.landmarks[l] = sensor.inverse(odometry, z);
        placed[l] = true;
      }
      sim.graph.readings.push_back({step, static_cast<int>(l), z, Eigen::Matrix2d(sigma_z.cwiseAbs2().asDiagonal())});
    }
  }
  return sim;
}

double pose_rmse(const std::vector<Eigen::Vector3d>& a, const std::vector<Eigen::Vector3d>& b) {
  double sse = 0.0;
  for (std::size_t i = 0; i < a.size(); ++i) sse += (a[i].head<2>() - b[i].head<2>()).squaredNorm();
  return std::sqrt(sse / static_cast<double>(a.size()));
}

double landmark_rmse(const std::vector<Eigen::Vector2d>& a, const std::vector<Eigen::Vector2d>& b) {
  double sse = 0.0;
  for (std::size_t i = 0; i < a.size(); ++i) sse += (a[i] - b[i]).squaredNorm();
  return std::sqrt(sse / static_cast<double>(a.size()));
}

TEST(LandmarkGraphSmoother, ReachesFromDeadReckoningTheOptimumFoundFromTheTruth) {
  // Two laps (400 s): dead reckoning drifts by metres. Levenberg-Marquardt from it must
  // reach the optimum that a start at the truth reaches (the maximum-likelihood
  // estimate, itself off the truth by the noise), with a cost below the truth's.
  const SimulatedLoop sim = simulate_loop(7, 400);
  const double dead_reckoning = pose_rmse(sim.graph.poses, sim.true_poses);
  LandmarkGraphOptions plain;
  plain.huber_threshold = 0.0;
  plain.max_iterations = 100;
  const LandmarkGraphSolution solution = smooth_landmark_graph(sim.graph, plain);
  LandmarkGraph from_truth = sim.graph;
  from_truth.poses = sim.true_poses;
  from_truth.landmarks = sim.true_landmarks;
  const LandmarkGraphSolution optimum = smooth_landmark_graph(from_truth, plain);
  EXPECT_GT(dead_reckoning, 2.0);
  EXPECT_LT(pose_rmse(solution.poses, optimum.poses), 0.01) << "dead reckoning " << dead_reckoning;
  EXPECT_LT(landmark_rmse(solution.landmarks, optimum.landmarks), 0.01);
  EXPECT_NEAR(solution.final_cost, optimum.final_cost, 1e-3 * optimum.final_cost);
  // At the truth the cost is about its number of residuals (a chi-square mean); the
  // optimum fits the noise, lower by about the number of variables.
  const double residuals =
      3.0 * static_cast<double>(sim.graph.odometry.size() + 1) + 2.0 * static_cast<double>(sim.graph.readings.size());
  const double variables = 3.0 * static_cast<double>(sim.graph.poses.size()) + 2.0 * static_cast<double>(sim.graph.landmarks.size());
  EXPECT_NEAR(optimum.initial_cost, residuals, 4.0 * std::sqrt(2.0 * residuals));
  EXPECT_NEAR(optimum.initial_cost - optimum.final_cost, variables, 4.0 * std::sqrt(2.0 * variables));
  // The smoothed path is far better than dead reckoning and near the noise's scale.
  EXPECT_LT(pose_rmse(solution.poses, sim.true_poses), 0.1 * dead_reckoning);
  // The cost splits into its odometry and reading terms (and the start prior's, ~0).
  EXPECT_GT(optimum.odometry_cost, 0.0);
  EXPECT_GT(optimum.reading_cost, 0.0);
  EXPECT_LE(optimum.odometry_cost + optimum.reading_cost, optimum.final_cost + 1e-9);
  EXPECT_GT(optimum.odometry_cost + optimum.reading_cost, optimum.final_cost - 1.0);
}

TEST(LandmarkGraphSmoother, OdometryHuberKeepsASlipFromBendingThePath) {
  // One odometry interval reads 1 rad of turn the robot did not make (a slip: 20 sigma
  // of that interval's heading). Least squares spreads the contradiction over the poses
  // around it; with a Huber weight on the odometry the slip is charged linearly and the
  // readings, which all agree, keep the path where the clean log puts it.
  SimulatedLoop sim = simulate_loop(13, 200);
  LandmarkGraphOptions plain, robust;
  robust.odometry_huber_threshold = 2.8;  // the 95 % point of a 3-dof chi
  const std::vector<Eigen::Vector3d> plain_clean = smooth_landmark_graph(sim.graph, plain).poses;
  const std::vector<Eigen::Vector3d> robust_clean = smooth_landmark_graph(sim.graph, robust).poses;
  // Without a slip the weight changes little: it touches only the tail of the noise.
  EXPECT_LT(pose_rmse(robust_clean, plain_clean), 0.005);
  sim.graph.odometry[100].delta.z() += 1.0;
  const double plain_shift = pose_rmse(smooth_landmark_graph(sim.graph, plain).poses, plain_clean);
  const double robust_shift = pose_rmse(smooth_landmark_graph(sim.graph, robust).poses, robust_clean);
  EXPECT_GT(plain_shift, 0.05);  // measured 0.10 m; Huber 0.023 m
  EXPECT_LT(robust_shift, 0.3 * plain_shift) << "plain " << plain_shift;
}

TEST(LandmarkGraphSmoother, HuberWeightKeepsGrossOutliersFromMovingTheMap) {
  SimulatedLoop sim = simulate_loop(11, 200);
  const Eigen::Vector2d clean = smooth_landmark_graph(sim.graph).landmarks[0];
  // Twenty readings of landmark 0 replaced by readings 1 m too long.
  int replaced = 0;
  for (auto& r : sim.graph.readings) {
    if (r.landmark == 0 && replaced < 20) {
      r.z.x() += 1.0;
      ++replaced;
    }
  }
  ASSERT_EQ(replaced, 20);
  LandmarkGraphOptions plain;
  plain.huber_threshold = 0.0;
  const double robust_shift = (smooth_landmark_graph(sim.graph).landmarks[0] - clean).norm();
  const double plain_shift = (smooth_landmark_graph(sim.graph, plain).landmarks[0] - clean).norm();
  EXPECT_LT(robust_shift, 0.3 * plain_shift) << "plain " << plain_shift;
}

TEST(LandmarkGraphSmoother, SharedOffsetAbsorbsACommonReadingError) {
  // Every reading of landmark 0 reads 0.2 m long (a correlated camera error). With one
  // offset shared by those readings (prior sigma 0.3 m), the smoother estimates the error
  // instead of moving the landmark: the landmark stays nearer where it is without the
  // error than it does without the offset, and the offset reads near 0.2 m.
  SimulatedLoop sim = simulate_loop(13, 400);
  const Eigen::Vector2d clean = smooth_landmark_graph(sim.graph).landmarks[0];
  for (auto& r : sim.graph.readings) {
    if (r.landmark == 0) r.z.x() += 0.2;
  }
  // Measured against the solution without the error (the estimate's own error aside).
  const double without = (smooth_landmark_graph(sim.graph).landmarks[0] - clean).norm();
  LandmarkGraph with = sim.graph;
  with.offsets.push_back(Eigen::Vector2d(0.09, 1e-4).asDiagonal());
  for (auto& r : with.readings) {
    if (r.landmark == 0) r.offset = 0;
  }
  const LandmarkGraphSolution solution = smooth_landmark_graph(with);
  const double shift = (solution.landmarks[0] - clean).norm();
  ASSERT_EQ(solution.offsets.size(), 1u);
  EXPECT_NEAR(solution.offsets[0].x(), 0.2, 0.05);
  EXPECT_LT(shift, 0.5 * without) << "without the offset " << without;
  LandmarkGraph bad = with;
  bad.readings.front().offset = 5;
  EXPECT_THROW(smooth_landmark_graph(bad), std::invalid_argument);
}

TEST(LandmarkGraphSmoother, RejectsBadInput) {
  LandmarkGraph empty;
  EXPECT_THROW(smooth_landmark_graph(empty), std::invalid_argument);
  SimulatedLoop sim = simulate_loop(3, 20);
  LandmarkGraph bad = sim.graph;
  bad.readings.front().landmark = 99;
  EXPECT_THROW(smooth_landmark_graph(bad), std::invalid_argument);
  bad = sim.graph;
  bad.odometry.front().to = 1000;
  EXPECT_THROW(smooth_landmark_graph(bad), std::invalid_argument);
  bad = sim.graph;
  bad.readings.front().covariance = -Eigen::Matrix2d::Identity();
  EXPECT_THROW(smooth_landmark_graph(bad), std::invalid_argument);
  bad = sim.graph;
  bad.poses[3].x() = std::nan("");
  EXPECT_THROW(smooth_landmark_graph(bad), std::invalid_argument);
}

}  // namespace
}  // namespace ekfslam::pipelines
