#include "ekfslam/vision/evaluation/stereo_evaluation.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iostream>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>
#include <stdexcept>

namespace ekfslam::vision {
namespace fs = std::filesystem;

namespace {

using Clock = std::chrono::steady_clock;

double milliseconds_since(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

// Accumulates |d - d_gt| over a set of pixels.
class ErrorAccumulator {
 public:
  void add_missing() { ++errors_.evaluated; }
  void add(double error) {
    ++errors_.evaluated;
    ++errors_.valid;
    sum_sq_ += error * error;
    sum_abs_ += std::abs(error);
    if (std::abs(error) <= 1.0) {
      ++errors_.within_1px;
      sum_sq_within_ += error * error;
    }
  }
  DisparityErrors finish() const {
    DisparityErrors out = errors_;
    if (out.evaluated > 0) {
      out.share_within_1px =
          static_cast<double>(out.within_1px) / static_cast<double>(out.evaluated);
    }
    if (out.valid > 0) {
      out.rms = std::sqrt(sum_sq_ / static_cast<double>(out.valid));
      out.mean_abs = sum_abs_ / static_cast<double>(out.valid);
    }
    if (out.within_1px > 0) {
      out.rms_within_1px = std::sqrt(sum_sq_within_ / static_cast<double>(out.within_1px));
    }
    return out;
  }

 private:
  DisparityErrors errors_;
  double sum_sq_ = 0.0;
  double sum_abs_ = 0.0;
  double sum_sq_within_ = 0.0;
};

// OpenCV's StereoBM/SGBM give CV_16S disparities ×16; negative (minDisparity - 1)
// marks pixels without a disparity.
double opencv_disparity(const cv::Mat& disparity16, int x, int y) {
  const short raw = disparity16.at<short>(y, x);
  return raw < 0 ? -1.0 : raw / 16.0;
}

int round_up_16(int n) { return ((n + 15) / 16) * 16; }

struct OpenCvDisparities {
  cv::Mat sgbm;
  cv::Mat bm;
  double sgbm_ms = 0.0;
  double bm_ms = 0.0;
};

OpenCvDisparities opencv_disparities(const cv::Mat& left, const cv::Mat& right, int max_disparity,
                                     const SparseStereoOptions& options) {
  OpenCvDisparities out;
  const int num_disparities = round_up_16(max_disparity + 1);
  // Settings of OpenCV's samples/cpp/stereo_match.cpp (grey input: cn = 1).
  const int sgbm_block = options.sgbm_block_size;
  const cv::Ptr<cv::StereoSGBM> sgbm = cv::StereoSGBM::create(
      0, num_disparities, sgbm_block, 8 * sgbm_block * sgbm_block, 32 * sgbm_block * sgbm_block, 1,
      63, 10, 100, 32, cv::StereoSGBM::MODE_SGBM);
  auto start = Clock::now();
  sgbm->compute(left, right, out.sgbm);
  out.sgbm_ms = milliseconds_since(start);
  const cv::Ptr<cv::StereoBM> bm = cv::StereoBM::create(num_disparities, options.bm_block_size);
  bm->setPreFilterCap(31);
  bm->setTextureThreshold(10);
  bm->setUniquenessRatio(15);
  bm->setSpeckleWindowSize(100);
  bm->setSpeckleRange(32);
  bm->setDisp12MaxDiff(1);
  start = Clock::now();
  bm->compute(left, right, out.bm);
  out.bm_ms = milliseconds_since(start);
  return out;
}

}  // namespace

cv::Mat read_gray_image(const fs::path& file) {
  const cv::Mat image = cv::imread(file.string(), cv::IMREAD_GRAYSCALE);
  if (image.empty()) {
    throw std::runtime_error(fmt::format("{}: cannot read image", file.string()));
  }
  return image;
}

cv::Mat read_disparity_ground_truth(const fs::path& file, double scale) {
  if (!(scale > 0.0)) {
    throw std::invalid_argument("read_disparity_ground_truth: scale must be positive");
  }
  const cv::Mat raw = cv::imread(file.string(), cv::IMREAD_UNCHANGED);
  if (raw.empty()) {
    throw std::runtime_error(fmt::format("{}: cannot read disparity image", file.string()));
  }
  if (raw.channels() != 1) {
    throw std::runtime_error(
        fmt::format("{}: a ground-truth disparity must have one channel (found {})", file.string(),
                    raw.channels()));
  }
  cv::Mat disparity;
  raw.convertTo(disparity, CV_32F, 1.0 / scale);
  return disparity;
}

SparseStereoReport evaluate_sparse_stereo(const std::string& name, const cv::Mat& left,
                                          const cv::Mat& right, const cv::Mat& ground_truth,
                                          int max_disparity, const SparseStereoOptions& options) {
  if (ground_truth.size() != left.size() || ground_truth.type() != CV_32FC1) {
    throw std::invalid_argument(fmt::format(
        "evaluate_sparse_stereo ({}): ground truth must be CV_32F of the image size", name));
  }
  SparseStereoReport report;
  report.name = name;
  report.width = left.cols;
  report.height = left.rows;
  report.max_disparity = max_disparity;
  StereoMatchParams matching = options.matching;
  matching.reference = StereoSide::kLeft;
  matching.min_disparity = 0;
  matching.max_disparity = max_disparity;
  const auto start = Clock::now();
  const std::vector<Corner> corners =
      detect_locally_maximal(left, options.half_window, options.harris);
  const std::vector<StereoMatch> matches = match_stereo(left, right, corners, matching);
  report.ours_ms = milliseconds_since(start);
  report.corners = corners.size();
  const OpenCvDisparities opencv = opencv_disparities(left, right, max_disparity, options);
  report.sgbm_ms = opencv.sgbm_ms;
  report.bm_ms = opencv.bm_ms;
  ErrorAccumulator ours, sgbm_at_ours, bm_at_ours, sgbm_at_corners, bm_at_corners;
  const auto add_opencv = [](ErrorAccumulator& accumulator, double disparity, double truth) {
    if (disparity < 0.0) {
      accumulator.add_missing();
    } else {
      accumulator.add(disparity - truth);
    }
  };
  for (const StereoMatch& match : matches) {
    const int x = static_cast<int>(std::lround(match.pixel.x()));
    const int y = static_cast<int>(std::lround(match.pixel.y()));
    if (match.ok()) ++report.cross_validated_all;
    const double truth = ground_truth.at<float>(y, x);
    if (!(truth > 0.0)) continue;  // unknown
    ++report.corners_with_ground_truth;
    const double sgbm = opencv_disparity(opencv.sgbm, x, y);
    const double bm = opencv_disparity(opencv.bm, x, y);
    add_opencv(sgbm_at_corners, sgbm, truth);
    add_opencv(bm_at_corners, bm, truth);
    if (!match.ok()) continue;
    ++report.cross_validated;
    ours.add(match.disparity - truth);
    add_opencv(sgbm_at_ours, sgbm, truth);
    add_opencv(bm_at_ours, bm, truth);
  }
  report.ours = ours.finish();
  report.sgbm_at_ours = sgbm_at_ours.finish();
  report.bm_at_ours = bm_at_ours.finish();
  report.sgbm_at_corners = sgbm_at_corners.finish();
  report.bm_at_corners = bm_at_corners.finish();
  return report;
}

namespace {

// Corners of one selection in one frame, with the 3D points of the matched ones.
struct FrameCorners {
  std::vector<Corner> corners;
  std::vector<StereoMatch> matches;
  std::size_t matched = 0;
};

FrameCorners corners_with_stereo(const cv::Mat& left, const cv::Mat& right,
                                 std::vector<Corner> corners, const StereoMatchParams& matching) {
  FrameCorners out;
  out.matches = match_stereo(left, right, corners, matching);
  out.corners = std::move(corners);
  out.matched = static_cast<std::size_t>(std::count_if(
      out.matches.begin(), out.matches.end(), [](const StereoMatch& match) { return match.ok(); }));
  return out;
}

// Share of frame-k corners with a 3D point that, moved by T_next_current and
// projected, land within `radius` of a corner of frame k+1; counts those tested.
std::pair<double, std::size_t> repeatability(const RectifiedStereo& rig, const FrameCorners& now,
                                             const std::vector<Corner>& next_corners,
                                             const Eigen::Isometry3d& T_next_current, double radius,
                                             int border) {
  // Index image of the next frame's corners for an O(1) neighbourhood lookup.
  cv::Mat index(rig.height, rig.width, CV_32SC1, cv::Scalar(-1));
  for (std::size_t i = 0; i < next_corners.size(); ++i) {
    index.at<int>(static_cast<int>(next_corners[i].y), static_cast<int>(next_corners[i].x)) =
        static_cast<int>(i);
  }
  const int reach = static_cast<int>(std::ceil(radius));
  std::size_t tested = 0;
  std::size_t repeated = 0;
  for (const StereoMatch& match : now.matches) {
    if (!match.ok() || !(match.disparity > 0.0)) continue;
    const Eigen::Vector3d point =
        T_next_current *
        triangulate_rectified(rig, match.pixel.x(), match.pixel.y(), match.disparity);
    if (!(point.z() > 0.0)) continue;
    const Eigen::Vector3d uvd = project_rectified(rig, point);
    const double u = uvd.x();
    const double v = uvd.y();
    if (u < border || v < border || u > rig.width - 1 - border || v > rig.height - 1 - border) {
      continue;
    }
    ++tested;
    const int ui = static_cast<int>(std::lround(u));
    const int vi = static_cast<int>(std::lround(v));
    bool found = false;
    for (int y = std::max(0, vi - reach); y <= std::min(rig.height - 1, vi + reach) && !found;
         ++y) {
      for (int x = std::max(0, ui - reach); x <= std::min(rig.width - 1, ui + reach); ++x) {
        const int i = index.at<int>(y, x);
        if (i < 0) continue;
        const double du = static_cast<double>(next_corners[static_cast<std::size_t>(i)].x) - u;
        const double dv = static_cast<double>(next_corners[static_cast<std::size_t>(i)].y) - v;
        if (du * du + dv * dv <= radius * radius) {
          found = true;
          break;
        }
      }
    }
    if (found) ++repeated;
  }
  return {tested > 0 ? static_cast<double>(repeated) / static_cast<double>(tested) : 0.0, tested};
}

// Motion of the left camera from frame k to k+1 from the images alone: the 3D points
// of frame k tracked into frame k+1 (pyramidal LK, forward-backward checked), then
// cv::solvePnPRansac. Empty if too few inliers.
std::optional<Eigen::Isometry3d> stereo_pnp_motion(const RectifiedStereo& rig,
                                                   const cv::Mat& left_now,
                                                   const cv::Mat& left_next,
                                                   const FrameCorners& now) {
  std::vector<cv::Point3f> points;
  std::vector<cv::Point2f> pixels;
  for (const StereoMatch& match : now.matches) {
    if (!match.ok() || !(match.disparity > 0.5)) continue;
    const Eigen::Vector3d p =
        triangulate_rectified(rig, match.pixel.x(), match.pixel.y(), match.disparity);
    points.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()),
                        static_cast<float>(p.z()));
    pixels.emplace_back(static_cast<float>(match.pixel.x()), static_cast<float>(match.pixel.y()));
  }
  if (points.size() < 12) return std::nullopt;
  std::vector<cv::Point2f> tracked, back;
  std::vector<unsigned char> status, back_status;
  std::vector<float> error;
  const cv::TermCriteria criteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01);
  cv::calcOpticalFlowPyrLK(left_now, left_next, pixels, tracked, status, error, {21, 21}, 4,
                           criteria);
  cv::calcOpticalFlowPyrLK(left_next, left_now, tracked, back, back_status, error, {21, 21}, 4,
                           criteria);
  std::vector<cv::Point3f> object;
  std::vector<cv::Point2f> image;
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (!status[i] || !back_status[i]) continue;
    const cv::Point2f d = back[i] - pixels[i];
    if (d.x * d.x + d.y * d.y > 0.25F) continue;
    object.push_back(points[i]);
    image.push_back(tracked[i]);
  }
  if (object.size() < 12) return std::nullopt;
  const cv::Mat K = (cv::Mat_<double>(3, 3) << rig.f, 0, rig.cx, 0, rig.f, rig.cy, 0, 0, 1);
  cv::Mat rvec, tvec;
  std::vector<int> inliers;
  const bool ok = cv::solvePnPRansac(object, image, K, cv::noArray(), rvec, tvec, false, 300, 1.0F,
                                     0.999, inliers, cv::SOLVEPNP_ITERATIVE);
  if (!ok || inliers.size() < 12) return std::nullopt;
  cv::Mat R;
  cv::Rodrigues(rvec, R);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) T.linear()(r, c) = R.at<double>(r, c);
    T.translation()(r) = tvec.at<double>(r);
  }
  return T;  // maps frame-k camera points into frame k+1
}

