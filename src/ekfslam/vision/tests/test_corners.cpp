// Corner selection: the Locally Maximal definition checked against brute force, its
// floor against flat noise, its behaviour under a local exposure change on a real
// swing frame (the paper's motivation) against Percent Threshold, and Shi-Tomasi
// spacing and threshold.

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>
#include <random>
#include <set>
#include <utility>

#include "ekfslam/vision/corners.hpp"
#include "ekfslam/vision/evaluation/stereo_datasets.hpp"
#include "ekfslam/vision/evaluation/stereo_evaluation.hpp"

namespace ekfslam::vision {
namespace {

using PixelSet = std::set<std::pair<int, int>>;

PixelSet pixels_of(const std::vector<Corner>& corners) {
  PixelSet out;
  for (const Corner& c : corners) out.insert({static_cast<int>(c.y), static_cast<int>(c.x)});
  return out;
}

// The definition, literally: the pixel's measure is the maximum of its (2W+1)^2
// neighbourhood (clipped at the image edge), above the floor; among equal maxima the
// first in scan order.
PixelSet brute_force_locally_maximal(const cv::Mat& response, int W, float floor, int border) {
  PixelSet out;
  for (int y = border; y < response.rows - border; ++y) {
    for (int x = border; x < response.cols - border; ++x) {
      const float r = response.at<float>(y, x);
      if (!(r > floor)) continue;
      bool is_max = true;
      for (int yy = std::max(0, y - W); yy <= std::min(response.rows - 1, y + W) && is_max; ++yy) {
        for (int xx = std::max(0, x - W); xx <= std::min(response.cols - 1, x + W); ++xx) {
          const float other = response.at<float>(yy, xx);
          const bool earlier = yy < y || (yy == y && xx < x);
          if (other > r || (other == r && earlier)) {
            is_max = false;
            break;
          }
        }
      }
      if (is_max) out.insert({y, x});
    }
  }
  return out;
}

TEST(LocallyMaximal, MatchesTheDefinitionOnRandomResponsesWithTies) {
  std::mt19937 rng(7);
  for (const int W : {1, 2, 4, 6}) {
    cv::Mat response(97, 131, CV_32F);
    // Quantised values so that plateaus (exact ties) occur often.
    std::uniform_int_distribution<int> level(0, 40);
    for (int y = 0; y < response.rows; ++y) {
      for (int x = 0; x < response.cols; ++x) {
        response.at<float>(y, x) = static_cast<float>(level(rng));
      }
    }
    const float floor = 3.0F;
    const int border = 5;
    const PixelSet fast = pixels_of(locally_maximal_corners(response, W, floor, border));
    const PixelSet reference = brute_force_locally_maximal(response, W, floor, border);
    EXPECT_EQ(fast, reference) << "W = " << W;
    EXPECT_GT(reference.size(), 10u);
  }
}

TEST(LocallyMaximal, FloorRejectsFlatNoiseButKeepsLowContrastCorners) {
  // Flat grey with sensor-like noise (sigma 1 grey level): no corners.
  cv::Mat noise_values(200, 200, CV_32F);
  cv::randn(noise_values, 0.0, 1.0);
  cv::Mat noise;
  cv::Mat(noise_values + 128.0F).convertTo(noise, CV_8U);
  const std::vector<Corner> from_noise = detect_locally_maximal(noise);
  // A checkerboard of 10-grey-level contrast (a dim, shadowed pattern) plus the same
  // noise: every inner junction is found.
  cv::Mat board(200, 200, CV_32F);
  for (int y = 0; y < board.rows; ++y) {
    for (int x = 0; x < board.cols; ++x) {
      board.at<float>(y, x) = ((x / 20 + y / 20) % 2) ? 133.0F : 123.0F;
    }
  }
  cv::Mat noisy_board;
  cv::Mat(board + noise_values).convertTo(noisy_board, CV_8U);
  const std::vector<Corner> from_board = detect_locally_maximal(noisy_board);
  std::size_t junctions_found = 0;
  for (int jy = 20; jy < 200 - 8; jy += 20) {
    for (int jx = 20; jx < 200 - 8; jx += 20) {
      for (const Corner& c : from_board) {
        if (std::abs(c.x - static_cast<float>(jx) + 0.5F) <= 1.5F &&
            std::abs(c.y - static_cast<float>(jy) + 0.5F) <= 1.5F) {
          ++junctions_found;
          break;
        }
      }
    }
  }
  // A noise maximum has Harris ~ (noise gradient)^4, below a 4-grey-level corner;
  // a 10-level corner is (10/4)^4 ~ 40 times above the floor.
  EXPECT_EQ(from_noise.size(), 0u);
  EXPECT_EQ(junctions_found, 81u);  // 9 x 9 inner junctions
}

TEST(LocallyMaximal, KeepsCornersInADarkenedRegionWherePercentThresholdLosesThem) {
  // The swing-angle paper's failure case on a real frame: part of the view turns
  // dark (shutter follows a sunlit region). Darken the right half 3x.
  const cv::Mat frame =
      read_gray_image(shared_datasets_dir() / "swing_sample" / "image_1" / "000000.png");
  cv::Mat darkened = frame.clone();
  const cv::Rect right_half(frame.cols / 2, 0, frame.cols - frame.cols / 2, frame.rows);
  darkened(right_half).convertTo(darkened(right_half), CV_8U, 1.0 / 3.0);
  const auto count_right = [&](const std::vector<Corner>& corners) {
    return static_cast<double>(std::count_if(corners.begin(), corners.end(), [&](const Corner& c) {
      return c.x >= static_cast<float>(right_half.x + 8);  // away from the seam
    }));
  };
  const double lm_before = count_right(detect_locally_maximal(frame));
  const double lm_after = count_right(detect_locally_maximal(darkened));
  const double pt_before = count_right(detect_percent_threshold(frame));
  const double pt_after = count_right(detect_percent_threshold(darkened));
  // Harris scales with contrast^4: a 3x darker region drops 81x in measure, below
  // 1 % of the bright half's maximum, so Percent Threshold loses all of it; Locally
  // Maximal compares only within (2W+1)^2 windows and keeps most of it (measured 71 %:
  // the floor and the quantisation of the darkened grey levels remove the weakest).
  EXPECT_GT(lm_before, 300.0);
  EXPECT_GT(lm_after, 0.65 * lm_before);
  EXPECT_LT(pt_after, 0.1 * pt_before);
}

TEST(Harris, GaussianWindowGivesOnePeakAtTheCorner) {
  // A right-angle corner at (39.5, 39.5) (the bright quadrant starts at 40): one
  // Locally Maximal corner, displaced into the corner's inside by about the window's
  // sigma as Harris maxima are (measured 1.5 px at sigma 2).
  cv::Mat image(80, 80, CV_8U, cv::Scalar(100));
  image(cv::Rect(40, 40, 40, 40)).setTo(cv::Scalar(160));
  HarrisParams gaussian;
  gaussian.integration_sigma = 2.0;
  const std::vector<Corner> corners = detect_locally_maximal(image, 4, gaussian);
  ASSERT_EQ(corners.size(), 1u);
  EXPECT_NEAR(corners[0].x, 39.5F, 2.0F);
  EXPECT_NEAR(corners[0].y, 39.5F, 2.0F);
  // Fewer corners than the 3x3 box on a real frame (measured ~950 against ~1 500).
  const cv::Mat frame =
      read_gray_image(shared_datasets_dir() / "swing_sample" / "image_1" / "000100.png");
  EXPECT_LT(detect_locally_maximal(frame, 4, gaussian).size(),
            detect_locally_maximal(frame).size() * 4 / 5);
}

TEST(LocallyMaximal, LargerWindowGivesFewerCorners) {
  const cv::Mat frame =
      read_gray_image(shared_datasets_dir() / "swing_sample" / "image_1" / "000000.png");
  const std::size_t w3 = detect_locally_maximal(frame, 3).size();
  const std::size_t w4 = detect_locally_maximal(frame, 4).size();
  const std::size_t w5 = detect_locally_maximal(frame, 5).size();
  EXPECT_GT(w3, w4);
  EXPECT_GT(w4, w5);
  // At most one corner per (W+1)^2 pixels: two maxima are more than W apart.
  EXPECT_LT(w4, static_cast<std::size_t>(frame.total() / 25));
}

TEST(ShiTomasi, WindowsAreSpacedAndAboveTheThreshold) {
  const cv::Mat frame =
      read_gray_image(shared_datasets_dir() / "swing_sample" / "image_0" / "000000.png");
  ShiTomasiParams params;
  params.min_distance = 12.0;
  params.min_eigenvalue = 100.0;
  const std::vector<Corner> windows = detect_shi_tomasi(frame, params);
  ASSERT_GT(windows.size(), 50u);
  for (std::size_t i = 0; i < windows.size(); ++i) {
    EXPECT_GT(windows[i].response, 100.0F);
    if (i > 0) {
      EXPECT_LE(windows[i].response, windows[i - 1].response);  // strongest first
    }
    for (std::size_t j = 0; j < i; ++j) {
      const float dx = windows[i].x - windows[j].x;
      const float dy = windows[i].y - windows[j].y;
      ASSERT_GE(dx * dx + dy * dy, 144.0F);
    }
  }
  params.max_count = 40;
  EXPECT_EQ(detect_shi_tomasi(frame, params).size(), 40u);
  // cv::goodFeaturesToTrack with the same spacing and an equal absolute threshold
  // (qualityLevel relative to its maximum) picks the same number of windows within a
  // few (it uses a 3x3 dilation and minDistance the same way).
  params.max_count = 0;
  cv::Mat eigen;
  cv::cornerMinEigenVal(frame, eigen, params.window, 3);
  double max_eigen = 0.0;
  cv::minMaxLoc(eigen, nullptr, &max_eigen);
  std::vector<cv::Point2f> opencv;
  const double quality = (100.0 / (255.0 * 255.0 / 4.0)) / max_eigen;
  cv::goodFeaturesToTrack(frame, opencv, 0, quality, params.min_distance, cv::noArray(),
                          params.window, false);
  const double ratio = static_cast<double>(windows.size()) / static_cast<double>(opencv.size());
  EXPECT_NEAR(ratio, 1.0, 0.1);
}

}  // namespace
}  // namespace ekfslam::vision
