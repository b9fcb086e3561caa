#pragma once
// SIFT descriptors at given corners, and matching by the angle between descriptor
// vectors with Lowe's nearest-neighbour ratio test (swing-angle paper, III-D.3 and
// III-F.1).
//
// The corners come from a detector without scale (locally maximal Harris), so every
// descriptor is taken at one fixed scale sigma: the image is smoothed once to sigma
// (from an assumed camera blur of 0.5 px, as SIFT assumes), its gradients computed
// once, and each corner gets Lowe's 4x4x8 histogram over a 4x4 grid of cells
// 3 sigma wide, Gaussian-weighted, trilinearly interpolated, clipped at 0.2 and
// renormalised. The orientation is SIFT's dominant gradient direction (36-bin
// histogram within 4.5 sigma, Gaussian weight 1.5 sigma, smoothed, parabolic peak),
// so descriptors survive the in-image rotation of a swinging camera; `kUpright`
// skips it when the camera cannot roll.
//
// Why not cv::SIFT::compute at provided keypoints: it builds the whole Gaussian
// octave (six full-image blurs) whatever the keypoints, ~8-14 ms of CPU on a
// 512x384 image before the first descriptor. This code reproduces OpenCV's
// descriptor (same conventions: y up, degrees, cell layout; tested against it) from
// one blur and one gradient pass.

#include <opencv2/core.hpp>
#include <vector>

namespace ekfslam::vision {

enum class DescriptorOrientation {
  kDominantGradient,  // SIFT's dominant orientation of the gradient histogram
  kUpright,           // angle 0: the image x axis
};

struct SiftDescriptorOptions {
  /// Scale sigma of every keypoint (px); OpenCV's KeyPoint::size is 2 sigma. The
  /// descriptor covers 4 cells of 3 sigma: 24 px at the default 2 px.
  double scale = 2.0;
  DescriptorOrientation orientation = DescriptorOrientation::kDominantGradient;
  /// Blur the camera is assumed to have already applied (SIFT's 0.5 px).
  double assumed_camera_blur = 0.5;
  /// Use the AVX2 code paths where the CPU has AVX2 (chosen at run time; the build
  /// needs no -march flag). They give the same descriptors as the SSE2 / scalar
  /// fallback, which `false` forces (for testing it).
  bool allow_avx2 = true;
};

struct SiftDescriptors {
  /// One unit-length row of 128 floats per point (CV_32F), same order as the input.
  cv::Mat descriptors;
  /// Orientation of each descriptor, degrees, OpenCV's KeyPoint::angle convention
  /// (counter-clockwise with y pointing up, in [0, 360)).
  std::vector<float> angles_deg;
};

/// Computes SIFT descriptors at the given points of an 8-bit grey image. Keeps its
/// working images between calls (not thread-safe; one extractor per thread).
class SiftDescriptorExtractor {
 public:
  explicit SiftDescriptorExtractor(const SiftDescriptorOptions& options = {});

  /// Descriptors at `points` (pixel coordinates; rounded to the nearest pixel as
  /// OpenCV does). Throws std::invalid_argument unless the image is CV_8UC1.
  SiftDescriptors compute(const cv::Mat& grey, const std::vector<cv::Point2f>& points);

  /// The same with orientations given by the caller (degrees, KeyPoint::angle
  /// convention), e.g. to describe a point as another view saw it.
  SiftDescriptors compute(const cv::Mat& grey, const std::vector<cv::Point2f>& points,
                          const std::vector<float>& angles_deg);

  /// The OpenCV keypoint that describes the same support: size 2 sigma, octave 0.
  cv::KeyPoint keypoint(const cv::Point2f& point, float angle_deg) const;

  const SiftDescriptorOptions& options() const { return options_; }

 private:
  void prepare(const cv::Mat& grey);
  float dominant_orientation(int x, int y) const;
  void describe(int x, int y, float angle_deg, float* out) const;

  SiftDescriptorOptions options_;
  int descriptor_radius_ = 0;
  int orientation_radius_ = 0;
  bool use_avx2_ = false;
  std::vector<float> descriptor_weight_;   // (2R+1)^2, row-major from (-R, -R)
  std::vector<float> orientation_weight_;  // (2R+1)^2, row-major from (-R, -R)
  cv::Mat smoothed_;
  cv::Mat magnitude_;
  cv::Mat angle_deg_;
};

/// The angle (radians, [0, pi]) between two descriptor vectors of any length.
double descriptor_angle(const cv::Mat& a, const cv::Mat& b);

struct DescriptorMatch {
  int query = -1;
  int train = -1;
  float angle = 0.0f;         // radians, to the nearest neighbour
  float second_angle = 0.0f;  // radians, to the second nearest (pi when there is none)
};

struct RatioTestOptions {
  /// Accept when angle(nearest) < max_ratio * angle(second nearest). Lowe (2004)
  /// takes 0.8 on Euclidean distances, which for unit vectors at these angles is
  /// the same test within a few percent; his demo code uses 0.6 on angles.
  double max_ratio = 0.8;
  /// Reject any nearest neighbour further than this (radians).
  double max_angle = 3.14159265358979;
  /// Keep a match only if the query is also the train's nearest query.
  bool mutual = false;
};

/// Brute-force nearest neighbours by angle (one matrix product of the unit rows:
/// the largest dot product is the smallest angle) with the ratio test. Rows of
/// `query` and `train` are CV_32F descriptors (unit length or not).
std::vector<DescriptorMatch> match_ratio_test(const cv::Mat& query, const cv::Mat& train,
                                              const RatioTestOptions& options = {});

/// Active matching: each query is compared only with the train descriptors whose
/// points lie within `window_radius` px of its predicted point (the swing-angle
/// paper's search window about each landmark feature's predicted location); the
/// ratio test runs among those candidates. A query with one candidate has no second
/// neighbour and passes the ratio test (second_angle = pi).
std::vector<DescriptorMatch> match_ratio_test_in_windows(
    const cv::Mat& query, const std::vector<cv::Point2f>& query_predicted_points,
    const cv::Mat& train, const std::vector<cv::Point2f>& train_points, double window_radius,
    const RatioTestOptions& options = {});

}  // namespace ekfslam::vision
