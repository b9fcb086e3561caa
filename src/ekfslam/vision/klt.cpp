#include "ekfslam/vision/klt.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <Eigen/SVD>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

namespace ekfslam::vision {

const char* to_string(TrackStatus status) {
  switch (status) {
    case TrackStatus::kTracked:
      return "tracked";
    case TrackStatus::kOutOfImage:
      return "out_of_image";
    case TrackStatus::kLowTexture:
      return "low_texture";
    case TrackStatus::kDiverged:
      return "diverged";
    case TrackStatus::kDissimilar:
      return "dissimilar";
    case TrackStatus::kForwardBackward:
      return "forward_backward";
  }
  return "unknown";
}

KltPyramid::KltPyramid(const cv::Mat& grey, int levels, int border) : border_(border) {
  if (grey.empty() || grey.type() != CV_8UC1) {
    throw std::invalid_argument("KltPyramid: expected a non-empty CV_8UC1 image");
  }
  if (levels < 0 || border < 2) throw std::invalid_argument("KltPyramid: bad levels or border");
  cv::Mat level;
  grey.convertTo(level, CV_32F);
  for (int l = 0; l <= levels; ++l) {
    if (l > 0) {
      if (level.cols < 8 || level.rows < 8) break;
      cv::Mat coarser;
      cv::pyrDown(level, coarser);  // level-l pixel (x, y) sits at (2x, 2y) below
      level = coarser;
    }
    sizes_.push_back(level.size());
    cv::Mat padded;
    cv::copyMakeBorder(level, padded, border, border, border, border, cv::BORDER_REPLICATE);
    cv::Mat gx;
    cv::Mat gy;
    // Scharr's 3x3 derivative, scaled to grey levels per pixel.
    cv::Scharr(padded, gx, CV_32F, 1, 0, 1.0 / 32.0, 0.0, cv::BORDER_REPLICATE);
    cv::Scharr(padded, gy, CV_32F, 0, 1, 1.0 / 32.0, 0.0, cv::BORDER_REPLICATE);
    images_.push_back(padded);
    gradient_x_.push_back(gx);
    gradient_y_.push_back(gy);
  }
}

namespace {

/// Samples a (2h+1)^2 window centred at (x, y) (padded coordinates) with one set of
/// bilinear weights (the window is a translate of the pixel grid). False when the
/// window leaves the padded image.
bool sample_translated_window(const cv::Mat& image, double x, double y, int h, float* out) {
  const double fx = std::floor(x);
  const double fy = std::floor(y);
  const int x0 = static_cast<int>(fx);
  const int y0 = static_cast<int>(fy);
  if (x0 - h < 0 || y0 - h < 0 || x0 + h + 1 >= image.cols || y0 + h + 1 >= image.rows) {
    return false;
  }
  const auto ax = static_cast<float>(x - fx);
  const auto ay = static_cast<float>(y - fy);
  const float w00 = (1.0f - ax) * (1.0f - ay);
  const float w01 = ax * (1.0f - ay);
  const float w10 = (1.0f - ax) * ay;
  const float w11 = ax * ay;
  const int width = 2 * h + 1;
  for (int v = -h; v <= h; ++v) {
    const float* row0 = image.ptr<float>(y0 + v) + x0 - h;
    const float* row1 = image.ptr<float>(y0 + v + 1) + x0 - h;
    float* target = out + (v + h) * width;
    for (int u = 0; u < width; ++u) {
      target[u] = w00 * row0[u] + w01 * row0[u + 1] + w10 * row1[u] + w11 * row1[u + 1];
    }
  }
  return true;
}

/// Samples image(c + A x) for the window offsets x in [-h, h]^2 with per-pixel
/// bilinear weights. False when any sample leaves the padded image.
bool sample_warped_window(const cv::Mat& image, const Eigen::Matrix2d& A, const Eigen::Vector2d& c,
                          int h, float* out) {
  // The warped window is the parallelogram spanned by its corners.
  const double reach_x = h * (std::abs(A(0, 0)) + std::abs(A(0, 1)));
  const double reach_y = h * (std::abs(A(1, 0)) + std::abs(A(1, 1)));
  if (!(c.x() - reach_x >= 0.0) || !(c.y() - reach_y >= 0.0) ||
      !(c.x() + reach_x + 1.0 < image.cols) || !(c.y() + reach_y + 1.0 < image.rows)) {
    return false;
  }
  const int width = 2 * h + 1;
  const auto step = static_cast<std::size_t>(image.step1());
  const auto* base = image.ptr<float>(0);
  for (int v = -h; v <= h; ++v) {
    // x(u) = c + A (u, v): start of the row and its increment per u.
    double px = c.x() + A(0, 1) * v - A(0, 0) * h;
    double py = c.y() + A(1, 1) * v - A(1, 0) * h;
    float* target = out + (v + h) * width;
    for (int u = 0; u < width; ++u, px += A(0, 0), py += A(1, 0)) {
      const int x0 = static_cast<int>(px);  // px, py >= 0: truncation is floor
      const int y0 = static_cast<int>(py);
      const auto ax = static_cast<float>(px - x0);
      const auto ay = static_cast<float>(py - y0);
      const float* row0 = base + static_cast<std::size_t>(y0) * step + x0;
      const float* row1 = row0 + step;
      const float top = row0[0] + ax * (row0[1] - row0[0]);
      const float bottom = row1[0] + ax * (row1[1] - row1[0]);
      target[u] = top + ay * (bottom - top);
    }
  }
  return true;
}

struct WindowStatistics {
  double mean = 0.0;
  double variance = 0.0;
};

WindowStatistics statistics(const float* values, int count) {
  double sum = 0.0;
  double sum2 = 0.0;
  for (int k = 0; k < count; ++k) {
    const auto value = static_cast<double>(values[k]);
    sum += value;
    sum2 += value * value;
  }
  WindowStatistics s;
  s.mean = sum / count;
  s.variance = std::max(sum2 / count - s.mean * s.mean, 0.0);
  return s;
}

/// Residual r = (J - b)/g - T with gain and bias fitted by least squares (or r =
/// J - T without), written to `residual`; returns false for a non-positive gain.
bool photometric_residual(const float* warped, const float* templ, const WindowStatistics& t_stats,
                          int count, bool photometric, double& gain, double& bias,
                          float* residual) {
  if (photometric) {
    double sum_j = 0.0;
    double sum_jt = 0.0;
    for (int k = 0; k < count; ++k) {
      const auto j = static_cast<double>(warped[k]);
      sum_j += j;
      sum_jt += j * static_cast<double>(templ[k]);
    }
    const double mean_j = sum_j / count;
    const double covariance = sum_jt / count - mean_j * t_stats.mean;
    gain = covariance / std::max(t_stats.variance, 1e-12);
    if (!(gain > 0.05)) return false;
    bias = mean_j - gain * t_stats.mean;
    const auto inverse_gain = static_cast<float>(1.0 / gain);
    const auto b = static_cast<float>(bias);
    for (int k = 0; k < count; ++k) residual[k] = (warped[k] - b) * inverse_gain - templ[k];
  } else {
    gain = 1.0;
    bias = 0.0;
    for (int k = 0; k < count; ++k) residual[k] = warped[k] - templ[k];
  }
  return true;
}

double normalised_rms(const float* residual, int count, const WindowStatistics& t_stats) {
  double sum2 = 0.0;
  for (int k = 0; k < count; ++k) {
    const auto r = static_cast<double>(residual[k]);
    sum2 += r * r;
  }
  return std::sqrt(sum2 / count) / std::max(std::sqrt(t_stats.variance), 1e-6);
}

/// Working buffers of one track (windows are at most (2h+1)^2 floats each).
struct Workspace {
  std::vector<float> templ, gx, gy, warped, residual;
  void reserve(int count) {
    templ.resize(count);
    gx.resize(count);
    gy.resize(count);
    warped.resize(count);
    residual.resize(count);
  }
};

double scale_of(int level) { return std::ldexp(1.0, -level); }

}  // namespace

KltTracker::KltTracker(const KltOptions& options) : options_(options) {
  if (options_.half_window < 1 || options_.affine_half_window < 1 || options_.pyramid_levels < 0 ||
      options_.max_iterations < 1 || options_.affine_max_iterations < 1 ||
      !(options_.max_affine_stretch > 1.0)) {
    throw std::invalid_argument("KltTracker: invalid options");
  }
}

KltPyramid KltTracker::make_pyramid(const cv::Mat& grey) const {
  const double reach =
      std::max<double>(options_.half_window,
                       options_.affine_half_window * options_.max_affine_stretch * std::sqrt(2.0));
  return KltPyramid(grey, options_.pyramid_levels, static_cast<int>(std::ceil(reach)) + 4);
}

std::vector<Track> KltTracker::track(const cv::Mat& previous, const cv::Mat& current,
                                     const std::vector<cv::Point2f>& points) const {
  return track(make_pyramid(previous), make_pyramid(current), points);
}

std::vector<Track> KltTracker::track(const KltPyramid& previous, const KltPyramid& current,
                                     const std::vector<cv::Point2f>& points,
                                     const std::vector<cv::Point2f>* initial_points,
                                     const std::vector<Eigen::Matrix2d>* initial_affine) const {
  if ((initial_points != nullptr && initial_points->size() != points.size()) ||
      (initial_affine != nullptr && initial_affine->size() != points.size())) {
    throw std::invalid_argument("KltTracker::track: one initial guess per point expected");
  }
  if (previous.levels() != current.levels() || previous.border() != current.border() ||
      previous.size(0) != current.size(0)) {
    throw std::invalid_argument("KltTracker::track: pyramids of different shapes");
  }
  std::vector<Track> tracks(points.size());
  for (std::size_t k = 0; k < points.size(); ++k) {
    const cv::Point2f guess = initial_points != nullptr ? (*initial_points)[k] : points[k];
    const bool has_affine = initial_affine != nullptr && options_.affine;
    // The affine refinement can run away on real windows that straddle a depth edge
    // or are textured in one direction only; with affine_fallback the converged
    // translation estimate stands instead (Shi and Tomasi's own split: translation to
    // track, affine to judge), still judged by the dissimilarity check.
    const auto track_with_fallback = [&](const KltPyramid& from, const KltPyramid& to,
                                         const cv::Point2f& point, const cv::Point2f& start,
                                         const Eigen::Matrix2d& affine) {
      Track track = track_one(from, to, point, start, affine, false);
      if (options_.affine && options_.affine_fallback && track.status == TrackStatus::kDiverged) {
        track = track_one(from, to, point, start, Eigen::Matrix2d::Identity(), true);
      }
      return track;
    };
    Track forward =
        track_with_fallback(previous, current, points[k], guess,
                            has_affine ? (*initial_affine)[k] : Eigen::Matrix2d::Identity());
    forward.forward_backward_error = std::numeric_limits<double>::quiet_NaN();
    if (options_.forward_backward && forward.ok()) {
      const Eigen::Matrix2d inverse = forward.affine.inverse();
      const Track backward =
          track_with_fallback(current, previous, forward.point, points[k], inverse);
      if (backward.status == TrackStatus::kOutOfImage ||
          backward.status == TrackStatus::kLowTexture ||
          backward.status == TrackStatus::kDiverged) {
        forward.status = TrackStatus::kForwardBackward;
        forward.forward_backward_error = std::numeric_limits<double>::infinity();
      } else {
        const cv::Point2f miss = backward.point - points[k];
        forward.forward_backward_error = std::hypot(miss.x, miss.y);
        if (forward.forward_backward_error > options_.max_forward_backward_error) {
          forward.status = TrackStatus::kForwardBackward;
        }
      }
    }
    tracks[k] = forward;
  }
  return tracks;
}

Track KltTracker::track_one(const KltPyramid& previous, const KltPyramid& current,
                            const cv::Point2f& point, const cv::Point2f& initial_point,
                            const Eigen::Matrix2d& initial_affine,
                            bool translation_only) const {
  Track result;
  result.dissimilarity = std::numeric_limits<double>::quiet_NaN();
  const int border = previous.border();
  const int h = options_.half_window;
  const int ha = options_.affine_half_window;
  const int max_side = 2 * std::max(h, ha) + 1;
  thread_local Workspace work;
  work.reserve(max_side * max_side);

  // Start from a known warp (e.g. the backward pass of the forward-backward check)
  // by going straight to the affine stage on the finest level.
  const bool affine = options_.affine && !translation_only;
  const bool warp_given = affine && !initial_affine.isIdentity(0.0);
  Eigen::Vector2d position(initial_point.x, initial_point.y);  // level-0 coordinates

  if (!warp_given) {
    // Stage 1: translation, coarse to fine (Bouguet).
    const int count = (2 * h + 1) * (2 * h + 1);
    const int top = previous.levels();
    bool low_texture_at_finest = false;
    for (int level = top; level >= 0; --level) {
      const double s = scale_of(level);
      const double tx = static_cast<double>(point.x) * s + border;
      const double ty = static_cast<double>(point.y) * s + border;
      double qx = position.x() * s + border;
      double qy = position.y() * s + border;
      if (!sample_translated_window(previous.image(level), tx, ty, h, work.templ.data()) ||
          !sample_translated_window(previous.gradient_x(level), tx, ty, h, work.gx.data()) ||
          !sample_translated_window(previous.gradient_y(level), tx, ty, h, work.gy.data())) {
        result.status = TrackStatus::kOutOfImage;
        return result;
      }
      double gxx = 0.0;
      double gxy = 0.0;
      double gyy = 0.0;
      for (int k = 0; k < count; ++k) {
        const auto gx = static_cast<double>(work.gx[k]);
        const auto gy = static_cast<double>(work.gy[k]);
        gxx += gx * gx;
        gxy += gx * gy;
        gyy += gy * gy;
      }
      const double determinant = gxx * gyy - gxy * gxy;
      const double min_eigenvalue =
          0.5 * (gxx + gyy - std::sqrt((gxx - gyy) * (gxx - gyy) + 4.0 * gxy * gxy)) / count;
      if (min_eigenvalue < options_.min_eigenvalue || !(determinant > 0.0)) {
        // Too little texture at this level: carry the guess on (as OpenCV does);
        // at the finest level the track fails.
        if (level == 0) low_texture_at_finest = true;
        if (level > 0) continue;
        break;
      }
      double previous_dx = 0.0;
      double previous_dy = 0.0;
      for (int iteration = 0; iteration < options_.max_iterations; ++iteration) {
        if (!sample_translated_window(current.image(level), qx, qy, h, work.warped.data())) {
          result.status = TrackStatus::kOutOfImage;
          return result;
        }
        double ex = 0.0;
        double ey = 0.0;
        for (int k = 0; k < count; ++k) {
          const auto difference = static_cast<double>(work.templ[k] - work.warped[k]);
          ex += difference * static_cast<double>(work.gx[k]);
          ey += difference * static_cast<double>(work.gy[k]);
        }
        const double dx = (gyy * ex - gxy * ey) / determinant;
        const double dy = (gxx * ey - gxy * ex) / determinant;
        ++result.iterations;
        if (iteration > 0 && std::abs(dx + previous_dx) < 0.01 &&
            std::abs(dy + previous_dy) < 0.01) {
          // Oscillating between two positions: settle in the middle.
          qx += 0.5 * dx;
          qy += 0.5 * dy;
          break;
        }
        qx += dx;
        qy += dy;
        if (dx * dx + dy * dy < options_.epsilon * options_.epsilon) break;
        previous_dx = dx;
        previous_dy = dy;
      }
      position = Eigen::Vector2d((qx - border) / s, (qy - border) / s);
    }
    if (low_texture_at_finest) {
      result.status = TrackStatus::kLowTexture;
      result.point =
          cv::Point2f(static_cast<float>(position.x()), static_cast<float>(position.y()));
      return result;
    }
  }

  const cv::Size size0 = previous.size(0);
  const double tx = static_cast<double>(point.x) + border;
  const double ty = static_cast<double>(point.y) + border;

  if (!affine) {
    // Translation only: the dissimilarity on the translation window.
    const int count = (2 * h + 1) * (2 * h + 1);
    sample_translated_window(previous.image(0), tx, ty, h, work.templ.data());
    const WindowStatistics t_stats = statistics(work.templ.data(), count);
    if (!sample_translated_window(current.image(0), position.x() + border, position.y() + border, h,
                                  work.warped.data())) {
      result.status = TrackStatus::kOutOfImage;
      return result;
    }
    if (!photometric_residual(work.warped.data(), work.templ.data(), t_stats, count,
                              options_.photometric, result.gain, result.bias,
                              work.residual.data())) {
      result.status = TrackStatus::kDiverged;
    } else {
      result.dissimilarity = normalised_rms(work.residual.data(), count, t_stats);
    }
  } else {
    // Stage 2: affine, inverse compositional on the finest level.
    const int count = (2 * ha + 1) * (2 * ha + 1);
    if (!sample_translated_window(previous.image(0), tx, ty, ha, work.templ.data()) ||
        !sample_translated_window(previous.gradient_x(0), tx, ty, ha, work.gx.data()) ||
        !sample_translated_window(previous.gradient_y(0), tx, ty, ha, work.gy.data())) {
      result.status = TrackStatus::kOutOfImage;
      return result;
    }
    const WindowStatistics t_stats = statistics(work.templ.data(), count);
    // Steepest-descent images of W(x; p) = [(1+p0) x + p1 y + p4; p2 x + (1+p3) y + p5]
    // with x, y in units of the half window (conditioning), and the 6x6 Hessian.
    Eigen::Matrix<double, 6, 6> hessian = Eigen::Matrix<double, 6, 6>::Zero();
    const double unit = 1.0 / ha;
    {
      int k = 0;
      for (int v = -ha; v <= ha; ++v) {
        for (int u = -ha; u <= ha; ++u, ++k) {
          const double x = u * unit;
          const double y = v * unit;
          const auto gx = static_cast<double>(work.gx[k]);
          const auto gy = static_cast<double>(work.gy[k]);
          const Eigen::Matrix<double, 6, 1> sd(gx * x, gx * y, gy * x, gy * y, gx, gy);
          hessian.selfadjointView<Eigen::Lower>().rankUpdate(sd);
        }
      }
    }
    const Eigen::LDLT<Eigen::Matrix<double, 6, 6>> solver(hessian.selfadjointView<Eigen::Lower>());
    if (solver.info() != Eigen::Success || !(solver.rcond() > 1e-10)) {
      result.status = TrackStatus::kLowTexture;
      return result;
    }
    // The warp maps template offsets (px) to padded current-image coordinates.
    Eigen::Matrix2d A = initial_affine;
    Eigen::Vector2d c = position + Eigen::Vector2d::Constant(border);
    const Eigen::Vector2d start = c;
    bool converged = false;
    bool sampled = false;
    double last_step = std::numeric_limits<double>::infinity();
    for (int iteration = 0; iteration < options_.affine_max_iterations; ++iteration) {
      if (!sample_warped_window(current.image(0), A, c, ha, work.warped.data())) {
        result.status = TrackStatus::kOutOfImage;
        return result;
      }
      if (!photometric_residual(work.warped.data(), work.templ.data(), t_stats, count,
                                options_.photometric, result.gain, result.bias,
                                work.residual.data())) {
        result.status = TrackStatus::kDiverged;
        return result;
      }
      sampled = true;
      if (converged) break;  // residual at the final warp, for the dissimilarity
      Eigen::Matrix<double, 6, 1> rhs = Eigen::Matrix<double, 6, 1>::Zero();
      int k = 0;
      for (int v = -ha; v <= ha; ++v) {
        const double y = v * unit;
        for (int u = -ha; u <= ha; ++u, ++k) {
          const double x = u * unit;
          const auto r = static_cast<double>(work.residual[k]);
          const double gr_x = static_cast<double>(work.gx[k]) * r;
          const double gr_y = static_cast<double>(work.gy[k]) * r;
          rhs(0) += gr_x * x;
          rhs(1) += gr_x * y;
          rhs(2) += gr_y * x;
          rhs(3) += gr_y * y;
          rhs(4) += gr_x;
          rhs(5) += gr_y;
        }
      }
      const Eigen::Matrix<double, 6, 1> delta = solver.solve(rhs);
      // Back to pixel units: the linear part was solved per half window.
      Eigen::Matrix2d delta_A;
      delta_A << 1.0 + delta(0) * unit, delta(1) * unit, delta(2) * unit, 1.0 + delta(3) * unit;
      const Eigen::Vector2d delta_t(delta(4), delta(5));
      // W <- W o W(delta)^-1.
      const Eigen::Matrix2d delta_A_inverse = delta_A.inverse();
      const Eigen::Matrix2d new_A = A * delta_A_inverse;
      const Eigen::Vector2d new_c = c - new_A * delta_t;
      last_step = 0.0;
      for (const Eigen::Vector2d& corner : {Eigen::Vector2d(-ha, -ha), Eigen::Vector2d(ha, -ha),
                                            Eigen::Vector2d(-ha, ha), Eigen::Vector2d(ha, ha)}) {
        last_step = std::max(last_step, ((new_A - A) * corner + (new_c - c)).norm());
      }
      A = new_A;
      c = new_c;
      ++result.iterations;
      if (!A.allFinite() || !c.allFinite()) {
        result.status = TrackStatus::kDiverged;
        return result;
      }
      const Eigen::Vector2d singular = A.jacobiSvd().singularValues();
      if (singular(0) > options_.max_affine_stretch ||
          singular(1) < 1.0 / options_.max_affine_stretch || (c - start).norm() > ha) {
        result.status = TrackStatus::kDiverged;
        return result;
      }
      if (last_step < options_.affine_epsilon) converged = true;
    }
    if (!converged && !(last_step < 0.1)) {
      result.status = TrackStatus::kDiverged;
      return result;
    }
    if (sampled) result.dissimilarity = normalised_rms(work.residual.data(), count, t_stats);
    result.affine = A;
    position = c - Eigen::Vector2d::Constant(border);
  }

  result.point = cv::Point2f(static_cast<float>(position.x()), static_cast<float>(position.y()));
  if (result.status != TrackStatus::kTracked) return result;
  if (!(position.x() >= 0.0 && position.y() >= 0.0 && position.x() <= size0.width - 1.0 &&
        position.y() <= size0.height - 1.0)) {
    result.status = TrackStatus::kOutOfImage;
  } else if (options_.max_dissimilarity > 0.0 &&
             !(result.dissimilarity <= options_.max_dissimilarity)) {
    result.status = TrackStatus::kDissimilar;
  }
  return result;
}

}  // namespace ekfslam::vision