SelectionStability summarise(const std::vector<std::size_t>& counts, std::size_t matched_total,
                             const std::vector<double>& repeatabilities, std::size_t tested) {
  SelectionStability out;
  if (!counts.empty()) {
    std::size_t total = 0;
    for (const std::size_t count : counts) total += count;
    out.count.mean = static_cast<double>(total) / static_cast<double>(counts.size());
    out.count.min = *std::min_element(counts.begin(), counts.end());
    out.count.max = *std::max_element(counts.begin(), counts.end());
    out.stereo_share =
        total > 0 ? static_cast<double>(matched_total) / static_cast<double>(total) : 0.0;
  }
  if (!repeatabilities.empty()) {
    double sum = 0.0;
    for (const double r : repeatabilities) sum += r;
    out.repeatability = sum / static_cast<double>(repeatabilities.size());
  }
  out.repeat_tested = tested;
  return out;
}

}  // namespace

CornerStabilityReport evaluate_corner_stability(const StereoSequence& sequence,
                                                const CornerStabilityOptions& options) {
  sequence.rig.validate();
  CornerStabilityReport report;
  report.name = sequence.name;
  report.repeat_radius_px = options.repeat_radius_px;
  report.motion_source = sequence.T_world_left ? "ground truth" : "stereo PnP (RANSAC)";
  std::size_t frames = sequence.frame_count;
  if (options.max_frames > 0) frames = std::min(frames, options.max_frames);
  if (sequence.T_world_left && sequence.T_world_left->size() < frames) {
    throw std::invalid_argument(fmt::format("{}: fewer poses ({}) than frames ({})", sequence.name,
                                            sequence.T_world_left->size(), frames));
  }
  report.frames = frames;
  StereoMatchParams matching = options.matching;
  matching.reference = StereoSide::kLeft;
  matching.max_disparity = sequence.max_disparity;
  std::size_t lm_matched = 0;
  std::size_t pt_matched = 0;
  std::vector<double> lm_repeat, pt_repeat;
  std::size_t lm_tested = 0;
  std::size_t pt_tested = 0;
  FrameCorners lm_previous, pt_previous;
  cv::Mat left_previous;
  const float floor = harris_floor(options.harris);
  const int border = options.harris.border;
  for (std::size_t k = 0; k < frames; ++k) {
    if (options.show_progress) {
      std::cerr << fmt::format("\r  {}: frame {}/{}", sequence.name, k + 1, frames) << std::flush;
    }
    const auto [left, right] = sequence.load(k);
    const cv::Mat response = harris_response(left, options.harris);
    FrameCorners lm = corners_with_stereo(
        left, right, locally_maximal_corners(response, options.half_window, floor, border),
        matching);
    FrameCorners pt = corners_with_stereo(
        left, right, percent_threshold_corners(response, options.percent_fraction, border),
        matching);
    report.locally_maximal_counts.push_back(lm.corners.size());
    report.percent_threshold_counts.push_back(pt.corners.size());
    lm_matched += lm.matched;
    pt_matched += pt.matched;
    if (k > 0) {
      std::optional<Eigen::Isometry3d> T_next_current;
      if (sequence.T_world_left) {
        T_next_current = (*sequence.T_world_left)[k].inverse() * (*sequence.T_world_left)[k - 1];
      } else {
        T_next_current = stereo_pnp_motion(sequence.rig, left_previous, left, lm_previous);
      }
      if (T_next_current) {
        ++report.pairs;
        const auto [lm_r, lm_n] = repeatability(sequence.rig, lm_previous, lm.corners,
                                                *T_next_current, options.repeat_radius_px, border);
        const auto [pt_r, pt_n] = repeatability(sequence.rig, pt_previous, pt.corners,
                                                *T_next_current, options.repeat_radius_px, border);
        if (lm_n > 0) lm_repeat.push_back(lm_r);
        if (pt_n > 0) pt_repeat.push_back(pt_r);
        lm_tested += lm_n;
        pt_tested += pt_n;
      }
    }
    lm_previous = std::move(lm);
    pt_previous = std::move(pt);
    left_previous = left;
  }
  if (options.show_progress) std::cerr << "\n";
  report.locally_maximal =
      summarise(report.locally_maximal_counts, lm_matched, lm_repeat, lm_tested);
  report.percent_threshold =
      summarise(report.percent_threshold_counts, pt_matched, pt_repeat, pt_tested);
  return report;
}

