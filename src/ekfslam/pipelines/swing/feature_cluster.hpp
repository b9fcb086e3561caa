#pragma once
// Feature Cluster landmarks of the swing-angle sensor (paper III-E, III-F-1, III-H).
//
// A cluster is the set of cluster-candidate features of one keyframe, stored in the
// coordinates of the camera that saw them (^lP = ^cP at creation), with their SIFT
// descriptors. Its origin (the keyframe camera position) is a 3-vector landmark in the
// EKF; its orientation C_l (camera-to-world rotation of the keyframe) is stored, not
// filtered, as in the paper.
//
// Active matching: each feature's pixel is predicted from the predicted relative pose
// ^cP = R ^lP + z (R = C_c^T C_l, z = C_c^T (o_l - o_c)) and matched by descriptor angle
// against the frame's features within a window around it, with the ratio test.
//
// Feature management (III-H): every feature that reaches geometric verification counts
// one attempt, a failure when the pose fit marks it an outlier. After min_attempts, a
// feature failing more than max_failure_rate of the time is dropped; at creation a
// feature whose 3D position is poor compared to the others (position std above
// poor_position_factor times the cluster's median) is not stored.

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <vector>

#include "ekfslam/core/ekf_slam.hpp"
#include "ekfslam/pipelines/swing/cluster_pose.hpp"
#include "ekfslam/pipelines/swing/swing_front_end.hpp"
#include "ekfslam/vision/descriptors.hpp"
#include "ekfslam/vision/stereo_rig.hpp"

namespace ekfslam::pipelines::swing {

struct FeatureClusterOptions {
  int min_features = 30;              ///< no cluster from fewer candidates
  double poor_position_factor = 3.0;  ///< drop at creation: std > factor * median std
  int min_attempts = 4;               ///< verifications before a feature can be dropped
  double max_failure_rate = 0.5;      ///< paper: > 50 % failed verifications
  double window_radius_px = 16.0;     ///< active-matching search window
  vision::RatioTestOptions ratio{0.8, 0.6, false};
  /// Visible when at least this many features project inside the image, in front.
  int min_predicted_in_image = 16;
};

struct FeatureCluster {
  LandmarkId id = 0;
  int created_frame = 0;
  Eigen::Matrix3d orientation = Eigen::Matrix3d::Identity();  ///< C_l, camera-to-world
  std::vector<Eigen::Vector3d> points;                        ///< ^lP
  std::vector<Eigen::Matrix3d> covariances;                   ///< of ^lP at creation
  cv::Mat descriptors;                                        ///< one row per feature
  std::vector<int> attempts, failures;
  int features_at_creation = 0;
  int features_dropped = 0;
  /// Relative rotation (cluster to camera, rotation vector) of the last view fused into
  /// the points by refine_cluster_structure; the keyframe's is zero.
  Eigen::Vector3d last_refined_rotation = Eigen::Vector3d::Zero();
  int refinements = 0;
  std::size_t size() const { return points.size(); }
};

/// The cluster from a frame's cluster candidates; size() == 0 when too few.
FeatureCluster make_feature_cluster(LandmarkId id, int frame, const FrameFeatures& features,
                                    const Eigen::Matrix3d& orientation,
                                    const FeatureClusterOptions& options);

/// Matches of one cluster in one frame.
struct ClusterMatches {
  int predicted_in_image = 0;
  std::vector<int> cluster_index;  ///< feature of the cluster
  std::vector<int> frame_index;    ///< feature of the frame
  std::vector<ClusterPointMatch> matches;
};

/// Active matching of `cluster` against `features`, predicted relative pose
/// (rotation R: cluster to camera, z: cluster origin in the camera). Returns no matches
/// when fewer than min_predicted_in_image features are predicted inside the image.
ClusterMatches match_feature_cluster(const FeatureCluster& cluster, const FrameFeatures& features,
                                     const Eigen::Matrix3d& predicted_rotation,
                                     const Eigen::Vector3d& predicted_translation,
                                     const vision::RectifiedStereo& rig,
                                     const FeatureClusterOptions& options);

/// Counts the verification outcome of each match (pose valid only) and drops features
/// that fail too often. Returns how many were dropped.
int manage_cluster_features(FeatureCluster& cluster, const ClusterMatches& matches,
                            const ClusterPose& pose, const FeatureClusterOptions& options);

/// Structure refinement (beyond the paper, which keeps the keyframe's stereo points): the
/// inliers of a valid pose, mapped into the cluster frame, ^lP_obs = R^T (^cP - z) with
/// covariance R^T (Sigma_c + Sigma_z + [R ^lP]x Sigma_r [R ^lP]x^T) R, are fused into the
/// stored points by their information. One keyframe's stereo depth is poor (4-8 cm at 4 m
/// against ~2 mm across the ray); views from directions min_view_change_rad or more apart
/// (from the last fused view) triangulate it away, and a cluster pose from the refined points
/// is correspondingly better. Views closer than that repeat the same stereo errors (the same
/// image at rest) and are not fused. Returns the number of points updated.
int refine_cluster_structure(FeatureCluster& cluster, const ClusterMatches& matches,
                             const ClusterPose& pose, const FrameFeatures& features,
                             double min_view_change_rad);

}  // namespace ekfslam::pipelines::swing
