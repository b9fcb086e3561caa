// The stereo front end on one 512x384 swing_sample pair, on one core
// (cv::setNumThreads(1)): Harris + Locally Maximal corners in the right (reference)
// image, scanline NCC stereo of those corners (~600) into the left image, and the
// whole front end with part 2's SIFT descriptors; beside OpenCV's equivalents in the same run:
// cv::cornerHarris + a 1 % threshold, cv::goodFeaturesToTrack, and dense StereoBM / StereoSGBM on
// the pair, and cv::SIFT::compute at the matched corners beside part 2's descriptors. Prints the
// ratios after the runs (CPU time; median with --benchmark_repetitions).

#include <benchmark/benchmark.h>
#include <fmt/format.h>
#include <malloc.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <string>

#include "ekfslam/vision/corners.hpp"
#include "ekfslam/vision/descriptors.hpp"
#include "ekfslam/vision/evaluation/stereo_datasets.hpp"
#include "ekfslam/vision/evaluation/stereo_evaluation.hpp"
#include "ekfslam/vision/stereo_matching.hpp"
#include "timing_reporter.hpp"

namespace {

using namespace ekfslam::vision;

struct Pair {
  cv::Mat left;
  cv::Mat right;
};

// Frame 100: the house is swinging, sunlit and shadowed parts in view.
const Pair& swing_pair() {
  static const Pair pair = [] {
    const auto dir = shared_datasets_dir() / "swing_sample";
    return Pair{read_gray_image(dir / "image_0" / "000100.png"),
                read_gray_image(dir / "image_1" / "000100.png")};
  }();
  return pair;
}

const std::vector<Corner>& swing_corners() {
  static const std::vector<Corner> corners = detect_locally_maximal(swing_pair().right);
  return corners;
}

void BM_HarrisResponse(benchmark::State& state) {
  for (auto _ : state) {
    cv::Mat response = harris_response(swing_pair().right);
    benchmark::DoNotOptimize(response.data);
  }
}

void BM_LocallyMaximalCorners(benchmark::State& state) {
  std::size_t count = 0;
  for (auto _ : state) {
    const std::vector<Corner> corners = detect_locally_maximal(swing_pair().right);
    count = corners.size();
    benchmark::DoNotOptimize(corners.data());
  }
  state.counters["corners"] = static_cast<double>(count);
}

void BM_StereoMatching(benchmark::State& state) {
  const std::vector<Corner>& corners = swing_corners();
  std::size_t matched = 0;
  for (auto _ : state) {
    const std::vector<StereoMatch> matches =
        match_stereo(swing_pair().left, swing_pair().right, corners);
    matched = static_cast<std::size_t>(
        std::count_if(matches.begin(), matches.end(), [](const StereoMatch& m) { return m.ok(); }));
    benchmark::DoNotOptimize(matches.data());
  }
  state.counters["features"] = static_cast<double>(corners.size());
  state.counters["matched"] = static_cast<double>(matched);
}

std::vector<cv::Point2f> matched_points() {
  std::vector<cv::Point2f> points;
  for (const StereoMatch& m :
       match_stereo(swing_pair().left, swing_pair().right, swing_corners())) {
    if (m.ok()) {
      points.emplace_back(static_cast<float>(m.pixel.x()), static_cast<float>(m.pixel.y()));
    }
  }
  return points;
}

// Part 2's SIFT descriptors (vision/descriptors.hpp) at the stereo-matched corners.
void BM_Descriptors(benchmark::State& state) {
  const std::vector<cv::Point2f> points = matched_points();
  SiftDescriptorExtractor extractor;
  for (auto _ : state) {
    const SiftDescriptors descriptors = extractor.compute(swing_pair().right, points);
    benchmark::DoNotOptimize(descriptors.descriptors.data);
  }
  state.counters["features"] = static_cast<double>(points.size());
}

// OpenCV's SIFT descriptors at the same points (keypoints of the same support).
void BM_OpenCvSiftCompute(benchmark::State& state) {
  const std::vector<cv::Point2f> points = matched_points();
  SiftDescriptorExtractor extractor;
  std::vector<cv::KeyPoint> keypoints;
  for (const cv::Point2f& p : points) keypoints.push_back(extractor.keypoint(p, 0.0F));
  const cv::Ptr<cv::SIFT> sift = cv::SIFT::create();
  cv::Mat descriptors;
  for (auto _ : state) {
    std::vector<cv::KeyPoint> kept = keypoints;
    sift->compute(swing_pair().right, kept, descriptors);
    benchmark::DoNotOptimize(descriptors.data);
  }
  state.counters["features"] = static_cast<double>(points.size());
}

// Corners + stereo + 3D points with covariances + SIFT descriptors of the matched
// corners: the whole front end of the swing-angle paper (III-D).
void BM_FrontEnd(benchmark::State& state) {
  RectifiedStereo rig;
  rig.f = 400.0;
  rig.cx = 255.5;
  rig.cy = 191.5;
  rig.baseline = 0.12;
  rig.width = 512;
  rig.height = 384;
  std::size_t points = 0;
  SiftDescriptorExtractor extractor;
  std::vector<cv::Point2f> described;
  for (auto _ : state) {
    const std::vector<Corner> corners = detect_locally_maximal(swing_pair().right);
    const std::vector<StereoMatch> matches =
        match_stereo(swing_pair().left, swing_pair().right, corners);
    std::vector<StereoPoint> stereo_points;
    stereo_points.reserve(matches.size());
    for (const StereoMatch& m : matches) {
      if (m.ok() && m.disparity > 0.0) {
        stereo_points.push_back(stereo_point(rig, m.pixel.x(), m.pixel.y(), m.disparity));
      }
    }
    described.clear();
    for (const StereoMatch& m : matches) {
      if (m.ok() && m.disparity > 0.0) {
        described.emplace_back(static_cast<float>(m.pixel.x()), static_cast<float>(m.pixel.y()));
      }
    }
    const SiftDescriptors descriptors = extractor.compute(swing_pair().right, described);
    points = stereo_points.size();
    benchmark::DoNotOptimize(stereo_points.data());
    benchmark::DoNotOptimize(descriptors.descriptors.data);
  }
  state.counters["points"] = static_cast<double>(points);
}

void BM_OpenCvCornerHarrisThreshold(benchmark::State& state) {
  std::size_t count = 0;
  for (auto _ : state) {
    cv::Mat response;
    cv::cornerHarris(swing_pair().right, response, 3, 3, 0.04);
    double max_value = 0.0;
    cv::minMaxLoc(response, nullptr, &max_value);
    cv::Mat mask = response > 0.01 * max_value;
    count = static_cast<std::size_t>(cv::countNonZero(mask));
    benchmark::DoNotOptimize(mask.data);
  }
  state.counters["pixels"] = static_cast<double>(count);
}

void BM_OpenCvGoodFeaturesToTrack(benchmark::State& state) {
  std::vector<cv::Point2f> corners;
  for (auto _ : state) {
    cv::goodFeaturesToTrack(swing_pair().right, corners, 600, 0.01, 9.0);
    benchmark::DoNotOptimize(corners.data());
  }
  state.counters["corners"] = static_cast<double>(corners.size());
}

void BM_OpenCvStereoBM(benchmark::State& state) {
  const cv::Ptr<cv::StereoBM> bm = cv::StereoBM::create(64, 9);
  cv::Mat disparity;
  for (auto _ : state) {
    bm->compute(swing_pair().left, swing_pair().right, disparity);
    benchmark::DoNotOptimize(disparity.data);
  }
}

void BM_OpenCvStereoSGBM(benchmark::State& state) {
  const cv::Ptr<cv::StereoSGBM> sgbm =
      cv::StereoSGBM::create(0, 64, 5, 8 * 25, 32 * 25, 1, 63, 10, 100, 32);
  cv::Mat disparity;
  for (auto _ : state) {
    sgbm->compute(swing_pair().left, swing_pair().right, disparity);
    benchmark::DoNotOptimize(disparity.data);
  }
}

BENCHMARK(BM_HarrisResponse)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_LocallyMaximalCorners)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_StereoMatching)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Descriptors)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_FrontEnd)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_OpenCvSiftCompute)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_OpenCvCornerHarrisThreshold)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_OpenCvGoodFeaturesToTrack)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_OpenCvStereoBM)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_OpenCvStereoSGBM)->Unit(benchmark::kMillisecond);

