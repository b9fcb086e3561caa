// Scanline NCC stereo: parabola peak, sub-pixel disparity on a synthetic shifted
// texture, eq. (5) and its Jacobian and covariance, cross-validation, and sparse
// accuracy on Middlebury tsukuba against OpenCV's StereoSGBM at the same pixels.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <random>

#include "ekfslam/core/numerical_jacobian.hpp"
#include "ekfslam/vision/evaluation/stereo_datasets.hpp"
#include "ekfslam/vision/evaluation/stereo_evaluation.hpp"
#include "ekfslam/vision/stereo_matching.hpp"

namespace ekfslam::vision {
namespace {

TEST(StereoMatching, ParabolaPeakIsExactOnAParabola) {
  for (const double peak : {-0.45, -0.2, 0.0, 0.13, 0.37}) {
    const auto s = [&](double x) { return 0.9 - 0.3 * (x - peak) * (x - peak); };
    EXPECT_NEAR(parabola_peak_offset(s(-1), s(0), s(1)), peak, 1e-12);
  }
  EXPECT_EQ(parabola_peak_offset(0.5, 0.5, 0.5), 0.0);  // flat: no peak
}

// A random texture seen by a camera whose pixels average the light over their area:
// white noise on a grid 8x finer than the image, blurred (sigma = 1 image pixel),
// then area-averaged into image pixels starting `shift` pixels to the right. Shifts
// in multiples of 1/8 px are rendered exactly (no interpolation bias).
cv::Mat render_texture(int width, int height, double shift, unsigned seed) {
  constexpr int kFine = 8;
  cv::RNG rng(seed);
  cv::Mat fine((height + 2) * kFine, (width + 24) * kFine, CV_32F);
  rng.fill(fine, cv::RNG::UNIFORM, 0.0, 1.0);
  cv::GaussianBlur(fine, fine, {0, 0}, kFine);
  const int offset = static_cast<int>(std::lround(shift * kFine));
  cv::Mat image;
  cv::resize(fine(cv::Rect(offset, 0, width * kFine, height * kFine)), image, {width, height}, 0, 0,
             cv::INTER_AREA);
  // Grey levels with a standard deviation of 30 around 128, from the statistics of the
  // fine texture (the same for every shift).
  cv::Scalar mean, stddev;
  cv::meanStdDev(fine, mean, stddev);
  const double gain = 30.0 / stddev[0];
  cv::Mat out;
  image.convertTo(out, CV_8U, gain, 128.0 - gain * mean[0]);
  return out;
}

TEST(StereoMatching, SubPixelDisparityOnAShiftedTexture) {
  // right(x) = left(x + d): the left image sampled d pixels further right, so a point
  // at u_left appears at u_right = u_left - d.
  double sum_sq = 0.0;
  std::size_t within_02 = 0;
  std::size_t matched = 0;
  std::size_t tried = 0;
  double worst_bias = 0.0;
  for (const double d : {7.0, 7.125, 7.25, 7.375, 7.5, 7.625, 7.75, 7.875}) {
    const cv::Mat left = render_texture(200, 60, 0.0, 11);
    const cv::Mat right = render_texture(200, 60, d, 11);
    std::vector<Corner> corners;
    for (int y = 10; y < 50; y += 6) {
      for (int x = 30; x < 170; x += 6) {
        corners.push_back({static_cast<float>(x), static_cast<float>(y), 1.0F});
      }
    }
    StereoMatchParams params;
    params.reference = StereoSide::kLeft;
    params.max_disparity = 20;
    double sum = 0.0;
    std::size_t count = 0;
    for (const StereoMatch& m : match_stereo(left, right, corners, params)) {
      ++tried;
      if (!m.ok()) continue;
      ++matched;
      ++count;
      const double error = m.disparity - d;
      sum += error;
      sum_sq += error * error;
      if (std::abs(error) <= 0.2) ++within_02;
    }
    worst_bias = std::max(worst_bias, std::abs(sum / static_cast<double>(count)));
  }
  const double rms = std::sqrt(sum_sq / static_cast<double>(matched));
  // The parabola through NCC scores at integer disparities is biased towards the
  // integer ("pixel locking"), and each 5x5 patch of a random texture adds its own
  // error. Measured on this texture (sharp: blur sigma 1 px): bias per shift within
  // 0.04 px, RMS 0.10 px, 95 % within 0.2 px (the paper's assumed accuracy); ~89 %
  // of the points pass min_score 0.9 (half-pixel shifts lower the best integer score).
  EXPECT_GT(static_cast<double>(matched), 0.8 * static_cast<double>(tried));
  EXPECT_LT(worst_bias, 0.06);
  EXPECT_LT(rms, 0.12);
  EXPECT_GT(static_cast<double>(within_02), 0.9 * static_cast<double>(matched));
}

TEST(StereoMatching, ReferenceSideGivesTheSameDisparity) {
  const cv::Mat left = render_texture(200, 60, 0.0, 5);
  const cv::Mat right = render_texture(200, 60, 9.375, 5);
  StereoMatchParams from_left;
  from_left.reference = StereoSide::kLeft;
  StereoMatchParams from_right;  // the paper's choice
  const std::vector<StereoMatch> a = match_stereo(left, right, {{100.0F, 30.0F, 1.0F}}, from_left);
  const std::vector<StereoMatch> b =
      match_stereo(left, right, {{static_cast<float>(100 - 9), 30.0F, 1.0F}}, from_right);
  ASSERT_TRUE(a[0].ok());
  ASSERT_TRUE(b[0].ok());
  EXPECT_NEAR(a[0].disparity, 9.375, 0.2);
  EXPECT_NEAR(b[0].disparity, 9.375, 0.2);
}

TEST(StereoMatching, CrossCheckRejectsAnOccludedPatch) {
  // The corner's patch has no counterpart in the other image (replaced by a patch
  // copied from elsewhere): the forward best match exists but searching back from it
  // lands elsewhere, or the score is low.
  cv::Mat left = render_texture(200, 60, 0.0, 21);
  cv::Mat right = render_texture(200, 60, 8.0, 21);
  left(cv::Rect(96, 26, 9, 9)).setTo(cv::Scalar(0));
  left(cv::Rect(98, 28, 2, 5)).setTo(cv::Scalar(255));
  StereoMatchParams params;
  params.reference = StereoSide::kLeft;
  const std::vector<StereoMatch> matches =
      match_stereo(left, right, {{100.0F, 30.0F, 1.0F}}, params);
  EXPECT_FALSE(matches[0].ok());
}

TEST(StereoTriangulation, EquationFiveJacobianAndCovariance) {
  RectifiedStereo rig;  // swing_sample's rig
  rig.f = 400.0;
  rig.cx = 255.5;
  rig.cy = 191.5;
  rig.baseline = 0.12;
  rig.width = 512;
  rig.height = 384;
  for (const Eigen::Vector3d& uvd :
       {Eigen::Vector3d(100.0, 50.0, 16.0), Eigen::Vector3d(400.0, 300.0, 24.5),
        Eigen::Vector3d(255.5, 191.5, 3.0)}) {
    Eigen::Matrix3d J;
    const Eigen::Vector3d p = triangulate_rectified(rig, uvd.x(), uvd.y(), uvd.z(), &J);
    const Eigen::MatrixXd numerical = numerical_jacobian(
        [&](const Eigen::VectorXd& x) -> Eigen::VectorXd {
          return triangulate_rectified(rig, x(0), x(1), x(2));
        },
        uvd);
    EXPECT_LT(jacobian_error(J, numerical), 1e-7);
    EXPECT_LT((project_rectified(rig, p) - uvd).norm(), 1e-9);
  }
  // The paper's figure: at 3 m with +/-0.2 px disparity accuracy the depth is good
  // to +/-4 cm (sigma_z = z^2 / (f B) sigma_d = 9 / 48 * 0.2 = 0.0375 m).
  const double d = rig.f * rig.baseline / 3.0;
  const StereoPoint point = stereo_point(rig, rig.cx, rig.cy, d, {0.3, 0.2});
  EXPECT_NEAR(point.position.z(), 3.0, 1e-12);
  EXPECT_NEAR(std::sqrt(point.covariance(2, 2)), 0.0375, 1e-9);
  EXPECT_NEAR(std::sqrt(point.covariance(0, 0)), 3.0 / 400.0 * 0.3, 1e-9);  // at the centre
  EXPECT_THROW(triangulate_rectified(rig, 1.0, 1.0, 0.0), std::invalid_argument);
  // Monte-Carlo check of the first-order covariance at a moderate disparity.
  std::mt19937 rng(3);
  std::normal_distribution<double> pixel(0.0, 0.3), disparity(0.0, 0.2);
  Eigen::Matrix3d sample = Eigen::Matrix3d::Zero();
  const StereoPoint p = stereo_point(rig, 400.0, 300.0, 24.0, {0.3, 0.2});
  const int n = 20000;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d e =
        triangulate_rectified(rig, 400.0 + pixel(rng), 300.0 + pixel(rng), 24.0 + disparity(rng)) -
        p.position;
    sample += e * e.transpose();
  }
  sample /= n;
  // 2 % sampling error on variances at n = 20000 (sqrt(2/n) = 1 %), plus a 2nd-order
  // term (sigma_d/d)^2 ~ 7e-5: 5 % is decisive.
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(sample(i, i) / p.covariance(i, i), 1.0, 0.05);
}

TEST(SparseStereo, MiddleburyAtLocallyMaximalCornersBeatsSgbm) {
  // Measured with the default matcher (depth-edge test on; docs/stereo_front_end.md):
  // tsukuba 95.5 % within 1 px (339 of 355 cross-validated), SGBM 92.4 % at the same
  // pixels; venus 98.6 % (622 of 631), SGBM 94.3 %. Bounds: the 95 % target
  // (tsukuba is 2 matches above it; without the depth-edge test it is 92.9 %),
  // venus its figure less 1.5 points (~10 matches), match counts less ~10 %, and
  // better than SGBM at the same pixels. Aloe (97.4 %) is left to `stereo-eval`: its
  // 1282x1110 SGBM run is too slow for the ASan pass.
  struct Expected {
    const char* name;
    double min_share;
    std::size_t min_matches;
  };
  const std::vector<Expected> expected{{"tsukuba", 0.95, 320}, {"venus", 0.97, 570}};
  const std::vector<GroundTruthPair> pairs = middlebury_pairs(shared_datasets_dir());
  for (const Expected& e : expected) {
    const auto pair = std::find_if(pairs.begin(), pairs.end(),
                                   [&](const GroundTruthPair& p) { return p.name == e.name; });
    ASSERT_NE(pair, pairs.end()) << e.name;
    const SparseStereoReport report = evaluate_sparse_stereo(
        pair->name, read_gray_image(pair->left), read_gray_image(pair->right),
        read_disparity_ground_truth(pair->ground_truth, pair->ground_truth_scale),
        pair->max_disparity);
    EXPECT_GT(report.cross_validated, e.min_matches) << e.name;
    EXPECT_GE(report.ours.share_within_1px, e.min_share) << e.name;
    EXPECT_GT(report.ours.share_within_1px, report.sgbm_at_ours.share_within_1px) << e.name;
  }
}

TEST(SparseStereo, DepthEdgeTestRaisesTsukubaAccuracy) {
  // The same pair without the depth-edge test: 92.9 % (364 of 392). The test must
  // remove mostly wrong matches: the share rises, and fewer than 15 % are dropped.
  const std::vector<GroundTruthPair> pairs = middlebury_pairs(shared_datasets_dir());
  const GroundTruthPair& tsukuba = pairs.front();
  ASSERT_EQ(tsukuba.name, "tsukuba");
  const cv::Mat left = read_gray_image(tsukuba.left);
  const cv::Mat right = read_gray_image(tsukuba.right);
  const cv::Mat truth =
      read_disparity_ground_truth(tsukuba.ground_truth, tsukuba.ground_truth_scale);
  SparseStereoOptions without;
  without.matching.edge_window_shift = 0;
  const SparseStereoReport plain =
      evaluate_sparse_stereo(tsukuba.name, left, right, truth, tsukuba.max_disparity, without);
  const SparseStereoReport with =
      evaluate_sparse_stereo(tsukuba.name, left, right, truth, tsukuba.max_disparity);
  EXPECT_LT(plain.ours.share_within_1px, 0.94);
  EXPECT_GT(with.ours.share_within_1px, plain.ours.share_within_1px + 0.015);
  EXPECT_GT(static_cast<double>(with.cross_validated),
            0.85 * static_cast<double>(plain.cross_validated));
}

}  // namespace
}  // namespace ekfslam::vision
