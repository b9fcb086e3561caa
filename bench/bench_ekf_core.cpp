// Cost of the EKF-SLAM core: one range-bearing update and one prediction at
// N = 10, 100, 1000, 3000 landmarks, beside the textbook dense update
// P = (I - K H) P with a dense n x n Jacobian product, in the same process.
// After the runs it prints the ratios: dense / sparse, and how each cost grows
// with n against the n^2 (update) and n (prediction) the design promises.

#include <benchmark/benchmark.h>

#include <Eigen/LU>

#include <fmt/format.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <random>

#include "ekfslam/core/ekf_slam.hpp"
#include "ekfslam/models/range_bearing_2d.hpp"
#include "ekfslam/models/unicycle.hpp"
#include "timing_reporter.hpp"

namespace {

using ekfslam::EkfSlam;
using ekfslam::LinearizedObservation;

// A planar SLAM filter with `count` landmarks scattered around the robot, built with
// the real inverse observation model so the covariance has SLAM's structure.
EkfSlam make_filter(int count) {
  std::mt19937 rng(42);
  std::uniform_real_distribution<double> range(1.0, 30.0), bearing(-3.1, 3.1);
  EkfSlam filter(3);
  filter.set_platform(Eigen::Vector3d::Zero(), Eigen::Vector3d(0.01, 0.01, 0.001).asDiagonal());
  const ekfslam::models::RangeBearingSensor sensor;
  const Eigen::Matrix2d R = Eigen::Vector2d(0.01, 3e-4).asDiagonal();
  for (int i = 0; i < count; ++i) {
    const Eigen::Vector2d z(range(rng), bearing(rng));
    Eigen::Matrix<double, 2, 3> G_pose;
    Eigen::Matrix2d G_z;
    const Eigen::Vector2d p = sensor.inverse(filter.platform_mean(), z, &G_pose, &G_z);
    filter.add_landmark(i, p, G_pose, G_z, R);
  }
  return filter;
}

LinearizedObservation range_bearing_observation(const EkfSlam& filter, ekfslam::LandmarkId id) {
  const ekfslam::models::RangeBearingSensor sensor;
  const auto& slot = filter.landmark(id);
  Eigen::Matrix<double, 2, 3> J_pose;
  Eigen::Matrix2d J_landmark;
  const Eigen::Vector2d z = sensor.observe(filter.platform_mean(),
                                           filter.mean().segment<2>(slot.offset), &J_pose,
                                           &J_landmark);
  LinearizedObservation obs;
  obs.innovation = Eigen::Vector2d(0.01, -0.002);
  obs.H = {{0, 0, J_pose}, {0, slot.offset, J_landmark}};
  obs.R = Eigen::Vector2d(0.01, 3e-4).asDiagonal();
  (void)z;
  return obs;
}

void BM_SparseUpdate(benchmark::State& state) {
  EkfSlam filter = make_filter(static_cast<int>(state.range(0)));
  ekfslam::LandmarkId id = 0;
  for (auto _ : state) {
    filter.update(range_bearing_observation(filter, id));
    id = (id + 7) % state.range(0);
  }
  state.counters["n"] = static_cast<double>(filter.dim());
}

void BM_DenseUpdate(benchmark::State& state) {
  EkfSlam filter = make_filter(static_cast<int>(state.range(0)));
  Eigen::MatrixXd P = filter.covariance();
  const Eigen::Index n = P.rows();
  const LinearizedObservation obs = range_bearing_observation(filter, 0);
  for (auto _ : state) {
    // The textbook form: dense H, dense gain, dense (I - K H) P product, O(n^3).
    Eigen::MatrixXd H = Eigen::MatrixXd::Zero(2, n);
    for (const auto& b : obs.H) H.block(b.row, b.col, b.J.rows(), b.J.cols()) = b.J;
    const Eigen::MatrixXd S = H * P * H.transpose() + obs.R;
    const Eigen::MatrixXd K = P * H.transpose() * S.inverse();
    const Eigen::MatrixXd I_KH = Eigen::MatrixXd::Identity(n, n) - K * H;
    P = I_KH * P;
    benchmark::DoNotOptimize(P.data());
  }
  state.counters["n"] = static_cast<double>(n);
}

void BM_Predict(benchmark::State& state) {
  EkfSlam filter = make_filter(static_cast<int>(state.range(0)));
  const Eigen::Vector2d odometry(1.0, 0.1);
  const Eigen::Matrix2d Q_u = Eigen::Vector2d(0.01, 0.001).asDiagonal();
  for (auto _ : state) {
    Eigen::Matrix3d F;
    Eigen::Matrix<double, 3, 2> G;
    const Eigen::Vector3d next =
        ekfslam::models::unicycle_predict(filter.platform_mean(), odometry, 0.1, &F, &G);
    filter.predict(next, F, G * Q_u * G.transpose());
  }
  state.counters["n"] = static_cast<double>(filter.dim());
}

BENCHMARK(BM_SparseUpdate)->Arg(10)->Arg(100)->Arg(1000)->Arg(3000)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Predict)->Arg(10)->Arg(100)->Arg(1000)->Arg(3000)->Unit(benchmark::kMicrosecond);
// Dense is O(n^3): 3000 landmarks would take minutes per iteration.
BENCHMARK(BM_DenseUpdate)->Arg(10)->Arg(100)->Arg(1000)->Unit(benchmark::kMicrosecond)
    ->MinTime(2.0);

// Collects per-benchmark times so the ratios come from this very run.
class RatioReporter : public ekfslam::bench::TimingReporter {
 public:
  void print_ratios() const {
    const auto get = [&](const std::string& name) { return cpu_time(name); };  // us
    const auto size = [&](const std::string& name) { return counter(name, "n"); };
    std::printf("\n== ratios from this run (CPU time) ==\n");
    for (int N : {10, 100, 1000}) {
      const std::string arg = fmt::format("/{}", N);
      std::printf("dense / sparse update at N=%-5d : %10.1f x\n", N,
                  get("BM_DenseUpdate" + arg) / get("BM_SparseUpdate" + arg));
    }
    const std::pair<int, int> growth[] = {{100, 1000}, {1000, 3000}};
    for (auto [a, b] : growth) {
      const std::string sa = fmt::format("/{}", a), sb = fmt::format("/{}", b);
      const double n_ratio = size("BM_SparseUpdate" + sb) / size("BM_SparseUpdate" + sa);
      std::printf("N %d -> %d (n x%.2f): update x%.2f (n^2 predicts x%.2f), predict x%.2f (n predicts x%.2f)\n",
                  a, b, n_ratio, get("BM_SparseUpdate" + sb) / get("BM_SparseUpdate" + sa),
                  n_ratio * n_ratio, get("BM_Predict" + sb) / get("BM_Predict" + sa), n_ratio);
    }
    std::printf("sparse update at N=1000: %.3f ms CPU time (target < 2 ms)\n",
                get("BM_SparseUpdate/1000") / 1000.0);
  }
};

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  reporter.print_ratios();
  benchmark::Shutdown();
  return 0;
}
