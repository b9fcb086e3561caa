// `ekfslam stereo-eval`: the stereo front end measured on the shared real data sets
// (Middlebury and OpenCV's aloe for sparse accuracy against ground truth, KITTI city,
// EuRoC and swing_sample for corner stability, EuRoC for a real rectification), or
// sparse accuracy on any rectified pair given with --left/--right.

#include <fmt/format.h>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "commands.hpp"
#include "ekfslam/io/euroc.hpp"
#include "ekfslam/vision/evaluation/klt_accuracy.hpp"
#include "ekfslam/vision/evaluation/stereo_datasets.hpp"
#include "ekfslam/vision/evaluation/stereo_evaluation.hpp"

namespace ekfslam::app {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using namespace ekfslam::vision;

struct StereoEvalOptions {
  std::string datasets;
  std::string left;
  std::string right;
  std::string ground_truth;
  double ground_truth_scale = 1.0;
  int max_disparity = 64;
  std::string out;
  std::size_t max_frames = 0;
  int half_window = 4;
};

std::string percent(double share) { return fmt::format("{:5.1f} %", 100.0 * share); }

void print_sparse(const SparseStereoReport& r) {
  std::cout << fmt::format(
      "{:<8} {}x{}  {} corners ({} cross-validated), {} with ground truth, {} of them "
      "cross-validated ({})\n",
      r.name, r.width, r.height, r.corners, r.cross_validated_all, r.corners_with_ground_truth,
      r.cross_validated,
      percent(r.corners_with_ground_truth > 0 ? static_cast<double>(r.cross_validated) /
                                                    static_cast<double>(r.corners_with_ground_truth)
                                              : 0.0));
  const auto row = [](const std::string& what, const DisparityErrors& e) {
    std::cout << fmt::format(
        "  {:<28} within 1 px {}  ({:4}/{:4}, {:4} without disparity)  RMS {:6.3f} px  RMS of "
        "inliers {:5.3f} px\n",
        what, percent(e.share_within_1px), e.within_1px, e.evaluated, e.evaluated - e.valid, e.rms,
        e.rms_within_1px);
  };
  row("ours (NCC 5x5, cross-check)", r.ours);
  row("StereoSGBM at our matches", r.sgbm_at_ours);
  row("StereoBM at our matches", r.bm_at_ours);
  row("StereoSGBM at all corners", r.sgbm_at_corners);
  row("StereoBM at all corners", r.bm_at_corners);
  std::cout << fmt::format(
      "  time: ours {:.2f} ms (corners + matching), SGBM {:.2f} ms, BM {:.2f} ms (dense)\n",
      r.ours_ms, r.sgbm_ms, r.bm_ms);
}

void print_stability(const CornerStabilityReport& r) {
  std::cout << fmt::format("{}: {} frames, {} consecutive pairs, motion from {}\n", r.name,
                           r.frames, r.pairs, r.motion_source);
  const auto row = [&](const std::string& what, const SelectionStability& s) {
    std::cout << fmt::format(
        "  {:<18} corners/frame mean {:7.1f}  min {:5}  max {:5}   stereo-matched {}   "
        "repeatability {} (within {:.1f} px, {} tested)\n",
        what, s.count.mean, s.count.min, s.count.max, percent(s.stereo_share),
        percent(s.repeatability), r.repeat_radius_px, s.repeat_tested);
  };
  row("Locally Maximal", r.locally_maximal);
  row("Percent Threshold", r.percent_threshold);
}

void print_rectification(const RectificationReport& r) {
  std::cout << fmt::format(
      "{}: rectified f {:.3f} px, cx {:.3f}, cy {:.3f}, baseline {:.5f} m; {} frames, {} "
      "matched corners\n  row (epipolar) error: RMS {:.3f} px, median |e| {:.3f} px, mean "
      "{:+.3f} px;  the same matches in raw pixels: RMS {:.2f} px\n",
      r.name, r.rectified.f, r.rectified.cx, r.rectified.cy, r.rectified.baseline, r.frames,
      r.matches, r.rms_row_error, r.median_abs_row_error, r.mean_row_error,
      r.rms_row_error_unrectified);
}

void write_json(const std::string& out, const json& summary) {
  if (out.empty()) return;
  fs::create_directories(out);
  const fs::path file = fs::path(out) / "stereo_eval.json";
  std::ofstream stream(file);
  if (!stream) throw std::runtime_error(fmt::format("{}: cannot write", file.string()));
  stream << summary.dump(2) << "\n";
  std::cout << "wrote " << file.string() << "\n";
}

void run_pair(const StereoEvalOptions& options) {
  const cv::Mat left = read_gray_image(options.left);
  const cv::Mat right = read_gray_image(options.right);
  if (left.size() != right.size()) {
    throw std::runtime_error(fmt::format("{} and {} differ in size", options.left, options.right));
  }
  cv::Mat truth;
  if (options.ground_truth.empty()) {
    // No ground truth: every pixel unknown; the corner and match counts still print.
    truth = cv::Mat::zeros(left.size(), CV_32F);
  } else {
    truth = read_disparity_ground_truth(options.ground_truth, options.ground_truth_scale);
    if (truth.size() != left.size()) {
      throw std::runtime_error(
          fmt::format("{}: ground truth size differs from the images", options.ground_truth));
    }
  }
  SparseStereoOptions sparse;
  sparse.half_window = options.half_window;
  const SparseStereoReport report =
      evaluate_sparse_stereo(fs::path(options.left).filename().string(), left, right, truth,
                             options.max_disparity, sparse);
  print_sparse(report);
  write_json(options.out, json{{"sparse_stereo", json::array({to_json(report)})}});
}

void run_datasets(const StereoEvalOptions& options) {
  const fs::path datasets =
      options.datasets.empty() ? shared_datasets_dir() : fs::path(options.datasets);
  json summary;
  SparseStereoOptions sparse;
  sparse.half_window = options.half_window;

  std::cout << "== (a) sparse stereo accuracy at Locally Maximal corners (W = "
            << options.half_window << ") ==\n";
  summary["sparse_stereo"] = json::array();
  for (const GroundTruthPair& pair : middlebury_pairs(datasets)) {
    const SparseStereoReport report = evaluate_sparse_stereo(
        pair.name, read_gray_image(pair.left), read_gray_image(pair.right),
        read_disparity_ground_truth(pair.ground_truth, pair.ground_truth_scale), pair.max_disparity,
        sparse);
    print_sparse(report);
    summary["sparse_stereo"].push_back(to_json(report));
  }

  std::cout << "\n== (b) corner stability: Locally Maximal vs Percent Threshold (1 %) ==\n";
  CornerStabilityOptions stability;
  stability.half_window = options.half_window;
  stability.max_frames = options.max_frames;
  summary["corner_stability"] = json::array();
  const EurocStereoSequence euroc = read_euroc_stereo(datasets / "euroc_V1_01_easy_micro");
  const StereoRectifier euroc_rectifier(euroc.rig);
  const std::vector<StereoSequence> sequences = {
      image_folder_sequence("kitti_city_stereo", datasets / "kitti_city_stereo" / "left",
                            datasets / "kitti_city_stereo" / "right", kitti_2011_09_26_rig(), 128),
      euroc_rectified_sequence("euroc_V1_01_easy", euroc, euroc_rectifier, 64),
      kitti_layout_sequence("swing_sample", datasets / "swing_sample", 64),
  };
  for (const StereoSequence& sequence : sequences) {
    const CornerStabilityReport report = evaluate_corner_stability(sequence, stability);
    print_stability(report);
    summary["corner_stability"].push_back(to_json(report));
  }

  std::cout << "\n== (c) real rectification: EuRoC cam0/cam1 rectified with sensor.yaml ==\n";
  const RectificationReport rectification = evaluate_rectification(
      "euroc_V1_01_easy", euroc_rectifier,
      options.max_frames > 0 ? std::min(options.max_frames, euroc.frames.size())
                             : euroc.frames.size(),
      [&euroc](std::size_t k) {
        return std::make_pair(read_gray_image(euroc.frames.at(k).left_image),
                              read_gray_image(euroc.frames.at(k).right_image));
      });
  print_rectification(rectification);
  summary["rectification"] = to_json(rectification);

  std::cout << "\n== (d) KLT accuracy: exact affine warps of real frames, graffiti 1->3 ==\n";
  const KltAccuracyReport klt = evaluate_klt_accuracy(datasets.string());
  std::cout << format_klt_accuracy(klt);
  summary["klt"] = klt_accuracy_to_json(klt);

  write_json(options.out, summary);
}

}  // namespace