class RatioReporter : public ekfslam::bench::TimingReporter {
 public:
  void print_ratios() const {
    const auto get = [&](const std::string& name) { return cpu_time(name); };  // ms
    std::printf("\n== from this run (CPU time, one core) ==\n");
    std::printf("front end (corners + stereo + 3D + SIFT descriptors): %.3f ms (target <= 8 ms)\n",
                get("BM_FrontEnd"));
    std::printf(
        "  of which Harris %.3f ms, Locally Maximal selection %.3f ms, stereo %.3f ms, "
        "descriptors %.3f ms\n",
        get("BM_HarrisResponse"), get("BM_LocallyMaximalCorners") - get("BM_HarrisResponse"),
        get("BM_StereoMatching"), get("BM_Descriptors"));
    std::printf("our descriptors / cv::SIFT::compute at the same points:        %.2f\n",
                get("BM_Descriptors") / get("BM_OpenCvSiftCompute"));
    std::printf("Locally Maximal corners / (cv::cornerHarris + 1 %% threshold): %.2f\n",
                get("BM_LocallyMaximalCorners") / get("BM_OpenCvCornerHarrisThreshold"));
    std::printf("Locally Maximal corners / cv::goodFeaturesToTrack:           %.2f\n",
                get("BM_LocallyMaximalCorners") / get("BM_OpenCvGoodFeaturesToTrack"));
    std::printf("our sparse stereo / StereoBM (dense):                          %.2f\n",
                get("BM_StereoMatching") / get("BM_OpenCvStereoBM"));
    std::printf("our sparse stereo / StereoSGBM (dense):                        %.2f\n",
                get("BM_StereoMatching") / get("BM_OpenCvStereoSGBM"));
    std::printf(
        "front end / (goodFeaturesToTrack + StereoBM):                  %.2f\n",
        get("BM_FrontEnd") / (get("BM_OpenCvGoodFeaturesToTrack") + get("BM_OpenCvStereoBM")));
  }
};

}  // namespace

int main(int argc, char** argv) {
  cv::setNumThreads(1);  // one core, for us and for OpenCV
  // Keep freed image buffers in the heap instead of returning them to the kernel:
  // otherwise every full-image allocation (ours and OpenCV's alike) pays fresh page
  // faults, which on this VM made one cv::cornerHarris cost 3-15 ms instead of ~1 ms
  // depending on the allocator's state. A running pipeline reaches the same state.
  mallopt(M_MMAP_THRESHOLD, 256 << 20);
  mallopt(M_TRIM_THRESHOLD, 512 << 20);
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  reporter.print_ratios();
  benchmark::Shutdown();
  return 0;
}
