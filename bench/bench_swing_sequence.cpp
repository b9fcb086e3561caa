// Frame rate of the whole swing-angle pipeline (pipelines/swing/swing_slam.hpp: image
// decoding, front end, cluster matching, eq. 6, EKF) over a sequence, on one core
// (cv::setNumThreads(1)), from process CPU time. In the same process two baselines over
// the same frames: the front end alone (Harris, NCC stereo, SIFT per frame, images decoded
// beforehand, not timed) and the image decoding alone (cv::imread of both images), printed
// as ratios, and the frame rate against the paper's 4 Hz (1.8 GHz Core 2).
//
//   bench_swing_sequence [--sequence DIR] [--max-frames N]
// Default sequence: swing_sample in the datasets dir ($EKFSLAM_DATASETS overrides).
// A plain main, not a Google Benchmark loop: one pass over a sequence is the measurement.

#include <fmt/format.h>

#include <cstdlib>
#include <ctime>
#include <exception>
#include <filesystem>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "ekfslam/core/heap_tuning.hpp"
#include "ekfslam/pipelines/swing/swing_front_end.hpp"
#include "ekfslam/pipelines/swing/swing_slam.hpp"
#include "ekfslam/vision/evaluation/stereo_datasets.hpp"

namespace {

namespace sw = ekfslam::pipelines::swing;

double process_cpu_seconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

int run(int argc, char** argv) {
  std::filesystem::path sequence_dir = ekfslam::vision::shared_datasets_dir() / "swing_sample";
  int max_frames = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--sequence" && i + 1 < argc) {
      sequence_dir = argv[++i];
    } else if (arg == "--max-frames" && i + 1 < argc) {
      max_frames = std::atoi(argv[++i]);
    } else {
      fmt::print(stderr, "usage: {} [--sequence DIR] [--max-frames N]\n", argv[0]);
      return 2;
    }
  }
  const sw::SwingSequence sequence = sw::read_swing_sequence(sequence_dir);
  std::vector<sw::SwingSequenceFrame> frames = sequence.frames;
  if (max_frames > 0 && static_cast<std::size_t>(max_frames) < frames.size()) {
    frames.resize(static_cast<std::size_t>(max_frames));
  }
  const double n = static_cast<double>(frames.size());

  // 1. The whole pipeline.
  sw::SwingSlamOptions options;
  options.max_frames = max_frames;
  const double pipeline_start = process_cpu_seconds();
  const sw::SwingSlamResult result = sw::run_swing_slam(sequence, options);
  const double pipeline_s = process_cpu_seconds() - pipeline_start;
  const double pipeline_frames = static_cast<double>(result.frames.size());

  // 2. Image decoding alone.
  int decoded = 0;
  const double decode_start = process_cpu_seconds();
  for (const sw::SwingSequenceFrame& f : frames) {
    const cv::Mat left = cv::imread(f.left_image.string(), cv::IMREAD_GRAYSCALE);
    const cv::Mat right = cv::imread(f.right_image.string(), cv::IMREAD_GRAYSCALE);
    decoded += (!left.empty() && !right.empty()) ? 1 : 0;
  }
  const double decode_s = process_cpu_seconds() - decode_start;

  // 3. The front end alone, on frames decoded outside the timed part (in chunks, to keep
  // the memory small on long sequences).
  sw::SwingFrontEnd front_end(sequence.rig, options.front_end);
  double front_end_s = 0.0;
  double features = 0.0;
  constexpr std::size_t kChunk = 50;
  for (std::size_t begin = 0; begin < frames.size(); begin += kChunk) {
    std::vector<std::pair<cv::Mat, cv::Mat>> images;
    for (std::size_t i = begin; i < std::min(frames.size(), begin + kChunk); ++i) {
      cv::Mat left = cv::imread(frames[i].left_image.string(), cv::IMREAD_GRAYSCALE);
      cv::Mat right = cv::imread(frames[i].right_image.string(), cv::IMREAD_GRAYSCALE);
      if (sw::assess_frame(left) != sw::FrameQuality::kGood ||
          sw::assess_frame(right) != sw::FrameQuality::kGood || left.cols != sequence.rig.width ||
          left.rows != sequence.rig.height || right.size() != left.size()) {
        continue;
      }
      images.emplace_back(std::move(left), std::move(right));
    }
    const double start = process_cpu_seconds();
    for (const auto& [left, right] : images) {
      features += static_cast<double>(front_end.detect(left, right).size());
    }
    front_end_s += process_cpu_seconds() - start;
  }

  fmt::print("bench_swing_sequence: {} ({} frames, {}x{}), one core, process CPU time\n",
             sequence_dir.string(), frames.size(), sequence.rig.width, sequence.rig.height);
  fmt::print("  pipeline    {:7.3f} s  {:6.1f} frames/s  ({} frames{}, {} clusters)\n", pipeline_s,
             pipeline_frames / pipeline_s, result.frames.size(),
             result.failure.empty() ? "" : ", stopped: " + result.failure, result.landmarks.size());
  fmt::print("  front end   {:7.3f} s  {:6.1f} frames/s  ({:.0f} 3D features/frame)\n", front_end_s,
             n / front_end_s, features / n);
  fmt::print("  decoding    {:7.3f} s  {:6.1f} frames/s  ({} pairs)\n", decode_s, n / decode_s,
             decoded);
  const double pipeline_per_frame = pipeline_s / pipeline_frames;
  fmt::print("  ratios: pipeline / front end {:.2f}, pipeline / decoding {:.2f} (per frame)\n",
             pipeline_per_frame / (front_end_s / n), pipeline_per_frame / (decode_s / n));
  fmt::print("  against the paper's 4 Hz: {:.1f}x\n", 1.0 / pipeline_per_frame / 4.0);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  cv::setNumThreads(1);  // one core, for us and for OpenCV
  ekfslam::keep_freed_images_in_heap();
  try {
    return run(argc, argv);
  } catch (const std::exception& e) {
    fmt::print(stderr, "bench_swing_sequence: {}\n", e.what());
    return 1;
  }
}
