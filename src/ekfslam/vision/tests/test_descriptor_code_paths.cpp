// The descriptor extractor's AVX2 code paths (chosen at run time) give the same
// descriptors and orientations as the SSE2 / scalar fallback, on a real image at
// every support position: interior, clipped by each border, on images down to a few
// pixels wide (where the vector loops' reads past a row's end matter).

#include <gtest/gtest.h>

#include <algorithm>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <vector>

#include "ekfslam/vision/corners.hpp"
#include "ekfslam/vision/descriptors.hpp"
#include "ekfslam/vision/evaluation/stereo_datasets.hpp"
#include "ekfslam/vision/evaluation/stereo_evaluation.hpp"

namespace ekfslam::vision {
namespace {

cv::Mat swing_frame() {
  return read_gray_image(shared_datasets_dir() / "swing_sample" / "image_1" / "000100.png");
}

struct PathDifference {
  double descriptor = 0.0;  // largest |difference| of one entry
  double angle_deg = 0.0;
};

PathDifference compare_paths(const cv::Mat& image, const std::vector<cv::Point2f>& points,
                             SiftDescriptorOptions options) {
  options.allow_avx2 = true;
  SiftDescriptorExtractor fast(options);
  options.allow_avx2 = false;
  SiftDescriptorExtractor fallback(options);
  const SiftDescriptors a = fast.compute(image, points);
  const SiftDescriptors b = fallback.compute(image, points);
  PathDifference difference;
  difference.descriptor = cv::norm(a.descriptors, b.descriptors, cv::NORM_INF);
  for (std::size_t k = 0; k < points.size(); ++k) {
    difference.angle_deg = std::max(
        difference.angle_deg, static_cast<double>(std::abs(a.angles_deg[k] - b.angles_deg[k])));
  }
  // Given orientations (another view's) go through the same sample loop.
  const SiftDescriptors c = fast.compute(image, points, a.angles_deg);
  const SiftDescriptors e = fallback.compute(image, points, a.angles_deg);
  difference.descriptor =
      std::max(difference.descriptor, cv::norm(c.descriptors, e.descriptors, cv::NORM_INF));
  return difference;
}

std::vector<cv::Point2f> corners_and_border_points(const cv::Mat& image) {
  std::vector<cv::Point2f> points;
  for (const Corner& c : detect_locally_maximal(image)) points.emplace_back(c.x, c.y);
  const auto w = static_cast<float>(image.cols - 1);
  const auto h = static_cast<float>(image.rows - 1);
  for (const float t : {0.0f, 0.25f, 0.5f, 1.0f}) {
    points.emplace_back(t * w, 0.0f);
    points.emplace_back(t * w, h);
    points.emplace_back(0.0f, t * h);
    points.emplace_back(w, t * h);
    points.emplace_back(t * w, 1.0f);
    points.emplace_back(w - 2.0f, t * h);
  }
  return points;
}

// Unit descriptors of entries up to 0.2: a convention or indexing slip in one path
// moves entries by 1e-2 or more; the paths do the same float operations in the same
// order, so the bound only leaves room for a compiler's reassociation.
constexpr double kMaxDescriptorDifference = 1e-5;

TEST(DescriptorCodePaths, Avx2EqualsFallbackOnARealFrame) {
  const cv::Mat image = swing_frame();
  const std::vector<cv::Point2f> points = corners_and_border_points(image);
  ASSERT_GT(points.size(), 500u);
  for (const double scale : {2.0, 1.6, 3.3}) {
    SiftDescriptorOptions options;
    options.scale = scale;
    const PathDifference difference = compare_paths(image, points, options);
    EXPECT_LE(difference.descriptor, kMaxDescriptorDifference) << "scale " << scale;
    EXPECT_LE(difference.angle_deg, 1e-3) << "scale " << scale;
  }
}

TEST(DescriptorCodePaths, Avx2EqualsFallbackOnNarrowImages) {
  const cv::Mat frame = swing_frame();
  std::mt19937 random(7);
  for (const int width : {3, 5, 8, 9, 12, 31}) {
    const cv::Mat image = frame(cv::Rect(200, 150, width, 40)).clone();
    std::vector<cv::Point2f> points;
    std::uniform_real_distribution<float> x(0.0f, static_cast<float>(width - 1));
    std::uniform_real_distribution<float> y(0.0f, 39.0f);
    for (int k = 0; k < 40; ++k) points.emplace_back(x(random), y(random));
    const PathDifference difference = compare_paths(image, points, SiftDescriptorOptions{});
    EXPECT_LE(difference.descriptor, kMaxDescriptorDifference) << "width " << width;
    EXPECT_LE(difference.angle_deg, 1e-3) << "width " << width;
  }
}

}  // namespace
}  // namespace ekfslam::vision
