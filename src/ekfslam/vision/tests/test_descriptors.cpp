// SIFT descriptors at given corners: equal to OpenCV's at the same keypoints, the
// angle similarity's properties, and ratio-test matching between a real image and
// a rotated, scaled copy with exact ground truth.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <numbers>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <stdexcept>

#include "ekfslam/vision/corners.hpp"
#include "ekfslam/vision/descriptors.hpp"
#include "ekfslam/vision/evaluation/klt_accuracy.hpp"
#include "ekfslam/vision/evaluation/stereo_datasets.hpp"
#include "ekfslam/vision/evaluation/stereo_evaluation.hpp"
#include "ekfslam/vision/stereo_matching.hpp"
#include "ekfslam/testing/test_support.hpp"

namespace ekfslam::vision {
namespace {

namespace fs = std::filesystem;

using ekfslam::testing::datasets_dir;

/// A real 512x384 image (the shovel camera's size); throws when missing.
cv::Mat box_in_scene() {
  const fs::path path = datasets_dir() / "opencv_samples" / "homography" / "box_in_scene.png";
  cv::Mat image = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
  if (image.empty()) {
    throw std::runtime_error("test image not found: " + path.string() +
                             " (set EKFSLAM_DATASETS to the datasets folder)");
  }
  return image;
}

std::vector<cv::Point2f> corners(const cv::Mat& image, int count) {
  std::vector<cv::Point2f> points;
  cv::goodFeaturesToTrack(image, points, count, 0.005, 6.0);
  return points;
}

TEST(Descriptors, EqualOpenCvSiftAtTheSameKeypoints) {
  const cv::Mat image = box_in_scene();
  std::vector<cv::Point2f> points = corners(image, 300);
  for (cv::Point2f& p : points) p = cv::Point2f(std::round(p.x), std::round(p.y));
  // sigma 1.6: the scale of OpenCV's first layer, which it computes at octave 0.
  SiftDescriptorOptions options;
  options.scale = 1.6;
  SiftDescriptorExtractor extractor(options);
  const SiftDescriptors ours = extractor.compute(image, points);
  std::vector<cv::KeyPoint> keypoints;
  for (std::size_t k = 0; k < points.size(); ++k) {
    keypoints.push_back(extractor.keypoint(points[k], ours.angles_deg[k]));
  }
  cv::Mat theirs;
  cv::SIFT::create()->compute(image, keypoints, theirs);
  ASSERT_EQ(theirs.rows, static_cast<int>(points.size()));
  std::vector<double> angles_deg;
  for (int k = 0; k < theirs.rows; ++k) {
    angles_deg.push_back(descriptor_angle(ours.descriptors.row(k), theirs.row(k)) * 180.0 /
                         std::numbers::pi);
  }
  std::sort(angles_deg.begin(), angles_deg.end());
  // OpenCV rounds its descriptor to bytes (x512 / norm): that alone is a few tenths
  // of a degree (0.35 deg measured); a convention error (y axis, rotation sense,
  // cell order) costs tens of degrees.
  EXPECT_LT(angles_deg[angles_deg.size() / 2], 1.0);
  EXPECT_LT(angles_deg.back(), 2.0);
}

TEST(Descriptors, AngleSimilarityIsAMetricOnDirections) {
  std::mt19937 random(5);
  std::uniform_real_distribution<float> uniform(0.0f, 1.0f);
  cv::Mat a(1, 128, CV_32F);
  cv::Mat b(1, 128, CV_32F);
  for (int k = 0; k < 128; ++k) {
    a.at<float>(k) = uniform(random);
    b.at<float>(k) = uniform(random);
  }
  EXPECT_NEAR(descriptor_angle(a, a), 0.0, 1e-3);
  EXPECT_NEAR(descriptor_angle(a, 3.0 * a), 0.0, 1e-3);  // length does not matter
  EXPECT_NEAR(descriptor_angle(a, b), descriptor_angle(b, a), 1e-12);
  EXPECT_GT(descriptor_angle(a, b), 0.0);
  EXPECT_NEAR(descriptor_angle(a, -a), std::numbers::pi, 1e-3);
  cv::Mat e0 = cv::Mat::zeros(1, 128, CV_32F);
  cv::Mat e1 = cv::Mat::zeros(1, 128, CV_32F);
  e0.at<float>(0) = 1.0f;
  e1.at<float>(1) = 2.0f;
  EXPECT_NEAR(descriptor_angle(e0, e1), std::numbers::pi / 2.0, 1e-12);
  // Triangle inequality on the sphere (c off the plane of a and b).
  cv::Mat c(1, 128, CV_32F);
  for (int k = 0; k < 128; ++k) c.at<float>(k) = uniform(random);
  EXPECT_LE(descriptor_angle(a, b), descriptor_angle(a, c) + descriptor_angle(c, b) + 1e-9);
}

TEST(Descriptors, RatioTestKeepsUnambiguousMatchesOnly) {
  // Query 0 has one clear neighbour, query 1 two equally near ones.
  cv::Mat train = cv::Mat::zeros(3, 4, CV_32F);
  train.at<float>(0, 0) = 1.0f;
  train.at<float>(1, 1) = 1.0f;
  train.at<float>(2, 1) = 1.0f;
  train.at<float>(2, 2) = 0.05f;
  cv::Mat query = cv::Mat::zeros(2, 4, CV_32F);
  query.at<float>(0, 0) = 1.0f;
  query.at<float>(0, 3) = 0.1f;
  query.at<float>(1, 1) = 1.0f;
  query.at<float>(1, 2) = 0.025f;
  const std::vector<DescriptorMatch> matches = match_ratio_test(query, train);
  ASSERT_EQ(matches.size(), 1u);
  EXPECT_EQ(matches[0].query, 0);
  EXPECT_EQ(matches[0].train, 0);
  EXPECT_NEAR(matches[0].angle, std::atan(0.1), 1e-6);
  EXPECT_NEAR(matches[0].second_angle, std::numbers::pi / 2.0, 1e-6);
}

struct MatchingScore {
  int accepted = 0;
  int correct = 0;
  double precision() const { return accepted > 0 ? static_cast<double>(correct) / accepted : 0.0; }
};

/// Corners detected independently in the image and its warped copy, described and
/// matched; a match is correct when the warp sends its point within 2 px of the
/// matched corner.
MatchingScore match_under_warp(const AffineWarp& warp, DescriptorOrientation orientation,
                               bool windowed) {
  const cv::Mat image = box_in_scene();
  const cv::Mat warped = warp_affine_exact(image, warp);
  const std::vector<cv::Point2f> points = corners(image, 600);
  const std::vector<cv::Point2f> warped_points = corners(warped, 600);
  SiftDescriptorOptions options;
  options.orientation = orientation;
  SiftDescriptorExtractor extractor(options);
  const cv::Mat query = extractor.compute(image, points).descriptors;
  const cv::Mat train = extractor.compute(warped, warped_points).descriptors;
  std::vector<DescriptorMatch> matches;
  if (windowed) {
    // Active matching: predictions 5 px off the truth, searched within 15 px.
    std::vector<cv::Point2f> predicted;
    for (const cv::Point2f& p : points) {
      const Eigen::Vector2d q = warp.apply(Eigen::Vector2d(p.x, p.y));
      predicted.emplace_back(static_cast<float>(q.x() + 3.0), static_cast<float>(q.y() - 4.0));
    }
    matches = match_ratio_test_in_windows(query, predicted, train, warped_points, 15.0);
  } else {
    matches = match_ratio_test(query, train);
  }
  MatchingScore score;
  for (const DescriptorMatch& m : matches) {
    const cv::Point2f& p = points[m.query];
    const Eigen::Vector2d truth = warp.apply(Eigen::Vector2d(p.x, p.y));
    const cv::Point2f& q = warped_points[m.train];
    ++score.accepted;
    if (std::hypot(static_cast<double>(q.x) - truth.x(), static_cast<double>(q.y) - truth.y()) <=
        2.0)
      ++score.correct;
  }
  return score;
}

TEST(Descriptors, RatioTestMatchesARealImageToARotatedScaledCopy) {
  const cv::Mat image = box_in_scene();
  const Eigen::Vector2d centre(0.5 * (image.cols - 1), 0.5 * (image.rows - 1));
  const AffineWarp warp =
      AffineWarp::about("rotation 30 deg, scale 0.9", centre, 30.0, 0.9, 0.0, {4.0, -3.0});
  const MatchingScore rotated =
      match_under_warp(warp, DescriptorOrientation::kDominantGradient, false);
  std::cout << "dominant orientation: " << rotated.correct << " / " << rotated.accepted
            << " correct\n";
  // Lowe (2004, fig. 11): the 0.8 ratio removes 90 % of the false matches; with no
  // occlusion between the two images at least 90 % of those kept should be right,
  // and the corners that both detections share (about half) should give 150+.
  EXPECT_GT(rotated.precision(), 0.90);
  EXPECT_GT(rotated.correct, 150);

  // Without orientation the 30 deg rotation breaks most descriptors: far fewer right.
  const MatchingScore upright = match_under_warp(warp, DescriptorOrientation::kUpright, false);
  std::cout << "upright: " << upright.correct << " / " << upright.accepted << " correct\n";
  EXPECT_LT(upright.correct, rotated.correct / 2);

  // Active matching within a search window about the predicted position finds at
  // least as many right matches (fewer competitors for the ratio test), but a corner
  // that was not detected again leaves its query with only a few unrelated
  // candidates, which the ratio test then cannot reject: the precision drops
  // (0.84 measured), which is why the paper verifies matches geometrically.
  const MatchingScore windowed =
      match_under_warp(warp, DescriptorOrientation::kDominantGradient, true);
  std::cout << "windowed: " << windowed.correct << " / " << windowed.accepted << " correct\n";
  EXPECT_GT(windowed.precision(), 0.75);
  EXPECT_GE(windowed.correct, rotated.correct);
}

TEST(Descriptors, MutualCheckNeverAddsMatches) {
  const cv::Mat image = box_in_scene();
  const std::vector<cv::Point2f> points = corners(image, 300);
  SiftDescriptorExtractor extractor;
  const cv::Mat d = extractor.compute(image, points).descriptors;
  cv::Mat noisy = d + 0.02;  // a perturbed copy
  RatioTestOptions mutual;
  mutual.mutual = true;
  const std::size_t plain = match_ratio_test(d, noisy).size();
  const std::size_t both_ways = match_ratio_test(d, noisy, mutual).size();
  EXPECT_LE(both_ways, plain);
  EXPECT_GT(both_ways, points.size() * 9 / 10);  // almost every descriptor finds itself
}

TEST(Descriptors, RejectsColourImages) {
  SiftDescriptorExtractor extractor;
  const cv::Mat colour(10, 10, CV_8UC3, cv::Scalar::all(0));
  EXPECT_THROW(extractor.compute(colour, {cv::Point2f(5, 5)}), std::invalid_argument);
}

// Our descriptor against cv::SIFT::compute on real image pairs with known geometry:
// the same Locally Maximal corners, the same orientations (ours, passed to OpenCV as
// KeyPoint::angle) and support (KeyPoint size 2 sigma), the same ratio test. A
// match is correct when the true position of the query lies within 2 px of the
// matched corner; recall is correct matches over the queries that have a corner
// within 2 px of their true position.
struct PrecisionRecall {
  int matchable = 0;
  int accepted = 0;
  int correct = 0;
  double precision() const { return accepted > 0 ? static_cast<double>(correct) / accepted : 0.0; }
  double recall() const { return matchable > 0 ? static_cast<double>(correct) / matchable : 0.0; }
};

std::vector<cv::Point2f> to_points(const std::vector<Corner>& corners) {
  std::vector<cv::Point2f> points;
  for (const Corner& c : corners) points.emplace_back(c.x, c.y);
  return points;
}

/// truth[i]: where query i truly is in the train image (NaN: unknown, not scored).
PrecisionRecall score(const std::vector<cv::Point2f>& truth,
                      const std::vector<cv::Point2f>& train_points,
                      const std::vector<DescriptorMatch>& matches) {
  constexpr float kRadius = 2.0f;
  PrecisionRecall out;
  for (const cv::Point2f& t : truth) {
    if (std::isnan(t.x)) continue;
    for (const cv::Point2f& p : train_points) {
      if (std::hypot(p.x - t.x, p.y - t.y) <= kRadius) {
        ++out.matchable;
        break;
      }
    }
  }
  for (const DescriptorMatch& m : matches) {
    const cv::Point2f& t = truth[static_cast<std::size_t>(m.query)];
    if (std::isnan(t.x)) continue;
    ++out.accepted;
    const cv::Point2f& p = train_points[static_cast<std::size_t>(m.train)];
    if (std::hypot(p.x - t.x, p.y - t.y) <= kRadius) ++out.correct;
  }
  return out;
}

struct OursAndOpenCv {
  PrecisionRecall ours;
  PrecisionRecall opencv;
};

OursAndOpenCv compare_with_opencv(const cv::Mat& query_image,
                                  const std::vector<cv::Point2f>& query_points,
                                  const cv::Mat& train_image,
                                  const std::vector<cv::Point2f>& train_points,
                                  const std::vector<cv::Point2f>& truth) {
  SiftDescriptorExtractor extractor;
  const SiftDescriptors query = extractor.compute(query_image, query_points);
  const SiftDescriptors train = extractor.compute(train_image, train_points);
  const auto opencv = [&](const cv::Mat& image, const std::vector<cv::Point2f>& points,
                          const std::vector<float>& angles) {
    std::vector<cv::KeyPoint> keypoints;
    for (std::size_t k = 0; k < points.size(); ++k) {
      keypoints.push_back(extractor.keypoint(points[k], angles[k]));
    }
    cv::Mat descriptors;
    cv::SIFT::create()->compute(image, keypoints, descriptors);
    EXPECT_EQ(descriptors.rows, static_cast<int>(points.size()));  // none dropped, same order
    return descriptors;
  };
  OursAndOpenCv out;
  out.ours = score(truth, train_points, match_ratio_test(query.descriptors, train.descriptors));
  out.opencv = score(truth, train_points,
                     match_ratio_test(opencv(query_image, query_points, query.angles_deg),
                                      opencv(train_image, train_points, train.angles_deg)));
  return out;
}

void print(const char* name, const OursAndOpenCv& r) {
  std::cout << name << ": ours " << r.ours.correct << "/" << r.ours.accepted
            << " correct (precision " << r.ours.precision() << ", recall " << r.ours.recall()
            << " of " << r.ours.matchable << "); OpenCV " << r.opencv.correct << "/"
            << r.opencv.accepted << " (precision " << r.opencv.precision() << ", recall "
            << r.opencv.recall() << ")\n";
}

// Margins against OpenCV's own figure on the same input: 3 points of precision and
// 15 % of its correct matches. The descriptors differ only in the image they sample
// (ours blurred to sigma = 2, the keypoint's scale; OpenCV samples its first layer,
// blurred to 1.6, for any keypoint of octave 0) and OpenCV's rounding to bytes.
// Measured (ours / OpenCV correct, precision): graffiti 160 / 176, 0.315 / 0.332;
// swing 60->63 280 / 278, 0.826 / 0.827; swing 150->153 165 / 162, 0.655 / 0.675.
// The less blurred image helps OpenCV a little under graffiti's strong viewpoint
// change; the margins hold that gap (0.91x, -1.7 points) and catch a real defect,
// which costs far more (an upright descriptor: half the correct matches).
void expect_not_worse_than_opencv(const OursAndOpenCv& r) {
  EXPECT_GE(r.ours.precision(), r.opencv.precision() - 0.03);
  EXPECT_GE(static_cast<double>(r.ours.correct), 0.85 * static_cast<double>(r.opencv.correct));
}

TEST(Descriptors, GraffitiWithGroundTruthHomographyAsGoodAsOpenCv) {
  const fs::path dir = datasets_dir() / "opencv_samples" / "homography";
  const cv::Mat graf1 = read_gray_image(dir / "graf1.png");
  const cv::Mat graf3 = read_gray_image(dir / "graf3.png");
  cv::FileStorage storage((dir / "H1to3p.xml").string(), cv::FileStorage::READ);
  cv::Mat H;
  storage.getFirstTopLevelNode() >> H;
  ASSERT_EQ(H.rows, 3);
  H.convertTo(H, CV_64F);
  const std::vector<cv::Point2f> query = to_points(detect_locally_maximal(graf1));
  const std::vector<cv::Point2f> train = to_points(detect_locally_maximal(graf3));
  std::vector<cv::Point2f> truth;
  cv::perspectiveTransform(query, truth, H);
  const OursAndOpenCv r = compare_with_opencv(graf1, query, graf3, train, truth);
  print("graf1 -> graf3", r);
  expect_not_worse_than_opencv(r);
  EXPECT_GT(r.ours.correct, 50);  // a 40 deg viewpoint change at a fixed scale: few, but some
}

TEST(Descriptors, SwingSampleFramesWithPosesAndStereoDepthAsGoodAsOpenCv) {
  const StereoSequence swing =
      kitti_layout_sequence("swing_sample", shared_datasets_dir() / "swing_sample", 64);
  ASSERT_TRUE(swing.T_world_left.has_value());
  StereoMatchParams matching;
  matching.reference = StereoSide::kLeft;
  // Frames 3 apart: a few degrees of swing, so that neither descriptor has it easy.
  for (const std::size_t first : {std::size_t{60}, std::size_t{150}}) {
    const std::size_t second = first + 3;
    const auto [left1, right1] = swing.load(first);
    const auto [left2, right2] = swing.load(second);
    const std::vector<Corner> corners1 = detect_locally_maximal(left1);
    const std::vector<StereoMatch> stereo = match_stereo(left1, right1, corners1, matching);
    const Eigen::Isometry3d T_2_1 =
        (*swing.T_world_left)[second].inverse() * (*swing.T_world_left)[first];
    std::vector<cv::Point2f> query;
    std::vector<cv::Point2f> truth;
    for (const StereoMatch& m : stereo) {
      if (!m.ok() || !(m.disparity > 0.0)) continue;
      const Eigen::Vector3d p2 =
          T_2_1 * triangulate_rectified(swing.rig, m.pixel.x(), m.pixel.y(), m.disparity);
      const Eigen::Vector3d uvd = project_rectified(swing.rig, p2);
      query.emplace_back(static_cast<float>(m.pixel.x()), static_cast<float>(m.pixel.y()));
      truth.emplace_back(static_cast<float>(uvd.x()), static_cast<float>(uvd.y()));
    }
    const std::vector<cv::Point2f> train = to_points(detect_locally_maximal(left2));
    const OursAndOpenCv r = compare_with_opencv(left1, query, left2, train, truth);
    print(("swing " + std::to_string(first) + " -> " + std::to_string(second)).c_str(), r);
    expect_not_worse_than_opencv(r);
    EXPECT_GT(r.ours.recall(), 0.3);
  }
}

}  // namespace
}  // namespace ekfslam::vision
