// `ekfslam klt-eval`: the KOALA front end (Shi-Tomasi windows, affine KLT, midpoint
// triangulation) on real stereo images: on EuRoC the spread of triangulated
// landmarks over the nearly static frames beside the covariance the pixel noise
// predicts; on KITTI city the KLT track survival over 10 and 49 frames and the
// left-right cross-check, beside cv::calcOpticalFlowPyrLK on the same windows.

#include <fmt/format.h>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <string>

#include "commands.hpp"
#include "ekfslam/io/euroc.hpp"
#include "ekfslam/vision/evaluation/klt_stereo_real.hpp"
#include "ekfslam/vision/evaluation/stereo_datasets.hpp"

namespace ekfslam::app {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using namespace ekfslam::vision;

struct KltEvalOptions {
  std::string datasets;
  std::string out;
  double pixel_sigma = RealKltOptions{}.pixel_sigma;
  double max_dissimilarity = RealKltOptions{}.klt.max_dissimilarity;
  bool skip_euroc = false;
};

void run_klt_eval(const KltEvalOptions& options) {
  const fs::path datasets = options.datasets.empty() ? shared_datasets_dir() : fs::path(options.datasets);
  RealKltOptions klt;
  klt.pixel_sigma = options.pixel_sigma;
  klt.klt.max_dissimilarity = options.max_dissimilarity;
  json report;

  if (!options.skip_euroc) {
  std::cerr << "EuRoC V1_01: tracking and triangulating 40 frames...\n";
  const EurocStereoSequence euroc = read_euroc_stereo(datasets / "euroc_V1_01_easy_micro");
  const TriangulationSpreadFigures spread = euroc_triangulation_spread(euroc, klt);
  std::cout << fmt::format(
      "EuRoC V1_01 (raw distorted cam0/cam1, Vicon world frame), {} frames, {} windows, {} "
      "landmarks in >= {} frames (median {})\n"
      "  median depth {:.2f} m, rays meet within {:.2f} mm (median common perpendicular)\n"
      "  spread along depth {:.2f} mm (predicted {:.2f}), across {:.2f} mm (predicted {:.2f})\n"
      "  NEES about each landmark's mean: {:.2f} (3 if consistent) with pixel sigma {:.3f} px; "
      "consistent sigma {:.3f} px\n"
      "  sigma that fits the spread: {:.3f} px along depth (disparity), {:.3f} px across\n",
      spread.frames, spread.windows, spread.landmarks, klt.min_frames,
      spread.median_frames_per_landmark, spread.median_depth_m, spread.median_segment_mm,
      spread.median_spread_depth_mm, spread.median_predicted_depth_mm,
      spread.median_spread_lateral_mm, spread.median_predicted_lateral_mm, spread.nees_mean,
      spread.model_pixel_sigma, spread.fitted_pixel_sigma, spread.fitted_pixel_sigma_depth,
      spread.fitted_pixel_sigma_lateral);
  report["euroc_spread"] = {{"frames", spread.frames},
                            {"windows", spread.windows},
                            {"landmarks", spread.landmarks},
                            {"median_depth_m", spread.median_depth_m},
                            {"median_spread_depth_mm", spread.median_spread_depth_mm},
                            {"median_predicted_depth_mm", spread.median_predicted_depth_mm},
                            {"median_spread_lateral_mm", spread.median_spread_lateral_mm},
                            {"median_predicted_lateral_mm", spread.median_predicted_lateral_mm},
                            {"nees_mean", spread.nees_mean},
                            {"model_pixel_sigma", spread.model_pixel_sigma},
                            {"fitted_pixel_sigma", spread.fitted_pixel_sigma},
                            {"fitted_pixel_sigma_depth", spread.fitted_pixel_sigma_depth},
                            {"fitted_pixel_sigma_lateral", spread.fitted_pixel_sigma_lateral}};
  }

  std::cerr << "KITTI city: tracking 50 frames with both trackers...\n";
  const StereoSequence kitti =
      image_folder_sequence("kitti_city", datasets / "kitti_city_stereo" / "left",
                            datasets / "kitti_city_stereo" / "right", kitti_2011_09_26_rig(), 128);
  std::vector<TrackerSurvivalFigures> survival = track_survival(kitti, klt);
  // Ours once more without the dissimilarity check, to show what the check removes.
  RealKltOptions unchecked = klt;
  unchecked.klt.max_dissimilarity = 0.0;
  TrackerSurvivalFigures without_check = track_survival(kitti, unchecked).front();
  without_check.tracker += ", no dissimilarity check";
  survival.insert(survival.begin() + 1, without_check);
  std::cout << fmt::format("KITTI city, {} frames, {} windows in the first left image\n",
                           kitti.frame_count, survival.front().windows);
  std::cout << fmt::format("  {:<48} {:>10} {:>10} {:>14} {:>12} {:>10}\n", "tracker",
                           "alive@10", fmt::format("alive@{}", survival.front().last_step),
                           "L-R cross-chk", "on epipolar", "row err");
  for (const TrackerSurvivalFigures& f : survival) {
    std::cout << fmt::format("  {:<48} {:>9.1f}% {:>9.1f}% {:>13.1f}% {:>11.1f}% {:>7.3f} px\n",
                             f.tracker, 100.0 * f.survival_10, 100.0 * f.survival_last,
                             100.0 * f.cross_check_pass, 100.0 * f.epipolar_share,
                             f.median_row_error_px);
    std::string failures;
    for (const auto& [why, count] : f.stereo_failures) {
      failures += fmt::format(" {} {},", why, count);
    }
    std::cout << fmt::format("    left-right failures:{}\n", failures);
    report["kitti_survival"].push_back({{"tracker", f.tracker},
                                        {"windows", f.windows},
                                        {"survival_10", f.survival_10},
                                        {"survival_last", f.survival_last},
                                        {"last_step", f.last_step},
                                        {"stereo_windows", f.stereo_windows},
                                        {"cross_check_pass", f.cross_check_pass},
                                        {"epipolar_share", f.epipolar_share},
                                        {"median_row_error_px", f.median_row_error_px}});
  }
  if (!options.out.empty()) {
    fs::create_directories(options.out);
    std::ofstream(fs::path(options.out) / "klt_eval.json") << report.dump(2) << '\n';
  }
}

}  // namespace

void register_klt_eval_command(CLI::App& app) {
  auto options = std::make_shared<KltEvalOptions>();
  CLI::App* command = app.add_subcommand(
      "klt-eval",
      "KOALA front end on real stereo: EuRoC triangulation spread vs predicted covariance, "
      "KITTI city KLT survival and left-right cross-check beside OpenCV's pyramidal LK");
  command->add_option("--datasets", options->datasets,
                      "shared datasets folder (default: $EKFSLAM_DATASETS or the build's)");
  command->add_option("--pixel-sigma", options->pixel_sigma, "KLT position noise model (px)")
      ->capture_default_str();
  command
      ->add_option("--max-dissimilarity", options->max_dissimilarity,
                   "our KLT's residual bound (RMS / template sigma; <= 0: off)")
      ->capture_default_str();
  command->add_flag("--skip-euroc", options->skip_euroc, "only the KITTI figures");
  command->add_option("--out", options->out, "folder for klt_eval.json");
  command->callback([options]() { run_klt_eval(*options); });
}

}  // namespace ekfslam::app