RectificationReport evaluate_rectification(
    const std::string& name, const StereoRectifier& rectifier, std::size_t frame_count,
    const std::function<std::pair<cv::Mat, cv::Mat>(std::size_t)>& load_raw, int max_disparity) {
  RectificationReport report;
  report.name = name;
  report.frames = frame_count;
  report.rectified = rectifier.rectified();
  const RectifiedStereo& rig = rectifier.rectified();
  StereoMatchParams matching;
  matching.reference = StereoSide::kLeft;
  matching.max_disparity = max_disparity;
  std::vector<double> row_errors;
  double sum_sq_raw = 0.0;
  const auto to_raw = [&](const PinholeCamera& camera, const Eigen::Matrix3d& R_rect,
                          const cv::Point2f& p) {
    const Eigen::Vector3d ray((static_cast<double>(p.x) - rig.cx) / rig.f,
                              (static_cast<double>(p.y) - rig.cy) / rig.f, 1.0);
    return camera.project(R_rect.transpose() * ray);
  };
  for (std::size_t k = 0; k < frame_count; ++k) {
    const auto [left_raw, right_raw] = load_raw(k);
    cv::Mat left, right;
    rectifier.rectify(left_raw, right_raw, left, right);
    const std::vector<Corner> corners = detect_locally_maximal(left);
    const std::vector<StereoMatch> matches = match_stereo(left, right, corners, matching);
    std::vector<cv::Point2f> from, guess;
    for (const StereoMatch& match : matches) {
      if (!match.ok()) continue;
      from.emplace_back(static_cast<float>(match.pixel.x()), static_cast<float>(match.pixel.y()));
      guess.emplace_back(static_cast<float>(match.pixel.x() - match.disparity),
                         static_cast<float>(match.pixel.y()));
    }
    if (from.empty()) continue;
    // Refine each match in 2D with LK (no pyramid needed: the guess is within a pixel),
    // free to move off the row; keep the ones that track back to the corner.
    std::vector<cv::Point2f> to = guess, back;
    std::vector<unsigned char> status, back_status;
    std::vector<float> error;
    const cv::TermCriteria criteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 50, 1e-4);
    cv::calcOpticalFlowPyrLK(left, right, from, to, status, error, {15, 15}, 0, criteria,
                             cv::OPTFLOW_USE_INITIAL_FLOW);
    back = from;
    cv::calcOpticalFlowPyrLK(right, left, to, back, back_status, error, {15, 15}, 0, criteria,
                             cv::OPTFLOW_USE_INITIAL_FLOW);
    for (std::size_t i = 0; i < from.size(); ++i) {
      if (!status[i] || !back_status[i]) continue;
      const cv::Point2f fb = back[i] - from[i];
      const cv::Point2f moved = to[i] - guess[i];
      if (fb.x * fb.x + fb.y * fb.y > 0.01F) continue;             // 0.1 px forward-backward
      if (moved.x * moved.x + moved.y * moved.y > 4.0F) continue;  // left the NCC match
      row_errors.push_back(static_cast<double>(to[i].y - from[i].y));
      const Eigen::Vector2d raw_left =
          to_raw(rectifier.rig().left, rectifier.R_rect_left(), from[i]);
      const Eigen::Vector2d raw_right =
          to_raw(rectifier.rig().right, rectifier.R_rect_right(), to[i]);
      const double raw_error = raw_right.y() - raw_left.y();
      sum_sq_raw += raw_error * raw_error;
    }
  }
  report.matches = row_errors.size();
  if (!row_errors.empty()) {
    double sum_sq = 0.0;
    double sum = 0.0;
    std::vector<double> absolute;
    for (const double e : row_errors) {
      sum_sq += e * e;
      sum += e;
      absolute.push_back(std::abs(e));
    }
    const auto n = static_cast<double>(row_errors.size());
    report.rms_row_error = std::sqrt(sum_sq / n);
    report.mean_row_error = sum / n;
    std::nth_element(absolute.begin(), absolute.begin() + static_cast<long>(absolute.size() / 2),
                     absolute.end());
    report.median_abs_row_error = absolute[absolute.size() / 2];
    report.rms_row_error_unrectified = std::sqrt(sum_sq_raw / n);
  }
  return report;
}

