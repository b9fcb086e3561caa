// compare_mrpt: MRPT's EKF-SLAM (mrpt::slam::CRangeBearingKFSLAM2D) and ekfslam on the
// same input, side by side. See docs/mrpt_comparison.md.
//
//   compare_mrpt --mode mrpt-demo|mrclam|victoria [--robot K] [--datasets DIR]

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <cstdlib>
#include <exception>

#include "comparison.hpp"

int main(int argc, char** argv) {
  using namespace ekfslam::mrpt_comparison;
  CLI::App app{"The same input through MRPT's CRangeBearingKFSLAM2D and ekfslam: accuracy and time per step"};
  std::string mode = "mrpt-demo";
  CommonOptions options;
  std::string datasets = EKFSLAM_DATASETS_DIR;
  if (const char* env = std::getenv("EKFSLAM_DATASETS")) datasets = env;
  app.add_option("--mode", mode, "mrpt-demo | mrclam | victoria")
      ->capture_default_str()
      ->check(CLI::IsMember({"mrpt-demo", "mrclam", "victoria"}));
  app.add_option("--robot", options.robot, "MRCLAM robot 1..5 (0 = all five)")
      ->capture_default_str()
      ->check(CLI::Range(0, 5));
  app.add_option("--datasets", datasets, "Folder holding mrpt/, mrclam/ and victoria_park/")->capture_default_str();
  app.add_option("--mrpt-config", options.mrpt_config,
                 "MRPT .ini with [RangeBearingKFSLAM] and [RangeBearingKFSLAM_KalmanFilter] "
                 "(default: config_files/kf-slam/EKF-SLAM_test_2d.ini)");
  app.add_option("--max-steps", options.max_steps, "Stop after this many filter steps (0 = all)")->capture_default_str();
  app.add_option("--mrpt-max-steps", options.mrpt_max_steps,
                 "victoria: run MRPT on the first N scans only (its cost grows with the cube of the map); "
                 "ekfslam's figures are given over the same scans and over all of them (0 = MRPT on all)")
      ->capture_default_str();
  app.add_option("--association", options.association, "victoria: jcbb | nn (MRPT assocJCBB / assocNN)")
      ->capture_default_str()
      ->check(CLI::IsMember({"jcbb", "nn"}));
  app.add_option("--repeat", options.repeat, "Run each filter this many times and keep the fastest timing")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000));
  app.add_option("--mrpt-kf-method", options.kf_method,
                 "Override the ini's [RangeBearingKFSLAM_KalmanFilter] method: kfEKFNaive | kfEKFAlaDavison")
      ->check(CLI::IsMember({"kfEKFNaive", "kfEKFAlaDavison"}));
  CLI11_PARSE(app, argc, argv);
  options.datasets = datasets;
  try {
    if (mode == "mrpt-demo") return run_mrpt_demo_mode(options);
    if (mode == "mrclam") return run_mrclam_mode(options);
    return run_victoria_mode(options);
  } catch (const std::exception& e) {
    fmt::print(stderr, "compare_mrpt: {}\n", e.what());
    return 1;
  }
}
