#include "ekfslam/pipelines/swing/swing_front_end.hpp"

#include <fmt/format.h>

#include <opencv2/core.hpp>
#include <stdexcept>
#include <unordered_set>

namespace ekfslam::pipelines::swing {

const char* to_string(FrameQuality quality) {
  switch (quality) {
    case FrameQuality::kGood:
      return "good";
    case FrameQuality::kMissing:
      return "missing or unreadable image";
    case FrameQuality::kBlack:
      return "black image";
    case FrameQuality::kSaturated:
      return "saturated image";
    case FrameQuality::kSizeMismatch:
      return "image size differs from the calibration";
  }
  return "unknown";
}

FrameQuality assess_frame(const cv::Mat& grey) {
  if (grey.empty() || grey.type() != CV_8UC1) return FrameQuality::kMissing;
  const double total = static_cast<double>(grey.total());
  const double mean = cv::mean(grey)[0];
  const double bright = static_cast<double>(cv::countNonZero(grey > 20));
  if (mean < 3.0 || bright < 0.01 * total) return FrameQuality::kBlack;
  const double saturated = static_cast<double>(cv::countNonZero(grey >= 250));
  if (saturated > 0.6 * total) return FrameQuality::kSaturated;
  return FrameQuality::kGood;
}

SwingFrontEnd::SwingFrontEnd(const vision::RectifiedStereo& rig,
                             const SwingFrontEndOptions& options)
    : rig_(rig), options_(options), sift_(options.sift) {
  rig_.validate();
  options_.stereo.reference = vision::StereoSide::kLeft;
  if (options_.half_window < 1 || options_.cluster_half_window < options_.half_window) {
    throw std::invalid_argument("SwingFrontEnd: need 1 <= half_window <= cluster_half_window");
  }
}

FrameFeatures SwingFrontEnd::detect(const cv::Mat& left, const cv::Mat& right) {
  if (left.type() != CV_8UC1 || right.type() != CV_8UC1 || left.size() != right.size() ||
      left.cols != rig_.width || left.rows != rig_.height) {
    throw std::invalid_argument(fmt::format("SwingFrontEnd::detect: need two CV_8U images of {}x{}",
                                            rig_.width, rig_.height));
  }
  const cv::Mat response = vision::harris_response(left, options_.harris);
  const float floor = vision::harris_floor(options_.harris);
  const bool percent = options_.corners == CornerSelection::kPercentThreshold;
  const std::vector<vision::Corner> corners =
      percent ? vision::percent_threshold_corners(response, options_.percent_threshold_fraction,
                                                  options_.harris.border)
              : vision::locally_maximal_corners(response, options_.half_window, floor,
                                                options_.harris.border);
  // W = 5 maxima are (up to ties) a subset of the W = 4 ones: flag them by pixel index.
  std::unordered_set<int> wide;
  if (!percent) {
    for (const vision::Corner& c : vision::locally_maximal_corners(
             response, options_.cluster_half_window, floor, options_.harris.border)) {
      wide.insert(static_cast<int>(c.y) * left.cols + static_cast<int>(c.x));
    }
  }
  const std::vector<vision::StereoMatch> matches =
      vision::match_stereo(left, right, corners, options_.stereo);

  FrameFeatures features;
  features.corners = static_cast<int>(corners.size());
  const double cluster_rows = options_.cluster_image_fraction * left.rows;
  const double min_disparity = rig_.f * rig_.baseline / options_.max_depth_m;
  for (std::size_t i = 0; i < corners.size(); ++i) {
    const vision::StereoMatch& m = matches[i];
    if (!m.ok() || m.disparity < min_disparity) continue;
    const vision::Corner& c = corners[i];
    features.pixels.emplace_back(c.x, c.y);
    features.points.push_back(
        vision::stereo_point(rig_, m.pixel.x(), m.pixel.y(), m.disparity, options_.stereo_noise));
    const int index = static_cast<int>(c.y) * left.cols + static_cast<int>(c.x);
    features.cluster_candidate.push_back((percent || wide.contains(index)) &&
                                         static_cast<double>(c.y) < cluster_rows);
  }
  features.descriptors = sift_.compute(left, features.pixels).descriptors;
  return features;
}

}  // namespace ekfslam::pipelines::swing