nlohmann::json to_json(const DisparityErrors& errors) {
  return {{"evaluated", errors.evaluated},
          {"valid", errors.valid},
          {"within_1px", errors.within_1px},
          {"share_within_1px", errors.share_within_1px},
          {"rms_px", errors.rms},
          {"rms_within_1px_px", errors.rms_within_1px},
          {"mean_abs_px", errors.mean_abs}};
}

nlohmann::json to_json(const SparseStereoReport& report) {
  return {{"name", report.name},
          {"width", report.width},
          {"height", report.height},
          {"max_disparity", report.max_disparity},
          {"corners", report.corners},
          {"cross_validated_all", report.cross_validated_all},
          {"corners_with_ground_truth", report.corners_with_ground_truth},
          {"cross_validated", report.cross_validated},
          {"ours", to_json(report.ours)},
          {"sgbm_at_ours", to_json(report.sgbm_at_ours)},
          {"bm_at_ours", to_json(report.bm_at_ours)},
          {"sgbm_at_corners", to_json(report.sgbm_at_corners)},
          {"bm_at_corners", to_json(report.bm_at_corners)},
          {"ours_ms", report.ours_ms},
          {"sgbm_ms", report.sgbm_ms},
          {"bm_ms", report.bm_ms}};
}

namespace {

nlohmann::json to_json(const SelectionStability& s) {
  return {{"count_mean", s.count.mean},       {"count_min", s.count.min},
          {"count_max", s.count.max},         {"stereo_share", s.stereo_share},
          {"repeatability", s.repeatability}, {"repeat_tested", s.repeat_tested}};
}

}  // namespace

nlohmann::json to_json(const CornerStabilityReport& report) {
  return {{"name", report.name},
          {"frames", report.frames},
          {"pairs", report.pairs},
          {"motion_source", report.motion_source},
          {"repeat_radius_px", report.repeat_radius_px},
          {"locally_maximal", to_json(report.locally_maximal)},
          {"percent_threshold", to_json(report.percent_threshold)},
          {"locally_maximal_counts", report.locally_maximal_counts},
          {"percent_threshold_counts", report.percent_threshold_counts}};
}

nlohmann::json to_json(const RectificationReport& report) {
  return {{"name", report.name},
          {"frames", report.frames},
          {"matches", report.matches},
          {"rms_row_error_px", report.rms_row_error},
          {"median_abs_row_error_px", report.median_abs_row_error},
          {"mean_row_error_px", report.mean_row_error},
          {"rms_row_error_unrectified_px", report.rms_row_error_unrectified},
          {"rectified",
           {{"f", report.rectified.f},
            {"cx", report.rectified.cx},
            {"cy", report.rectified.cy},
            {"baseline_m", report.rectified.baseline},
            {"width", report.rectified.width},
            {"height", report.rectified.height}}}};
}

}  // namespace ekfslam::vision
