#include "ekfslam/vision/corners.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

namespace ekfslam::vision {
namespace {

void require_gray8(const cv::Mat& gray, const char* who) {
  if (gray.empty() || gray.type() != CV_8UC1) {
    throw std::invalid_argument(fmt::format("{}: need a non-empty CV_8UC1 image", who));
  }
}

void require_response(const cv::Mat& response, const char* who) {
  if (response.empty() || response.type() != CV_32FC1) {
    throw std::invalid_argument(fmt::format("{}: need a non-empty CV_32FC1 response", who));
  }
}

// cv::cornerMinEigenVal on 8-bit input scales the Sobel gradients by
// 1 / (2^(aperture-1) · block · 255) and sums over the block without normalising; for a
// 3x3 Sobel (gain 8 on a ramp) its eigenvalues are 4/255² times the window mean of
// the squared gradient in grey levels per pixel, whatever the block size.
constexpr double kMinEigenToGreyPerPixelSquared = 255.0 * 255.0 / 4.0;

}  // namespace

cv::Mat harris_response(const cv::Mat& gray, const HarrisParams& params) {
  require_gray8(gray, "harris_response");
  cv::Mat response;
  if (!(params.integration_sigma > 0.0)) {
    cv::cornerHarris(gray, response, params.block_size, params.aperture, params.k,
                     cv::BORDER_REFLECT_101);
    return response;
  }
  // Gaussian integration window: a single peak per corner (a box window gives a
  // plateau as wide as the box, where noise picks the maximum).
  cv::Mat dx, dy;
  const double scale = 1.0 / (8.0 * 255.0);  // Sobel 3x3 gain 8, grey levels in [0, 1]
  cv::Sobel(gray, dx, CV_32F, 1, 0, params.aperture, scale, 0.0, cv::BORDER_REFLECT_101);
  cv::Sobel(gray, dy, CV_32F, 0, 1, params.aperture, scale, 0.0, cv::BORDER_REFLECT_101);
  cv::Mat xx = dx.mul(dx), xy = dx.mul(dy), yy = dy.mul(dy);
  const cv::Size automatic(0, 0);
  cv::GaussianBlur(xx, xx, automatic, params.integration_sigma, 0.0, cv::BORDER_REFLECT_101);
  cv::GaussianBlur(xy, xy, automatic, params.integration_sigma, 0.0, cv::BORDER_REFLECT_101);
  cv::GaussianBlur(yy, yy, automatic, params.integration_sigma, 0.0, cv::BORDER_REFLECT_101);
  response.create(gray.size(), CV_32F);
  const auto k = static_cast<float>(params.k);
  for (int y = 0; y < gray.rows; ++y) {
    const float* a = xx.ptr<float>(y);
    const float* b = xy.ptr<float>(y);
    const float* c = yy.ptr<float>(y);
    float* r = response.ptr<float>(y);
    for (int x = 0; x < gray.cols; ++x) {
      const float trace = a[x] + c[x];
      r[x] = a[x] * c[x] - b[x] * b[x] - k * trace * trace;
    }
  }
  return response;
}

float harris_floor(const HarrisParams& params) {
  // An ideal right-angle corner (one bright quadrant) of the floor's contrast, its
  // Harris measure at the strongest pixel.
  constexpr int kSize = 32;
  const double base = 100.0;
  cv::Mat corner(kSize, kSize, CV_8UC1, cv::Scalar(base));
  const double bright = std::clamp(base + params.min_corner_contrast, 0.0, 255.0);
  corner(cv::Rect(kSize / 2, kSize / 2, kSize / 2, kSize / 2)).setTo(cv::Scalar(bright));
  HarrisParams no_floor = params;
  no_floor.min_corner_contrast = 0.0;
  const cv::Mat response = harris_response(corner, no_floor);
  double max_value = 0.0;
  cv::minMaxLoc(response, nullptr, &max_value);
  return static_cast<float>(max_value);
}

std::vector<Corner> locally_maximal_corners(const cv::Mat& response, int half_window, float floor,
                                            int border) {
  require_response(response, "locally_maximal_corners");
  if (half_window < 1) {
    throw std::invalid_argument("locally_maximal_corners: half_window must be at least 1");
  }
  // Max filter over (2W+1)^2: OpenCV dilates with a rectangle as a row pass and a
  // column pass (separable, vectorised), O(W) per pixel instead of O(W^2).
  const int side = 2 * half_window + 1;
  cv::Mat neighbourhood_max;
  cv::dilate(response, neighbourhood_max, cv::getStructuringElement(cv::MORPH_RECT, {side, side}),
             {-1, -1}, 1, cv::BORDER_REPLICATE);
  std::vector<Corner> corners;
  corners.reserve(1024);
  const int rows = response.rows;
  const int cols = response.cols;
  const int first = std::max(border, 0);
  for (int y = first; y < rows - first; ++y) {
    const float* r = response.ptr<float>(y);
    const float* m = neighbourhood_max.ptr<float>(y);
    for (int x = first; x < cols - first; ++x) {
      if (r[x] < m[x] || !(r[x] > floor)) continue;
      // Ties (exactly equal measures, e.g. on saturated or synthetic regions): keep
      // only the first in scan order.
      bool earlier_tie = false;
      for (int yy = std::max(0, y - half_window); yy <= y && !earlier_tie; ++yy) {
        const float* rr = response.ptr<float>(yy);
        const int x_end = yy < y ? std::min(cols - 1, x + half_window) : x - 1;
        for (int xx = std::max(0, x - half_window); xx <= x_end; ++xx) {
          if (rr[xx] == r[x]) {
            earlier_tie = true;
            break;
          }
        }
      }
      if (!earlier_tie) {
        corners.push_back({static_cast<float>(x), static_cast<float>(y), r[x]});
      }
    }
  }
  return corners;
}

std::vector<Corner> detect_locally_maximal(const cv::Mat& gray, int half_window,
                                           const HarrisParams& params) {
  const cv::Mat response = harris_response(gray, params);
  return locally_maximal_corners(response, half_window, harris_floor(params), params.border);
}

std::vector<Corner> percent_threshold_corners(const cv::Mat& response, double fraction,
                                              int border) {
  require_response(response, "percent_threshold_corners");
  if (!(fraction > 0.0) || !(fraction < 1.0)) {
    throw std::invalid_argument("percent_threshold_corners: fraction must be in (0, 1)");
  }
  double max_value = 0.0;
  cv::minMaxLoc(response, nullptr, &max_value);
  if (!(max_value > 0.0)) return {};
  const float threshold = static_cast<float>(fraction * max_value);
  cv::Mat local_max;
  cv::dilate(response, local_max, cv::Mat(), {-1, -1}, 1, cv::BORDER_REPLICATE);  // 3x3
  std::vector<Corner> corners;
  const int first = std::max(border, 0);
  for (int y = first; y < response.rows - first; ++y) {
    const float* r = response.ptr<float>(y);
    const float* m = local_max.ptr<float>(y);
    for (int x = first; x < response.cols - first; ++x) {
      if (r[x] >= threshold && r[x] >= m[x]) {
        corners.push_back({static_cast<float>(x), static_cast<float>(y), r[x]});
      }
    }
  }
  return corners;
}

std::vector<Corner> detect_percent_threshold(const cv::Mat& gray, double fraction,
                                             const HarrisParams& params) {
  return percent_threshold_corners(harris_response(gray, params), fraction, params.border);
}

std::vector<Corner> detect_shi_tomasi(const cv::Mat& gray, const ShiTomasiParams& params) {
  require_gray8(gray, "detect_shi_tomasi");
  if (params.window < 3 || params.min_distance < 0.0 || !(params.min_eigenvalue >= 0.0)) {
    throw std::invalid_argument("detect_shi_tomasi: need window >= 3, min_distance >= 0");
  }
  cv::Mat min_eigen;
  cv::cornerMinEigenVal(gray, min_eigen, params.window, 3, cv::BORDER_REFLECT_101);
  const float threshold =
      static_cast<float>(params.min_eigenvalue / kMinEigenToGreyPerPixelSquared);
  cv::Mat local_max;
  cv::dilate(min_eigen, local_max, cv::Mat(), {-1, -1}, 1, cv::BORDER_REPLICATE);
  std::vector<Corner> candidates;
  const int first = std::max(params.border, 0);
  for (int y = first; y < gray.rows - first; ++y) {
    const float* e = min_eigen.ptr<float>(y);
    const float* m = local_max.ptr<float>(y);
    for (int x = first; x < gray.cols - first; ++x) {
      if (e[x] > threshold && e[x] >= m[x]) {
        candidates.push_back(
            {static_cast<float>(x), static_cast<float>(y),
             static_cast<float>(static_cast<double>(e[x]) * kMinEigenToGreyPerPixelSquared)});
      }
    }
  }
  std::stable_sort(candidates.begin(), candidates.end(),
                   [](const Corner& a, const Corner& b) { return a.response > b.response; });
  // Greedy spacing on a grid of cells of side min_distance: only the 3x3 cells around
  // a candidate can hold an accepted window closer than min_distance.
  const double cell = std::max(params.min_distance, 1.0);
  const int grid_cols = static_cast<int>(std::ceil(gray.cols / cell)) + 1;
  const int grid_rows = static_cast<int>(std::ceil(gray.rows / cell)) + 1;
  std::vector<std::vector<int>> grid(static_cast<std::size_t>(grid_cols * grid_rows));
  const double min_distance_sq = params.min_distance * params.min_distance;
  std::vector<Corner> accepted;
  for (const Corner& candidate : candidates) {
    const int gx = static_cast<int>(static_cast<double>(candidate.x) / cell);
    const int gy = static_cast<int>(static_cast<double>(candidate.y) / cell);
    bool too_close = false;
    for (int cy = std::max(0, gy - 1); cy <= std::min(grid_rows - 1, gy + 1) && !too_close; ++cy) {
      for (int cx = std::max(0, gx - 1); cx <= std::min(grid_cols - 1, gx + 1) && !too_close;
           ++cx) {
        for (const int index : grid[static_cast<std::size_t>(cy * grid_cols + cx)]) {
          const Corner& other = accepted[static_cast<std::size_t>(index)];
          const double dx = static_cast<double>(other.x - candidate.x);
          const double dy = static_cast<double>(other.y - candidate.y);
          if (dx * dx + dy * dy < min_distance_sq) {
            too_close = true;
            break;
          }
        }
      }
    }
    if (too_close) continue;
    grid[static_cast<std::size_t>(gy * grid_cols + gx)].push_back(
        static_cast<int>(accepted.size()));
    accepted.push_back(candidate);
    if (params.max_count > 0 && static_cast<int>(accepted.size()) >= params.max_count) break;
  }
  return accepted;
}

}  // namespace ekfslam::vision
