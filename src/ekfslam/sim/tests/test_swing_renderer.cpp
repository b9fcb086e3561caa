// The swing renderer: profiles within their rate and acceleration limits, determinism,
// ground truth consistent with the geometry it renders (poses = rotation about the axis
// by the swing angle; stereo-matched corners triangulate onto the ray-cast surface),
// moving shadows and the auto exposure.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "ekfslam/io/kitti_odometry.hpp"
#include "ekfslam/io/swing_truth.hpp"
#include "ekfslam/sim/swing_profile.hpp"
#include "ekfslam/sim/swing_renderer.hpp"
#include "ekfslam/sim/swing_sequence.hpp"
#include "ekfslam/vision/corners.hpp"
#include "ekfslam/vision/stereo_matching.hpp"
#include "ekfslam/testing/test_support.hpp"

namespace ekfslam::sim {
namespace {

namespace fs = std::filesystem;
using ekfslam::testing::TempDir;
constexpr double kPi = std::numbers::pi;

/// Quarter-size images (same field of view) and coarse textures: quick to render.
SwingRenderOptions small_options(std::uint64_t seed) {
  SwingRenderOptions o = SwingRenderOptions::from_seed(seed);
  o.rig = {200.0, 127.5, 95.5, 0.12, 256, 192};
  o.scene.texel_size_m = 0.008;
  o.scene.ground_texel_size_m = 0.016;
  return o;
}

// --------------------------------------------------------------------------- profiles

void expect_within_limits(const SwingProfile& p, const SwingProfileOptions& o) {
  const double dt = 1.0 / p.frames_per_second;
  const double max_rate = std::max(o.max_rate_deg_s, o.calibration_rate_deg_s);
  const double max_accel = std::max(o.max_accel_deg_s2, o.calibration_accel_deg_s2);
  for (std::size_t k = 1; k < p.angles_deg.size(); ++k) {
    const double rate = (p.angles_deg[k] - p.angles_deg[k - 1]) / dt;
    ASSERT_LE(std::abs(rate), max_rate + 1e-9) << "frame " << k;
    if (k >= 2) {
      // A second difference is the mean acceleration over two frame intervals.
      const double accel =
          (p.angles_deg[k] - 2.0 * p.angles_deg[k - 1] + p.angles_deg[k - 2]) / (dt * dt);
      ASSERT_LE(std::abs(accel), max_accel + 1e-6) << "frame " << k;
    }
  }
}

TEST(SwingProfile, CalibrationSwingAsInSwingSample) {
  const SwingProfileOptions o;
  const SwingProfile p = make_swing_profile(SwingProfileKind::kCalibration, o);
  ASSERT_GT(p.angles_deg.size(), 100u);
  EXPECT_EQ(p.angles_deg.front(), 0.0);
  EXPECT_NEAR(p.angles_deg.back(), 0.0, 1e-12);
  const auto [lo, hi] = std::minmax_element(p.angles_deg.begin(), p.angles_deg.end());
  EXPECT_NEAR(*hi, 25.0, 0.05);  // sampled at 20 frames/s: the peak may fall between frames
  EXPECT_NEAR(*lo, -25.0, 0.05);
  EXPECT_LT(hi - p.angles_deg.begin(), lo - p.angles_deg.begin());  // 0 -> +25 -> -25 -> 0
  // Rest at 0 at the start (initial_rest_s) before the swing.
  EXPECT_EQ(p.angles_deg[static_cast<std::size_t>(0.9 * o.frames_per_second)], 0.0);
  expect_within_limits(p, o);
}

TEST(SwingProfile, RevolutionsDigDumpAndFull) {
  SwingProfileOptions o;
  o.seed = 5;
  const SwingProfile rev = make_swing_profile(SwingProfileKind::kRevolutions, o);
  const auto [lo, hi] = std::minmax_element(rev.angles_deg.begin(), rev.angles_deg.end());
  EXPECT_NEAR(std::max(std::abs(*lo), std::abs(*hi)), 720.0, 1e-9);  // two revolutions one way
  EXPECT_NEAR(rev.angles_deg.back(), 0.0, 1e-9);                     // and two back
  expect_within_limits(rev, o);

  const SwingProfile dig = make_swing_profile(SwingProfileKind::kDigDump, o);
  int dumps = 0;
  for (const SwingMove& m : dig.moves) {
    if (m.peak_rate_deg_s > 0.0 && std::abs(m.to_deg) >= 90.0 - 1e-9 &&
        std::abs(m.to_deg) <= 120.0 + 1e-9) {
      ++dumps;
    }
  }
  EXPECT_EQ(dumps, o.dig_dump_cycles);
  expect_within_limits(dig, o);

  const SwingProfile full = make_swing_profile(SwingProfileKind::kFull, o);
  EXPECT_GE(full.angles_deg.size(), 1500u);
  expect_within_limits(full, o);
  // Seeded: same seed same programme, another seed another one.
  EXPECT_EQ(make_swing_profile(SwingProfileKind::kFull, o).angles_deg, full.angles_deg);
  o.seed = 6;
  EXPECT_NE(make_swing_profile(SwingProfileKind::kFull, o).angles_deg, full.angles_deg);
  o.max_frames = 77;
  EXPECT_EQ(make_swing_profile(SwingProfileKind::kFull, o).angles_deg.size(), 77u);
}

TEST(SwingProfile, ParsesNames) {
  EXPECT_EQ(parse_swing_profile_kind("dig-dump"), SwingProfileKind::kDigDump);
  EXPECT_EQ(to_string(parse_swing_profile_kind("revolutions")), "revolutions");
  EXPECT_THROW(parse_swing_profile_kind("spin"), std::invalid_argument);
}

// --------------------------------------------------------------------------- rendering

TEST(SwingRenderer, DeterministicFromTheSeed) {
  SwingRenderer a(small_options(3)), b(small_options(3)), c(small_options(4));
  const SwingStereoFrame fa = a.render(10.0, 0), fb = b.render(10.0, 0), fc = c.render(10.0, 0);
  EXPECT_EQ(cv::norm(fa.left, fb.left, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(fa.right, fb.right, cv::NORM_INF), 0.0);
  // Another seed: other mount, sun and textures, so most pixels differ.
  EXPECT_GT(cv::countNonZero(fa.left != fc.left), static_cast<int>(fa.left.total() / 2));
  // The noise changes from frame to frame, the scene does not.
  const SwingStereoFrame fa2 = a.render(10.0, 1);
  cv::Mat diff;
  cv::absdiff(fa.left, fa2.left, diff);
  EXPECT_GT(cv::countNonZero(diff), 0);
  EXPECT_LT(cv::mean(diff)[0], 6.0);  // noise only: a few grey levels
}

TEST(SwingRenderer, GroundTruthFilesDescribeTheRenderedMotion) {
  const TempDir dir;
  SwingSequenceOptions options;
  options.render = small_options(7);
  options.angles_deg = {0.0, 7.0, 20.0, -15.0, 90.0, 200.0};
  const SwingSequenceSummary summary = write_swing_sequence(dir.path(), options);
  ASSERT_EQ(summary.frames, 6);

  const KittiOdometrySequence sequence = read_kitti_odometry(dir.path());
  ASSERT_EQ(sequence.frames.size(), 6u);
  ASSERT_TRUE(sequence.poses.has_value());
  EXPECT_DOUBLE_EQ(sequence.rig.f, 200.0);
  EXPECT_DOUBLE_EQ(sequence.rig.baseline, 0.12);
  EXPECT_EQ(sequence.rig.width, 256);
  const auto truth = io::read_swing_truth(dir.path() / "swing.txt");
  const io::SwingAxis axis = io::read_swing_axis(dir.path() / "axis.txt");
  ASSERT_EQ(truth.size(), 6u);
  EXPECT_NEAR(truth[1].time_s, 0.05, 1e-9);

  // Convention of the interfaces: the axis points from the carbody to the house, i.e.
  // "up", which is roughly camera -y for a camera looking down.
  EXPECT_LT(axis.direction.y(), -0.3);
  // The frame-0 camera (the origin) is mount.radius_m from the axis.
  const Eigen::Vector3d o_r = axis.point;
  const Eigen::Vector3d a = axis.direction;
  const Eigen::Vector3d off = -o_r;
  EXPECT_NEAR((off - a.dot(off) * a).norm(), options.render.mount.radius_m, 1e-9);
  for (std::size_t i = 0; i < truth.size(); ++i) {
    EXPECT_DOUBLE_EQ(truth[i].swing_deg, options.angles_deg[i]);
    const Eigen::Matrix3d r =
        Eigen::AngleAxisd(truth[i].swing_deg * kPi / 180.0, a).toRotationMatrix();
    const Eigen::Isometry3d& pose = (*sequence.poses)[i].pose;
    EXPECT_LT((pose.linear() - r).cwiseAbs().maxCoeff(), 1e-12) << "frame " << i;
    // o_i = o_r + R (o_0 - o_r), o_0 = 0.
    EXPECT_LT((pose.translation() - (o_r - r * o_r)).norm(), 1e-12) << "frame " << i;
  }
  std::ifstream json_file(dir.path() / "render.json");
  const nlohmann::json j = nlohmann::json::parse(json_file);
  EXPECT_EQ(j["seed"].get<std::uint64_t>(), 7u);
  EXPECT_DOUBLE_EQ(j["mount"]["radius_m"].get<double>(), options.render.mount.radius_m);
  EXPECT_DOUBLE_EQ(j["sun"]["elevation_deg"].get<double>(),
                   options.render.lighting.sun_elevation_deg);
}

TEST(SwingRenderer, StereoCornersTriangulateOntoTheSurface) {
  // Full size, the paper's camera; depth maps are the renderer's own ray casts.
  SwingRenderOptions options = SwingRenderOptions::from_seed(11);
  SwingRenderer renderer(options);
  SwingFrameRequest request;
  request.depth = true;
  const SwingStereoFrame frame = renderer.render(12.0, 0, request);
  const std::vector<vision::Corner> corners = vision::detect_locally_maximal(frame.right, 4);
  ASSERT_GT(corners.size(), 300u);
  const std::vector<vision::StereoMatch> matches =
      vision::match_stereo(frame.left, frame.right, corners);
  const vision::RectifiedStereo& rig = options.rig;
  std::vector<double> disparity_errors;
  int within_3_sigma = 0, checked = 0;
  for (const vision::StereoMatch& m : matches) {
    if (!m.ok()) continue;
    const int x = static_cast<int>(m.pixel.x()), y = static_cast<int>(m.pixel.y());
    // Skip corners on depth discontinuities (the 5x5 patch sees two surfaces, and the
    // centre ray's depth is not the matched one): depth within 3 % over the patch.
    float lo = 1e9F, hi = 0.0F;
    for (int dy = -2; dy <= 2; ++dy) {
      for (int dx = -2; dx <= 2; ++dx) {
        const float z = frame.right_depth.at<float>(y + dy, x + dx);
        lo = std::min(lo, z);
        hi = std::max(hi, z);
      }
    }
    if (lo <= 0.0F || hi > 1.03F * lo) continue;
    const double z_true = static_cast<double>(frame.right_depth.at<float>(y, x));
    const double d_true = rig.f * rig.baseline / z_true;
    disparity_errors.push_back(std::abs(m.disparity - d_true));
    const vision::StereoPoint p = vision::stereo_point(rig, m.pixel.x(), m.pixel.y(), m.disparity);
    ++checked;
    // 3 sigma of the depth from the paper's +/-0.2 px disparity accuracy.
    if (std::abs(p.position.z() - z_true) <= 3.0 * std::sqrt(p.covariance(2, 2))) ++within_3_sigma;
  }
  ASSERT_GT(checked, 200);
  std::sort(disparity_errors.begin(), disparity_errors.end());
  const double median = disparity_errors[disparity_errors.size() / 2];
  RecordProperty("median_disparity_error_px", std::to_string(median));
  RecordProperty("matched_on_smooth_surfaces", checked);
  EXPECT_LT(median, 0.2);  // the paper's disparity accuracy
  EXPECT_GT(within_3_sigma, 0.85 * checked);
}

TEST(SwingRenderer, HouseShadowsMoveWithTheSwing) {
  SwingRenderOptions options = small_options(5);
  options.lighting.sun_elevation_deg = 45.0;
  // Sun behind the camera (it hangs at house azimuth mount.azimuth_deg), so the shadows
  // of the walkway above it and of the house edge fall into the view.
  options.lighting.sun_azimuth_deg = options.mount.azimuth_deg;
  SwingRenderer renderer(options);
  SwingFrameRequest request;
  request.sun_visibility = true;
  const SwingStereoFrame a = renderer.render(0.0, 0, request);
  const SwingStereoFrame b = renderer.render(30.0, 1, request);
  const cv::Mat shadow_a = a.left_sun < 0.5F, shadow_b = b.left_sun < 0.5F;
  const double total = static_cast<double>(a.left.total());
  const double fraction_a = cv::countNonZero(shadow_a) / total;
  EXPECT_GT(fraction_a, 0.05);
  EXPECT_LT(fraction_a, 0.95);
  EXPECT_GT(cv::countNonZero(shadow_a != shadow_b) / total, 0.05);
  // Soft grating shadows: partial visibilities exist.
  EXPECT_GT(cv::countNonZero((a.left_sun > 0.1F) & (a.left_sun < 0.9F)) / total, 0.01);
}

TEST(AutoExposure, FollowsBrightnessWithALag) {
  SwingExposureOptions options;
  options.target_mean_grey = 100.0;
  options.adaptation = 0.3;
  AutoExposure exposure(options);
  double radiance = 0.5;
  auto linear = [&radiance](double gain) { return gain * radiance; };  // no saturation
  EXPECT_NEAR(exposure.gain_for_frame(linear), 200.0, 1e-6);           // converged start
  EXPECT_NEAR(exposure.gain_for_frame(linear), 200.0, 1e-6);
  // Swinging into sunlight: 4x brighter. The next frame still has the old gain
  // (overexposed), then the gain falls monotonically to the new one.
  radiance = 2.0;
  EXPECT_NEAR(exposure.gain_for_frame(linear), 200.0, 1e-6);
  double previous = 200.0;
  for (int k = 0; k < 20; ++k) {
    const double g = exposure.gain_for_frame(linear);
    EXPECT_LT(g, previous);
    EXPECT_GT(g, 50.0 - 1e-6);
    previous = g;
  }
  EXPECT_NEAR(previous, 50.0, 0.5);
  // Saturation: metering the clipped image asks for a higher gain than the raw mean.
  AutoExposure clipped(options);
  auto saturating = [](double gain) {
    return 0.5 * std::min(255.0, gain * 1.0) + 0.5 * gain * 0.1;
  };
  const double g = clipped.gain_for_frame(saturating);
  EXPECT_NEAR(saturating(g), 100.0, 1e-3);
}

TEST(SwingRenderer, AutoExposureKeepsTheMeanGreyInABand) {
  SwingRenderOptions options = small_options(9);
  SwingRenderer renderer(options);
  const double target = options.exposure.target_mean_grey;
  double lowest_gain = 1e9, highest_gain = 0.0;
  int frame = 0;
  for (int k = 0; k < 6; ++k) {
    // Jump 60 deg (far faster than a swing) and let the exposure settle for 5 frames:
    // the lag leaves 0.7^5 = 17 % of the log error, saturation the rest.
    SwingStereoFrame f;
    for (int settle = 0; settle < 6; ++settle) f = renderer.render(60.0 * k, frame++);
    EXPECT_GT(f.mean_grey, target - 20.0) << "at " << 60 * k << " deg";
    EXPECT_LT(f.mean_grey, target + 20.0) << "at " << 60 * k << " deg";
    EXPECT_LT(f.saturated_fraction, 0.25) << "at " << 60 * k << " deg";
    lowest_gain = std::min(lowest_gain, f.gain);
    highest_gain = std::max(highest_gain, f.gain);
  }
  EXPECT_GT(highest_gain / lowest_gain, 1.1);  // the gain did follow the scene
}

}  // namespace
}  // namespace ekfslam::sim
