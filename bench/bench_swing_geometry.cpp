// Cost of the Feature Cluster pose (eq. 6 of the swing-angle paper: Gauss-Newton with
// geometric verification, pipelines/swing/cluster_pose.hpp) for 100 and 350 matches with
// 25 % outliers (stereo noise 1 cm lateral / 4 cm depth at 2-3 m), beside two baselines on
// the same matches in the same run: a plain SVD Kabsch fit of all matches (no rejection:
// the lower bound of one closed-form solve) and cv::estimateAffine3D (RANSAC, 5 cm
// threshold, a 12-parameter affine model). After the runs it prints the ratios and the
// translation errors (counter "err_mm").
//
// OpenCV runs single-threaded (cv::setNumThreads(1)): the budget is one core.

#include <benchmark/benchmark.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <cstdio>
#include <map>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <random>
#include <string>
#include <vector>

#include "ekfslam/core/so3.hpp"
#include "ekfslam/pipelines/swing/cluster_pose.hpp"
#include "timing_reporter.hpp"

namespace {

using ekfslam::pipelines::swing::ClusterPointMatch;

struct Scenario {
  std::vector<ClusterPointMatch> matches;
  Eigen::Vector3d translation;
  Eigen::Matrix3d rotation;
  std::vector<cv::Point3f> cluster_cv;
  std::vector<cv::Point3f> camera_cv;
};

Scenario make_scenario(int count) {
  std::mt19937 rng(static_cast<unsigned>(count));
  std::uniform_real_distribution<double> lateral(-1.2, 1.2);
  std::uniform_real_distribution<double> depth(2.0, 3.0);
  std::uniform_real_distribution<double> uniform01(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  Scenario s;
  s.rotation = ekfslam::so3::exp(Eigen::Vector3d(0.05, 0.25, -0.03));
  s.translation = Eigen::Vector3d(0.3, -0.05, 0.2);
  for (int k = 0; k < count; ++k) {
    ClusterPointMatch match;
    match.cluster_point = Eigen::Vector3d(lateral(rng), 0.6 * lateral(rng), depth(rng));
    const Eigen::Vector3d seen = s.rotation * match.cluster_point + s.translation;
    const Eigen::Vector3d ray = seen.normalized();
    match.camera_covariance =
        1e-4 * Eigen::Matrix3d::Identity() + (16e-4 - 1e-4) * ray * ray.transpose();
    const Eigen::LLT<Eigen::Matrix3d> llt(match.camera_covariance);
    match.camera_point =
        seen + llt.matrixL() * Eigen::Vector3d(normal(rng), normal(rng), normal(rng));
    if (k % 4 == 0) {  // 25 % outliers, 15-50 cm off
      match.camera_point += (0.15 + 0.35 * uniform01(rng)) *
                            Eigen::Vector3d(normal(rng), normal(rng), normal(rng)).normalized();
    }
    s.matches.push_back(match);
    s.cluster_cv.emplace_back(static_cast<float>(match.cluster_point.x()),
                              static_cast<float>(match.cluster_point.y()),
                              static_cast<float>(match.cluster_point.z()));
    s.camera_cv.emplace_back(static_cast<float>(match.camera_point.x()),
                             static_cast<float>(match.camera_point.y()),
                             static_cast<float>(match.camera_point.z()));
  }
  return s;
}

const Scenario& scenario(int count) {
  static std::map<int, Scenario> cache;
  auto it = cache.find(count);
  if (it == cache.end()) it = cache.emplace(count, make_scenario(count)).first;
  return it->second;
}

void BM_ClusterPose(benchmark::State& state) {
  const Scenario& s = scenario(static_cast<int>(state.range(0)));
  ekfslam::pipelines::swing::ClusterPose pose;
  for (auto _ : state) {
    pose = ekfslam::pipelines::swing::estimate_cluster_pose(s.matches);
    benchmark::DoNotOptimize(pose.translation.data());
  }
  state.counters["err_mm"] = 1e3 * (pose.translation - s.translation).norm();
  state.counters["inliers"] = pose.inlier_count;
  state.counters["iterations"] = pose.iterations;
}

void BM_KabschSvd(benchmark::State& state) {
  const Scenario& s = scenario(static_cast<int>(state.range(0)));
  Eigen::Matrix3d rotation;
  Eigen::Vector3d translation;
  for (auto _ : state) {
    ekfslam::pipelines::swing::kabsch_fit(s.matches, {}, &rotation, &translation);
    benchmark::DoNotOptimize(translation.data());
  }
  state.counters["err_mm"] = 1e3 * (translation - s.translation).norm();
}

void BM_OpenCvEstimateAffine3D(benchmark::State& state) {
  const Scenario& s = scenario(static_cast<int>(state.range(0)));
  cv::Mat affine;
  std::vector<uchar> inliers;
  for (auto _ : state) {
    cv::estimateAffine3D(s.cluster_cv, s.camera_cv, affine, inliers, 0.05, 0.99);
    benchmark::DoNotOptimize(affine.data);
  }
  if (affine.rows == 3 && affine.cols == 4) {
    const Eigen::Vector3d translation(affine.at<double>(0, 3), affine.at<double>(1, 3),
                                      affine.at<double>(2, 3));
    state.counters["err_mm"] = 1e3 * (translation - s.translation).norm();
  }
}

BENCHMARK(BM_ClusterPose)->Arg(100)->Arg(350)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_KabschSvd)->Arg(100)->Arg(350)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_OpenCvEstimateAffine3D)->Arg(100)->Arg(350)->Unit(benchmark::kMicrosecond);

class RatioReporter : public ekfslam::bench::TimingReporter {
 public:
  void print_ratios() const {
    std::printf("\n== ratios from this run (CPU time, 25 %% outliers) ==\n");
    for (const char* n : {"100", "350"}) {
      const std::string arg(n);
      const double ours = cpu_time("BM_ClusterPose/" + arg);
      std::printf(
          "%s matches: cluster pose %.1f us (err %.1f mm) = %.2f x Kabsch SVD (err %.1f mm), "
          "%.3f x cv::estimateAffine3D (err %.1f mm)\n",
          n, ours, counter("BM_ClusterPose/" + arg, "err_mm"),
          ours / cpu_time("BM_KabschSvd/" + arg), counter("BM_KabschSvd/" + arg, "err_mm"),
          ours / cpu_time("BM_OpenCvEstimateAffine3D/" + arg),
          counter("BM_OpenCvEstimateAffine3D/" + arg, "err_mm"));
    }
  }
};

}  // namespace

int main(int argc, char** argv) {
  cv::setNumThreads(1);
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  reporter.print_ratios();
  benchmark::Shutdown();
  return 0;
}
