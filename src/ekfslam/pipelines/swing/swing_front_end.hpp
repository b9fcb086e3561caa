#pragma once
// Per-frame 3D feature detection of the swing-angle sensor (paper III-D):
// Locally Maximal Harris corners (W = 4) on the reference image, NCC stereo with
// cross-check and parabola into the other image, eq. (5) with covariance, SIFT
// descriptors at the matched corners. Each feature also records whether it is a
// cluster candidate (III-E-1): locally maximal at W = 5 too, and in the top two-thirds
// of the image (the bottom third sees mostly the crawler tracks).
//
// Reference camera: the LEFT one (the paper uses the right). The sequence files
// (poses.txt, axis.txt, the world frame) are in the frame-0 left-camera frame, so with
// the left camera as reference the 3D points, the cluster frames and the estimated
// camera poses are in that frame directly, with no baseline offset to carry.

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "ekfslam/vision/corners.hpp"
#include "ekfslam/vision/descriptors.hpp"
#include "ekfslam/vision/stereo_matching.hpp"
#include "ekfslam/vision/stereo_rig.hpp"

namespace ekfslam::pipelines::swing {

/// Corner selection (paper IV-B ablation). kPercentThreshold: 3x3 maxima above
/// percent_threshold_fraction of the image's strongest response, for detection and for
/// the cluster candidates alike (then any corner in the top two-thirds is a candidate).
enum class CornerSelection { kLocallyMaximal, kPercentThreshold };

struct SwingFrontEndOptions {
  CornerSelection corners = CornerSelection::kLocallyMaximal;
  double percent_threshold_fraction = 0.01;   ///< the paper's 1 %
  int half_window = 4;                        ///< Locally Maximal W for every feature (paper: 4)
  int cluster_half_window = 5;                ///< W for cluster features (paper: 5)
  double cluster_image_fraction = 2.0 / 3.0;  ///< cluster features from the top part only
  vision::HarrisParams harris;
  vision::StereoMatchParams stereo;  ///< reference forced to the left camera
  vision::StereoNoise stereo_noise;
  vision::SiftDescriptorOptions sift;
  double max_depth_m = 30.0;  ///< farther points (disparity < 1.6 px here) are dropped
};

/// 3D features of one frame, in the reference (left) camera frame.
struct FrameFeatures {
  std::vector<cv::Point2f> pixels;          ///< reference-image corner
  std::vector<vision::StereoPoint> points;  ///< eq. (5) position and covariance
  std::vector<bool> cluster_candidate;      ///< W = 5 maximum in the top two-thirds
  cv::Mat descriptors;                      ///< one SIFT row per feature
  int corners = 0;                          ///< W = 4 corners before stereo matching
  std::size_t size() const { return pixels.size(); }
};

/// Why a frame is not used for measurements (predict only).
enum class FrameQuality { kGood, kMissing, kBlack, kSaturated, kSizeMismatch };
const char* to_string(FrameQuality quality);

/// kBlack when the image is (nearly) all dark (mean < 3 grey levels or fewer than 1 % of
/// pixels above 20), kSaturated when more than 60 % of the pixels are >= 250.
FrameQuality assess_frame(const cv::Mat& grey);

class SwingFrontEnd {
 public:
  SwingFrontEnd(const vision::RectifiedStereo& rig, const SwingFrontEndOptions& options = {});
  /// Features of a rectified pair (CV_8U, the rig's size; std::invalid_argument otherwise).
  FrameFeatures detect(const cv::Mat& left, const cv::Mat& right);
  const vision::RectifiedStereo& rig() const { return rig_; }
  const SwingFrontEndOptions& options() const { return options_; }

 private:
  vision::RectifiedStereo rig_;
  SwingFrontEndOptions options_;
  vision::SiftDescriptorExtractor sift_;
};

}  // namespace ekfslam::pipelines::swing
