#pragma once
// Evaluation of the stereo front end on real images (what `ekfslam stereo-eval`
// prints): sparse stereo accuracy against dense ground truth beside OpenCV's
// StereoSGBM and StereoBM read at the same pixels, corner stability over stereo
// sequences (Locally Maximal against Percent Threshold), and the epipolar error of a
// real rectification.

#include <Eigen/Geometry>
#include <cstddef>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "ekfslam/vision/corners.hpp"
#include "ekfslam/vision/stereo_matching.hpp"
#include "ekfslam/vision/stereo_rig.hpp"

namespace ekfslam::vision {

/// A ground-truth disparity image in Middlebury's convention: grey value = disparity ·
/// scale, 0 = unknown. Returns CV_32F disparities in pixels, 0 where unknown. Throws
/// std::runtime_error "<file>: ..." if unreadable or not single-channel.
cv::Mat read_disparity_ground_truth(const std::filesystem::path& file, double scale);

/// A grey image (colour converted); throws std::runtime_error "<file>: cannot read image".
cv::Mat read_gray_image(const std::filesystem::path& file);

struct DisparityErrors {
  std::size_t evaluated = 0;      ///< pixels with ground truth in the set
  std::size_t valid = 0;          ///< of those, where the method gave a disparity
  std::size_t within_1px = 0;     ///< valid and |d - d_gt| <= 1
  double share_within_1px = 0.0;  ///< within_1px / evaluated (a missing disparity is a miss)
  double rms = 0.0;               ///< over the valid ones
  double rms_within_1px = 0.0;    ///< over the ones within 1 px
  double mean_abs = 0.0;
};

struct SparseStereoOptions {
  int half_window = 4;  ///< W of the Locally Maximal selection
  HarrisParams harris;
  StereoMatchParams matching;  ///< reference is forced to the left image (ground truth's)
  int sgbm_block_size = 5;
  int bm_block_size = 9;
};

struct SparseStereoReport {
  std::string name;
  int width = 0;
  int height = 0;
  int max_disparity = 0;
  std::size_t corners = 0;              ///< Locally Maximal corners in the left image
  std::size_t cross_validated_all = 0;  ///< matched and cross-validated, with or without GT
  std::size_t corners_with_ground_truth = 0;
  std::size_t cross_validated = 0;  ///< matched and cross-validated (with GT)
  DisparityErrors ours;             ///< at our cross-validated matches
  DisparityErrors sgbm_at_ours;     ///< StereoSGBM at the same pixels
  DisparityErrors bm_at_ours;       ///< StereoBM at the same pixels
  DisparityErrors sgbm_at_corners;  ///< StereoSGBM at every corner with GT
  DisparityErrors bm_at_corners;
  double ours_ms = 0.0;  ///< corners + matching, wall time
  double sgbm_ms = 0.0;
  double bm_ms = 0.0;
};

/// Locally Maximal corners in `left`, matched into `right` (rectified grey images),
/// against `ground_truth` (CV_32F pixels, 0 = unknown); disparities searched in
/// [0, max_disparity].
SparseStereoReport evaluate_sparse_stereo(const std::string& name, const cv::Mat& left,
                                          const cv::Mat& right, const cv::Mat& ground_truth,
                                          int max_disparity,
                                          const SparseStereoOptions& options = {});

/// A stereo sequence to judge: rectified grey frames and, where known, the left
/// (rectified) camera's pose in a world frame per frame.
struct StereoSequence {
  std::string name;
  RectifiedStereo rig;
  std::size_t frame_count = 0;
  std::function<std::pair<cv::Mat, cv::Mat>(std::size_t)> load;  ///< rectified left, right
  std::optional<std::vector<Eigen::Isometry3d>> T_world_left;
  int max_disparity = 64;
};

struct CountSummary {
  double mean = 0.0;
  std::size_t min = 0;
  std::size_t max = 0;
};

struct SelectionStability {
  CountSummary count;             ///< corners per frame
  double stereo_share = 0.0;      ///< matched and cross-validated / detected, over all frames
  double repeatability = 0.0;     ///< mean over consecutive pairs
  std::size_t repeat_tested = 0;  ///< corners warped into the next frame, all pairs
};

struct CornerStabilityReport {
  std::string name;
  std::size_t frames = 0;
  std::size_t pairs = 0;          ///< consecutive pairs with a motion
  std::string motion_source;      ///< "ground truth" or "stereo PnP (RANSAC)"
  double repeat_radius_px = 1.5;  ///< a warped corner is repeated within this radius
  SelectionStability locally_maximal;
  SelectionStability percent_threshold;
  std::vector<std::size_t> locally_maximal_counts;
  std::vector<std::size_t> percent_threshold_counts;
};

struct CornerStabilityOptions {
  int half_window = 4;
  double percent_fraction = 0.01;
  HarrisParams harris;
  StereoMatchParams matching;  ///< reference forced to the left image (the posed camera)
  double repeat_radius_px = 1.5;
  std::size_t max_frames = 0;  ///< 0: all
  bool show_progress = true;
};

CornerStabilityReport evaluate_corner_stability(const StereoSequence& sequence,
                                                const CornerStabilityOptions& options = {});

struct RectificationReport {
  std::string name;
  std::size_t frames = 0;
  std::size_t matches = 0;
  double rms_row_error = 0.0;  ///< px, v_right - v_left of matched corners
  double median_abs_row_error = 0.0;
  double mean_row_error = 0.0;
  double rms_row_error_unrectified = 0.0;  ///< the same corners, raw pixels (undistorted only)
  RectifiedStereo rectified;
};

/// Rectifies raw pairs with `rectifier`, takes Locally Maximal corners in the
/// rectified left image, finds each in the rectified right image in 2D (scanline NCC
/// for the start, then cv::calcOpticalFlowPyrLK free in both directions, forward-
/// backward checked), and reports the row difference.
RectificationReport evaluate_rectification(
    const std::string& name, const StereoRectifier& rectifier, std::size_t frame_count,
    const std::function<std::pair<cv::Mat, cv::Mat>(std::size_t)>& load_raw,
    int max_disparity = 64);

nlohmann::json to_json(const DisparityErrors& errors);
nlohmann::json to_json(const SparseStereoReport& report);
nlohmann::json to_json(const CornerStabilityReport& report);
nlohmann::json to_json(const RectificationReport& report);

}  // namespace ekfslam::vision
