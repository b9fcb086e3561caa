#pragma once
// Kanade-Lucas-Tomasi feature tracking (KOALA system, section 8.3, eqs. 8.10-8.12,
// after Shi & Tomasi 1994 and Bouguet's pyramidal implementation).
//
// Stage 1, translation, coarse to fine over an image pyramid: at each level the
// displacement d of a (2h+1)^2 window solves G d = e (eq. 8.12) with
// G = sum g g^T and e = sum (I - J) g, g the template's gradient (Scharr),
// iterated (Newton-Raphson) until the update is below epsilon; every sample is a
// bilinear interpolation.
//
// Stage 2, affine refinement on the finest level: J(A x + d) = I(x) (eq. 8.10) for
// the six parameters of A = 1 + D and d, minimising the dissimilarity (eq. 8.11,
// unit weight) by inverse-compositional Gauss-Newton (Baker & Matthews 2004): the
// steepest-descent images and the 6x6 Hessian come from the template once, each
// iteration samples J through the current warp and composes the inverse update.
// Optionally a photometric gain and bias, J = g I + b, fitted in closed form at
// each iteration (exposure changes between frames or between two webcams).
//
// Dissimilarity check: the RMS residual after alignment (and gain/bias), divided
// by the template's standard deviation so that the figure is independent of
// contrast (0 = identical, ~1.4 = unrelated patches); tracks above a threshold are
// dropped, as Shi & Tomasi drop features whose affine residual grows.
//
// Forward-backward check: track back from the result into the first image and
// drop tracks that do not come back to where they started (for the KOALA system's
// left-to-right correspondence as much as for frame to frame).

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <vector>

namespace ekfslam::vision {

struct KltOptions {
  /// Window half size h: (2h+1)^2 pixels (21x21 as OpenCV's default).
  int half_window = 10;
  /// Coarsest pyramid level (0 = no pyramid); OpenCV's maxLevel.
  int pyramid_levels = 3;
  int max_iterations = 30;
  /// Stop when the update is below this (px), per level.
  double epsilon = 0.01;
  /// Smallest eigenvalue of G / N, in (grey levels / px)^2, below which a window has
  /// too little texture to track (eq. 8.9's lambda). 0.1 is OpenCV's default 1e-4
  /// in its units (derivatives x32, G / 2^20).
  double min_eigenvalue = 0.1;

  /// Refine each track with the affine warp on the finest level.
  bool affine = true;
  /// Affine window half size; affine fits want at least the translation window.
  int affine_half_window = 10;
  int affine_max_iterations = 50;
  /// Stop when no window corner moves by more than this in one update (px).
  double affine_epsilon = 1e-3;
  /// Singular values of A outside [1/max, max] mean the fit ran away.
  double max_affine_stretch = 2.0;
  /// When the affine refinement diverges, keep the converged translation estimate
  /// (judged by the dissimilarity on the translation window) instead of failing.
  bool affine_fallback = false;

  /// Fit gain and bias (J = g I + b) in the residual.
  bool photometric = true;
  /// Drop tracks whose normalised residual RMS exceeds this (<= 0: no check).
  double max_dissimilarity = 0.25;

  /// Track back and drop tracks whose round trip misses the start by more than
  /// max_forward_backward_error px.
  bool forward_backward = false;
  double max_forward_backward_error = 0.5;
};

enum class TrackStatus {
  kTracked,
  kOutOfImage,       // the window left the image
  kLowTexture,       // min eigenvalue of G below the threshold
  kDiverged,         // no convergence, or the affine fit ran away
  kDissimilar,       // residual above max_dissimilarity
  kForwardBackward,  // the round trip missed the start
};

const char* to_string(TrackStatus status);

struct Track {
  /// Where the template's centre went in the current image.
  cv::Point2f point;
  /// Linear part of the warp (identity after translation-only tracking).
  Eigen::Matrix2d affine = Eigen::Matrix2d::Identity();
  double gain = 1.0;
  double bias = 0.0;
  /// Normalised residual RMS after alignment (see above); NaN if not computed.
  double dissimilarity = 0.0;
  /// |round trip - start| (px) when the forward-backward check ran, else NaN.
  double forward_backward_error = 0.0;
  int iterations = 0;
  TrackStatus status = TrackStatus::kTracked;

  bool ok() const { return status == TrackStatus::kTracked; }
};

/// An image pyramid with its gradients, every level padded by replication so that
/// windows near the border read defined values. Build once per image and reuse it
/// for every tracking call that involves that image.
class KltPyramid {
 public:
  KltPyramid() = default;
  /// From an 8-bit grey image; `levels` is the coarsest level index, `border` the
  /// padding in pixels (at least the largest window reach).
  KltPyramid(const cv::Mat& grey, int levels, int border);

  int levels() const { return static_cast<int>(images_.size()) - 1; }
  int border() const { return border_; }
  cv::Size size(int level) const { return sizes_[level]; }
  /// Padded level images (CV_32F); level pixel (x, y) is at (x + border, y + border).
  const cv::Mat& image(int level) const { return images_[level]; }
  const cv::Mat& gradient_x(int level) const { return gradient_x_[level]; }
  const cv::Mat& gradient_y(int level) const { return gradient_y_[level]; }

 private:
  int border_ = 0;
  std::vector<cv::Size> sizes_;
  std::vector<cv::Mat> images_;
  std::vector<cv::Mat> gradient_x_;
  std::vector<cv::Mat> gradient_y_;
};

class KltTracker {
 public:
  explicit KltTracker(const KltOptions& options = {});

  /// The pyramid this tracker's options need (levels and padding).
  KltPyramid make_pyramid(const cv::Mat& grey) const;

  /// Tracks `points` of the previous image into the current one. Optional initial
  /// guesses of the positions in the current image (default: the same positions)
  /// and of the linear warps (default: identity), one per point.
  std::vector<Track> track(const KltPyramid& previous, const KltPyramid& current,
                           const std::vector<cv::Point2f>& points,
                           const std::vector<cv::Point2f>* initial_points = nullptr,
                           const std::vector<Eigen::Matrix2d>* initial_affine = nullptr) const;

  /// The same from 8-bit grey images (builds both pyramids).
  std::vector<Track> track(const cv::Mat& previous, const cv::Mat& current,
                           const std::vector<cv::Point2f>& points) const;

  const KltOptions& options() const { return options_; }

 private:
  Track track_one(const KltPyramid& previous, const KltPyramid& current, const cv::Point2f& point,
                  const cv::Point2f& initial_point, const Eigen::Matrix2d& initial_affine,
                  bool translation_only) const;

  KltOptions options_;
};

}  // namespace ekfslam::vision
