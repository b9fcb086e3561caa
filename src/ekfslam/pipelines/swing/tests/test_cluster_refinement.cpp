#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <numbers>
#include <random>
#include <vector>

#include "ekfslam/core/so3.hpp"
#include "ekfslam/pipelines/swing/cluster_pose.hpp"
#include "ekfslam/pipelines/swing/feature_cluster.hpp"
#include "ekfslam/vision/stereo_matching.hpp"

namespace ekfslam::pipelines::swing {
namespace {

constexpr double kDegree = std::numbers::pi / 180.0;

vision::RectifiedStereo swing_rig() {
  vision::RectifiedStereo rig;
  rig.f = 400.0;
  rig.cx = 255.5;
  rig.cy = 191.5;
  rig.baseline = 0.12;
  rig.width = 512;
  rig.height = 384;
  return rig;
}

// A noisy stereo point of a true camera-frame point: pixel 0.3 px, disparity 0.2 px.
vision::StereoPoint noisy_stereo(const vision::RectifiedStereo& rig, const Eigen::Vector3d& point,
                                 std::mt19937& rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  const vision::StereoNoise noise;
  const Eigen::Vector3d uvd = vision::project_rectified(rig, point);
  return vision::stereo_point(rig, uvd.x() + noise.pixel_sigma * normal(rng),
                              uvd.y() + noise.pixel_sigma * normal(rng),
                              uvd.z() + noise.disparity_sigma * normal(rng), noise);
}

double rms_error(const FeatureCluster& cluster, const std::vector<Eigen::Vector3d>& truth) {
  double sum = 0.0;
  for (std::size_t k = 0; k < truth.size(); ++k)
    sum += (cluster.points[k] - truth[k]).squaredNorm();
  return std::sqrt(sum / static_cast<double>(truth.size()));
}

// The swing geometry: a cluster of 300 points 3-5 m in front of its keyframe camera, seen
// again from cameras turned about an axis 4.5 m away, 4-20 deg from the keyframe. The
// keyframe's stereo depth error (~7 cm at 4 m) dominates the stored points; fusing the
// views triangulates it with the ~3 mm lateral precision seen from 4-20 deg.
TEST(ClusterRefinement, FusedViewsTriangulateTheKeyframeDepth) {
  const vision::RectifiedStereo rig = swing_rig();
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  std::vector<Eigen::Vector3d> truth;
  FeatureCluster cluster;
  FrameFeatures keyframe;
  while (truth.size() < 300) {
    const Eigen::Vector3d p(-1.5 + 3.0 * uniform(rng), -1.0 + 1.5 * uniform(rng),
                            3.0 + 2.0 * uniform(rng));
    truth.push_back(p);
    const vision::StereoPoint s = noisy_stereo(rig, p, rng);
    cluster.points.push_back(s.position);
    cluster.covariances.push_back(s.covariance);
  }
  cluster.attempts.assign(truth.size(), 0);
  cluster.failures.assign(truth.size(), 0);
  const double before = rms_error(cluster, truth);

  // Cameras on a circle about a vertical (camera -y) axis through (0, 0, 4.5).
  const Eigen::Vector3d centre(0.0, 0.0, 4.5);
  const Eigen::Vector3d axis(0.0, -1.0, 0.0);
  int fused_views = 0;
  for (const double angle_deg : {4.0, 4.5, 8.0, 12.0, 16.0, 20.0}) {
    const Eigen::Matrix3d swing = so3::exp(angle_deg * kDegree * axis);
    // Camera k in the keyframe frame: C = swing, o = centre + swing (0 - centre).
    const Eigen::Vector3d origin = centre - swing * centre;
    const Eigen::Matrix3d R = swing.transpose();  // cluster (keyframe) to camera
    const Eigen::Vector3d z = -swing.transpose() * origin;
    FrameFeatures frame;
    ClusterMatches matches;
    for (std::size_t k = 0; k < truth.size(); ++k) {
      frame.points.push_back(noisy_stereo(rig, R * truth[k] + z, rng));
      matches.cluster_index.push_back(static_cast<int>(k));
      matches.frame_index.push_back(static_cast<int>(k));
      ClusterPointMatch match;
      match.cluster_point = cluster.points[k];
      match.camera_point = frame.points.back().position;
      match.camera_covariance =
          frame.points.back().covariance + R * cluster.covariances[k] * R.transpose();
      matches.matches.push_back(match);
    }
    ClusterPoseOptions options;
    options.scale_by_residual = false;
    const ClusterPose pose = estimate_cluster_pose(matches.matches, options, z, so3::log(R));
    ASSERT_TRUE(pose.valid) << to_string(pose.failure);
    const int updated = refine_cluster_structure(cluster, matches, pose, frame, 2.0 * kDegree);
    if (angle_deg == 4.5) {
      EXPECT_EQ(updated, 0) << "a view 0.5 deg from the last fused one repeats its errors";
    } else {
      EXPECT_GT(updated, 250);
      ++fused_views;
    }
  }
  const double after = rms_error(cluster, truth);
  std::printf("cluster points rms error: keyframe %.1f mm, after %d views %.1f mm\n", 1e3 * before,
              fused_views, 1e3 * after);
  EXPECT_EQ(cluster.refinements, fused_views);
  // Keyframe: depth sigma Z^2 / (f B) 0.2 px = 4-10 cm. Views up to 20 deg away see it with
  // ~3 mm / sin(angle) (~1 cm): the fused points are several times better.
  EXPECT_GT(before, 0.04);
  EXPECT_LT(after, 0.35 * before);
  // The stored covariances follow: the mean depth-direction variance falls with the error.
  double trace = 0.0;
  for (const Eigen::Matrix3d& c : cluster.covariances) trace += c.trace();
  EXPECT_LT(std::sqrt(trace / static_cast<double>(truth.size())), 3.0 * after);
}

}  // namespace
}  // namespace ekfslam::pipelines::swing