void register_stereo_eval_command(CLI::App& app) {
  auto options = std::make_shared<StereoEvalOptions>();
  CLI::App* command = app.add_subcommand(
      "stereo-eval",
      "Stereo front end on real images: sparse accuracy vs ground truth beside StereoSGBM/BM, "
      "corner stability (Locally Maximal vs Percent Threshold), EuRoC rectification");
  command->add_option("--datasets", options->datasets,
                      "shared datasets folder (default: $EKFSLAM_DATASETS or the build's)");
  command->add_option("--left", options->left, "left rectified image (with --right: one pair)");
  command->add_option("--right", options->right, "right rectified image");
  command->add_option("--gt", options->ground_truth,
                      "ground-truth disparity of the left image (Middlebury: 0 = unknown)");
  command
      ->add_option("--gt-scale", options->ground_truth_scale,
                   "grey value = disparity * scale (tsukuba 16, venus 8)")
      ->capture_default_str();
  command
      ->add_option("--max-disparity", options->max_disparity,
                   "largest disparity searched, for --left/--right")
      ->capture_default_str();
  command->add_option("--half-window", options->half_window, "W of the Locally Maximal selection")
      ->capture_default_str();
  command->add_option("--max-frames", options->max_frames, "frames per sequence (0: all)")
      ->capture_default_str();
  command->add_option("--out", options->out, "folder for stereo_eval.json");
  command->callback([options]() {
    if (options->left.empty() != options->right.empty()) {
      throw std::invalid_argument("stereo-eval: give both --left and --right, or neither");
    }
    if (!options->ground_truth.empty() && options->left.empty()) {
      throw std::invalid_argument("stereo-eval: --gt needs --left and --right");
    }
    if (!options->left.empty()) {
      run_pair(*options);
    } else {
      run_datasets(*options);
    }
  });
}

}  // namespace ekfslam::app
