// KLT on real images with exact ground truth: the affine tracker's median error on a
// synthetic affine warp, translation-only beside it under shear, our translation
// tracker against cv::calcOpticalFlowPyrLK on the same points, the dissimilarity
// check on changed patches, and the forward-backward check.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <stdexcept>

#include "ekfslam/vision/evaluation/klt_accuracy.hpp"
#include "ekfslam/vision/klt.hpp"
#include "ekfslam/testing/test_support.hpp"

namespace ekfslam::vision {
namespace {

namespace fs = std::filesystem;

using ekfslam::testing::datasets_dir;

cv::Mat read_grey(const fs::path& relative) {
  const fs::path path = datasets_dir() / relative;
  cv::Mat image = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
  if (image.empty()) {
    throw std::runtime_error("test image not found: " + path.string() +
                             " (set EKFSLAM_DATASETS to the datasets folder)");
  }
  return image;
}

cv::Mat euroc_frame() {
  return read_grey(fs::path("euroc_V1_01_easy_micro") / "mav0" / "cam0" / "data" /
                   "1403715273262142976.png");
}

cv::Mat box_in_scene() {
  return read_grey(fs::path("opencv_samples") / "homography" / "box_in_scene.png");
}

Eigen::Vector2d centre_of(const cv::Mat& image) {
  return {0.5 * (image.cols - 1), 0.5 * (image.rows - 1)};
}

KltAccuracyOptions evaluation_options() {
  KltAccuracyOptions options;
  options.max_points = 150;  // enough for medians, fast under ASan
  return options;
}

TEST(Klt, AffineTrackerIsAccurateToAHundredthOfAPixelOnARealImage) {
  const cv::Mat image = euroc_frame();
  const AffineWarp warp = AffineWarp::about("rot -7 deg, scale 0.93, shear 0.05", centre_of(image),
                                            -7.0, 0.93, 0.05, {3.2, -2.4});
  const KltScenario s = evaluate_klt_on_warp(image, "euroc", warp, evaluation_options());
  const TrackerFigures& affine = s.trackers[0];
  const TrackerFigures& opencv = s.trackers[2];
  std::cout << "affine median " << affine.median_error << " p90 " << affine.p90_error << " kept "
            << affine.tracked << "/" << affine.points << "; opencv median " << opencv.median_error
            << "\n";
  // The target of the issue; measured 0.02 px over 20 warped real images.
  EXPECT_LT(affine.median_error, 0.05);
  EXPECT_LT(affine.p90_error, 0.15);
  // Exact warp, no occlusion: the dissimilarity check keeps nearly all tracks.
  EXPECT_LT(affine.share_dropped(), 0.05);
  EXPECT_GT(affine.tracked, affine.points * 9 / 10);
  // A translation model cannot follow 7 deg and 7 % scale across a 21 px window.
  EXPECT_GT(opencv.median_error, 5.0 * affine.median_error);
}

TEST(Klt, TranslationOnlyIsWorseUnderShear) {
  const cv::Mat image = box_in_scene();
  const AffineWarp warp =
      AffineWarp::about("shear 0.08", centre_of(image), 0.0, 1.0, 0.08, {-2.1, 1.3});
  KltAccuracyOptions options = evaluation_options();
  options.klt.max_dissimilarity = 0.0;  // compare the trackers on every point
  const KltScenario s = evaluate_klt_on_warp(image, "box", warp, options);
  const double affine = s.common_median_error[0];
  const double translation = s.common_median_error[1];
  std::cout << "shear: affine " << affine << " translation " << translation << " on "
            << s.common_points << " points\n";
  ASSERT_GT(s.common_points, 100);
  // Shear 0.08 displaces the window's rows by up to 0.8 px relative to its centre:
  // the translation fit is pulled by a few tenths (0.21 px measured), the affine fit
  // is not (0.02 px).
  EXPECT_GT(translation, 0.1);
  EXPECT_GT(translation, 4.0 * affine);
}

TEST(Klt, TranslationTrackerMatchesOpenCvOnTheSamePoints) {
  // The same algorithm (Bouguet's pyramidal LK, 21x21, 3 levels, 30 iterations or
  // 0.01 px): on the same points both must land equally close to the truth.
  const cv::Mat image = box_in_scene();
  const AffineWarp warp =
      AffineWarp::about("rotation 5 deg", centre_of(image), 5.0, 1.0, 0.0, {2.3, -1.7});
  KltAccuracyOptions options = evaluation_options();
  options.klt.max_dissimilarity = 0.0;
  const KltScenario s = evaluate_klt_on_warp(image, "box", warp, options);
  ASSERT_GT(s.common_points, 100);
  EXPECT_NEAR(s.common_median_error[1], s.common_median_error[2],
              0.02 + 0.05 * s.common_median_error[2]);
  EXPECT_GE(s.trackers[1].tracked, s.trackers[2].tracked - 3);
}

/// The image shifted by a known sub-pixel amount, with `patches` squares (31 px)
/// replaced by the content of another part of the image.
struct ChangedPair {
  cv::Mat first;
  cv::Mat second;
  AffineWarp warp;
  std::vector<cv::Point2f> points;
  std::vector<bool> changed;
};

ChangedPair changed_pair() {
  ChangedPair pair;
  cv::Mat image = euroc_frame();
  cv::GaussianBlur(image, pair.first, cv::Size(), 0.7);
  pair.warp = AffineWarp::about("shift", centre_of(image), 2.0, 1.02, 0.0, {1.6, -0.8});
  pair.second = warp_affine_exact(pair.first, pair.warp);
  // 52 px apart: a replaced 31 px patch never reaches another point's 21 px window.
  cv::goodFeaturesToTrack(pair.first, pair.points, 120, 0.01, 52.0);
  std::erase_if(pair.points, [&](const cv::Point2f& p) {
    return p.x < 40 || p.y < 40 || p.x > static_cast<float>(image.cols - 41) ||
           p.y > static_cast<float>(image.rows - 41);
  });
  // Every second point: its patch in the second image is replaced by the patch of the
  // point diametrically opposite (another object, same kind of texture).
  pair.changed.assign(pair.points.size(), false);
  const cv::Mat source = pair.second.clone();
  for (std::size_t k = 0; k < pair.points.size(); k += 2) {
    const Eigen::Vector2d q = pair.warp.apply(Eigen::Vector2d(pair.points[k].x, pair.points[k].y));
    const cv::Point target(static_cast<int>(q.x()) - 15, static_cast<int>(q.y()) - 15);
    const cv::Point donor(image.cols - 1 - target.x - 31, image.rows - 1 - target.y - 31);
    source(cv::Rect(donor, cv::Size(31, 31)))
        .copyTo(pair.second(cv::Rect(target, cv::Size(31, 31))));
    pair.changed[k] = true;
  }
  return pair;
}

TEST(Klt, DissimilarityCheckDropsTracksOnChangedPatches) {
  const ChangedPair pair = changed_pair();
  KltTracker tracker;  // affine, photometric, max_dissimilarity 0.25
  const std::vector<Track> tracks = tracker.track(pair.first, pair.second, pair.points);
  int changed = 0;
  int changed_dropped = 0;
  int unchanged = 0;
  int unchanged_kept = 0;
  for (std::size_t k = 0; k < tracks.size(); ++k) {
    if (pair.changed[k]) {
      ++changed;
      if (!tracks[k].ok()) ++changed_dropped;
    } else {
      ++unchanged;
      if (tracks[k].ok()) ++unchanged_kept;
    }
  }
  std::cout << "changed patches dropped " << changed_dropped << "/" << changed
            << ", unchanged kept " << unchanged_kept << "/" << unchanged << "\n";
  ASSERT_GE(changed, 10);
  // A replaced patch is unrelated content: its normalised residual is ~1, far above
  // 0.25, unless the donor happens to resemble the original.
  EXPECT_GE(changed_dropped, changed * 9 / 10);
  EXPECT_GE(unchanged_kept, unchanged * 9 / 10);
}

TEST(Klt, ForwardBackwardCheckFlagsTracksThatDoNotComeBack) {
  const ChangedPair pair = changed_pair();
  KltOptions options;
  options.max_dissimilarity = 0.0;  // isolate the forward-backward check
  options.forward_backward = true;
  KltTracker tracker(options);
  const std::vector<Track> tracks = tracker.track(pair.first, pair.second, pair.points);
  std::vector<double> round_trips;
  int changed = 0;
  int changed_flagged = 0;
  for (std::size_t k = 0; k < tracks.size(); ++k) {
    if (pair.changed[k]) {
      ++changed;
      if (!tracks[k].ok()) ++changed_flagged;
    } else if (tracks[k].ok()) {
      round_trips.push_back(tracks[k].forward_backward_error);
    }
  }
  std::sort(round_trips.begin(), round_trips.end());
  ASSERT_FALSE(round_trips.empty());
  const double median = round_trips[round_trips.size() / 2];
  std::cout << "forward-backward: median round trip " << median << " px, changed flagged "
            << changed_flagged << "/" << changed << "\n";
  // A consistent track returns to within its accuracy (hundredths of a pixel).
  EXPECT_LT(median, 0.05);
  EXPECT_GE(round_trips.size(), (tracks.size() - changed) * 9 / 10);
  // Tracks pulled onto foreign content converge somewhere that does not lead back.
  EXPECT_GE(changed_flagged, changed / 2);
}

TEST(Klt, FlatWindowsAreLowTexture) {
  const cv::Mat flat(120, 160, CV_8UC1, cv::Scalar(128));
  KltTracker tracker;
  const std::vector<Track> tracks = tracker.track(flat, flat, {cv::Point2f(80.0f, 60.0f)});
  ASSERT_EQ(tracks.size(), 1u);
  EXPECT_EQ(tracks[0].status, TrackStatus::kLowTexture);
}

TEST(Klt, GivenWarpStartsTheAffineStageDirectly) {
  // Seeded with the true local affine map and a 2 px error, the affine stage alone
  // converges on the exact warp.
  const cv::Mat image = euroc_frame();
  cv::Mat source;
  cv::GaussianBlur(image, source, cv::Size(), 0.7);
  const AffineWarp warp =
      AffineWarp::about("rot 25 deg, scale 0.8", centre_of(image), 25.0, 0.8, 0.0, {0.0, 0.0});
  const cv::Mat warped = warp_affine_exact(source, warp);
  std::vector<cv::Point2f> points;
  cv::goodFeaturesToTrack(source, points, 80, 0.01, 15.0);
  std::erase_if(points, [&](const cv::Point2f& p) {
    const Eigen::Vector2d q = warp.apply(Eigen::Vector2d(p.x, p.y));
    return q.x() < 40 || q.y() < 40 || q.x() > image.cols - 41 || q.y() > image.rows - 41 ||
           p.x < 40 || p.y < 40 || p.x > static_cast<float>(image.cols - 41) ||
           p.y > static_cast<float>(image.rows - 41);
  });
  std::vector<cv::Point2f> guesses;
  std::vector<Eigen::Matrix2d> affine(points.size(), warp.A);
  for (const cv::Point2f& p : points) {
    const Eigen::Vector2d q = warp.apply(Eigen::Vector2d(p.x, p.y));
    guesses.emplace_back(static_cast<float>(q.x() + 1.5), static_cast<float>(q.y() - 1.3));
  }
  KltTracker tracker;
  const std::vector<Track> tracks = tracker.track(
      tracker.make_pyramid(source), tracker.make_pyramid(warped), points, &guesses, &affine);
  std::vector<double> errors;
  for (std::size_t k = 0; k < points.size(); ++k) {
    if (!tracks[k].ok()) continue;
    const Eigen::Vector2d q = warp.apply(Eigen::Vector2d(points[k].x, points[k].y));
    errors.push_back(std::hypot(static_cast<double>(tracks[k].point.x) - q.x(),
                                static_cast<double>(tracks[k].point.y) - q.y()));
  }
  ASSERT_GT(errors.size(), points.size() * 8 / 10);
  std::sort(errors.begin(), errors.end());
  EXPECT_LT(errors[errors.size() / 2], 0.05);
}

}  // namespace
}  // namespace ekfslam::vision
