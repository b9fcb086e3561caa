// KLT and SIFT-descriptor costs on one 512x384 real image (opencv_samples
// box_in_scene, the shovel camera's size) with ~600 Shi-Tomasi corners, beside
// OpenCV's equivalents in the same run:
//   our affine KLT, our translation KLT, cv::calcOpticalFlowPyrLK (21x21, 3 levels);
//   our SIFT descriptors at the corners, cv::SIFT::compute at the same keypoints;
//   brute-force ratio-test matching of 600 x 600 descriptors.
// After the runs it prints the ratios. `bench_klt --accuracy` prints the KLT
// accuracy figures (klt_accuracy.hpp) instead of timing.
//
// OpenCV runs single-threaded (cv::setNumThreads(1)): the budget is one core.

#include <benchmark/benchmark.h>
#include <fmt/format.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <map>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>
#include <stdexcept>

#include "ekfslam/vision/descriptors.hpp"
#include "ekfslam/vision/evaluation/klt_accuracy.hpp"
#include "ekfslam/vision/klt.hpp"
#include "timing_reporter.hpp"

namespace {

using namespace ekfslam::vision;
namespace fs = std::filesystem;

fs::path datasets_dir() {
  if (const char* from_environment = std::getenv("EKFSLAM_DATASETS")) return from_environment;
  return EKFSLAM_DATASETS_DIR;
}

struct Scene {
  cv::Mat first;
  cv::Mat second;
  std::vector<cv::Point2f> points;
};

const Scene& scene() {
  static const Scene s = [] {
    Scene scene;
    const fs::path path = datasets_dir() / "opencv_samples" / "homography" / "box_in_scene.png";
    const cv::Mat image = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
    if (image.empty()) throw std::runtime_error("bench_klt: cannot read " + path.string());
    cv::GaussianBlur(image, scene.first, cv::Size(), 0.7);
    const Eigen::Vector2d centre(0.5 * (image.cols - 1), 0.5 * (image.rows - 1));
    scene.second = warp_affine_exact(
        scene.first, AffineWarp::about("bench", centre, -4.0, 0.97, 0.03, {2.5, -1.5}));
    cv::goodFeaturesToTrack(scene.first, scene.points, 600, 0.001, 5.0);
    return scene;
  }();
  return s;
}

void BM_KltAffine(benchmark::State& state) {
  const Scene& s = scene();
  KltTracker tracker;
  for (auto _ : state) {
    const KltPyramid a = tracker.make_pyramid(s.first);
    const KltPyramid b = tracker.make_pyramid(s.second);
    benchmark::DoNotOptimize(tracker.track(a, b, s.points));
  }
  state.counters["n"] = static_cast<double>(s.points.size());
}

void BM_KltTranslation(benchmark::State& state) {
  const Scene& s = scene();
  KltOptions options;
  options.affine = false;
  KltTracker tracker(options);
  for (auto _ : state) {
    const KltPyramid a = tracker.make_pyramid(s.first);
    const KltPyramid b = tracker.make_pyramid(s.second);
    benchmark::DoNotOptimize(tracker.track(a, b, s.points));
  }
  state.counters["n"] = static_cast<double>(s.points.size());
}

void BM_OpenCvPyrLK(benchmark::State& state) {
  const Scene& s = scene();
  for (auto _ : state) {
    std::vector<cv::Point2f> next;
    std::vector<unsigned char> found;
    std::vector<float> error;
    cv::calcOpticalFlowPyrLK(
        s.first, s.second, s.points, next, found, error, cv::Size(21, 21), 3,
        cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01));
    benchmark::DoNotOptimize(next.data());
  }
  state.counters["n"] = static_cast<double>(s.points.size());
}

void BM_SiftDescriptorsOurs(benchmark::State& state) {
  const Scene& s = scene();
  SiftDescriptorExtractor extractor;
  for (auto _ : state) benchmark::DoNotOptimize(extractor.compute(s.first, s.points));
  state.counters["n"] = static_cast<double>(s.points.size());
}

void BM_SiftDescriptorsOpenCv(benchmark::State& state) {
  const Scene& s = scene();
  SiftDescriptorExtractor extractor;
  const SiftDescriptors ours = extractor.compute(s.first, s.points);
  std::vector<cv::KeyPoint> keypoints;
  for (std::size_t k = 0; k < s.points.size(); ++k) {
    keypoints.push_back(extractor.keypoint(s.points[k], ours.angles_deg[k]));
  }
  const cv::Ptr<cv::SIFT> sift = cv::SIFT::create();
  for (auto _ : state) {
    cv::Mat descriptors;
    std::vector<cv::KeyPoint> copy = keypoints;
    sift->compute(s.first, copy, descriptors);
    benchmark::DoNotOptimize(descriptors.data);
  }
  state.counters["n"] = static_cast<double>(s.points.size());
}

void BM_MatchRatioTest(benchmark::State& state) {
  const Scene& s = scene();
  SiftDescriptorExtractor extractor;
  const cv::Mat a = extractor.compute(s.first, s.points).descriptors;
  const cv::Mat b = extractor.compute(s.second, s.points).descriptors;
  for (auto _ : state) benchmark::DoNotOptimize(match_ratio_test(a, b));
  state.counters["n"] = static_cast<double>(s.points.size());
}

BENCHMARK(BM_KltAffine)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_KltTranslation)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_OpenCvPyrLK)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_SiftDescriptorsOurs)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_SiftDescriptorsOpenCv)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_MatchRatioTest)->Unit(benchmark::kMillisecond);

// Collects per-benchmark CPU times so the ratios come from this very run.
class RatioReporter : public ekfslam::bench::TimingReporter {
 public:
  void print_ratios() const {
    const auto get = [&](const std::string& name) { return cpu_time(name); };  // ms
    std::printf("\n== ratios from this run (CPU time, %zu points, 512x384) ==\n",
                scene().points.size());
    std::printf("affine KLT / OpenCV pyrLK        : %6.2f x\n",
                get("BM_KltAffine") / get("BM_OpenCvPyrLK"));
    std::printf("translation KLT / OpenCV pyrLK   : %6.2f x\n",
                get("BM_KltTranslation") / get("BM_OpenCvPyrLK"));
    std::printf("our SIFT descriptors / cv::SIFT  : %6.2f x  (ours %.2f ms)\n",
                get("BM_SiftDescriptorsOurs") / get("BM_SiftDescriptorsOpenCv"),
                get("BM_SiftDescriptorsOurs"));
  }
};

}  // namespace

int main(int argc, char** argv) {
  cv::setNumThreads(1);
  if (argc > 1 && std::strcmp(argv[1], "--accuracy") == 0) {
    std::cout << format_klt_accuracy(evaluate_klt_accuracy(datasets_dir().string()));
    return 0;
  }
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  reporter.print_ratios();
  benchmark::Shutdown();
  return 0;
}
