#include "ekfslam/pipelines/swing/feature_cluster.hpp"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>

#include "ekfslam/core/so3.hpp"
#include "ekfslam/vision/stereo_matching.hpp"

namespace ekfslam::pipelines::swing {

FeatureCluster make_feature_cluster(LandmarkId id, int frame, const FrameFeatures& features,
                                    const Eigen::Matrix3d& orientation,
                                    const FeatureClusterOptions& options) {
  FeatureCluster cluster;
  cluster.id = id;
  cluster.created_frame = frame;
  cluster.orientation = orientation;
  std::vector<int> candidates;
  std::vector<double> stds;
  for (std::size_t i = 0; i < features.size(); ++i) {
    if (!features.cluster_candidate[i]) continue;
    candidates.push_back(static_cast<int>(i));
    stds.push_back(std::sqrt(features.points[i].covariance.trace()));
  }
  if (static_cast<int>(candidates.size()) < options.min_features) return cluster;
  std::vector<double> sorted = stds;
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<long>(sorted.size() / 2),
                   sorted.end());
  const double limit = options.poor_position_factor * sorted[sorted.size() / 2];
  std::vector<int> rows;
  for (std::size_t k = 0; k < candidates.size(); ++k) {
    if (stds[k] > limit) {
      ++cluster.features_dropped;
      continue;
    }
    const int i = candidates[k];
    cluster.points.push_back(features.points[i].position);
    cluster.covariances.push_back(features.points[i].covariance);
    rows.push_back(i);
  }
  if (static_cast<int>(rows.size()) < options.min_features) {
    cluster.points.clear();
    cluster.covariances.clear();
    return cluster;
  }
  cluster.descriptors.create(static_cast<int>(rows.size()), features.descriptors.cols, CV_32F);
  for (std::size_t k = 0; k < rows.size(); ++k) {
    features.descriptors.row(rows[k]).copyTo(cluster.descriptors.row(static_cast<int>(k)));
  }
  cluster.attempts.assign(rows.size(), 0);
  cluster.failures.assign(rows.size(), 0);
  cluster.features_at_creation = static_cast<int>(rows.size());
  return cluster;
}

ClusterMatches match_feature_cluster(const FeatureCluster& cluster, const FrameFeatures& features,
                                     const Eigen::Matrix3d& predicted_rotation,
                                     const Eigen::Vector3d& predicted_translation,
                                     const vision::RectifiedStereo& rig,
                                     const FeatureClusterOptions& options) {
  ClusterMatches result;
  if (cluster.size() == 0 || features.size() == 0) return result;
  // Predicted pixels of the features in front of the camera and inside the image.
  std::vector<int> query_rows;
  std::vector<cv::Point2f> predicted;
  const double margin = 2.0;
  for (std::size_t k = 0; k < cluster.size(); ++k) {
    const Eigen::Vector3d p = predicted_rotation * cluster.points[k] + predicted_translation;
    if (p.z() < 0.1) continue;
    const double u = rig.f * p.x() / p.z() + rig.cx;
    const double v = rig.f * p.y() / p.z() + rig.cy;
    if (u < -margin || v < -margin || u > rig.width - 1 + margin || v > rig.height - 1 + margin) {
      continue;
    }
    query_rows.push_back(static_cast<int>(k));
    predicted.emplace_back(static_cast<float>(u), static_cast<float>(v));
  }
  result.predicted_in_image = static_cast<int>(query_rows.size());
  if (result.predicted_in_image < options.min_predicted_in_image) return result;
  cv::Mat query(static_cast<int>(query_rows.size()), cluster.descriptors.cols, CV_32F);
  for (std::size_t q = 0; q < query_rows.size(); ++q) {
    cluster.descriptors.row(query_rows[q]).copyTo(query.row(static_cast<int>(q)));
  }
  const std::vector<vision::DescriptorMatch> matches =
      vision::match_ratio_test_in_windows(query, predicted, features.descriptors, features.pixels,
                                          options.window_radius_px, options.ratio);
  // One frame feature may be claimed by two cluster features: keep the closer one.
  std::vector<int> best_for_train(features.size(), -1);
  for (std::size_t m = 0; m < matches.size(); ++m) {
    const int t = matches[m].train;
    if (best_for_train[t] < 0 || matches[m].angle < matches[best_for_train[t]].angle) {
      best_for_train[t] = static_cast<int>(m);
    }
  }
  for (std::size_t m = 0; m < matches.size(); ++m) {
    const int t = matches[m].train;
    if (best_for_train[t] != static_cast<int>(m)) continue;
    const int k = query_rows[matches[m].query];
    result.cluster_index.push_back(k);
    result.frame_index.push_back(t);
    ClusterPointMatch match;
    match.cluster_point = cluster.points[k];
    match.camera_point = features.points[t].position;
    // The residual carries the noise of both points: the stored one rotated into the camera.
    match.camera_covariance = features.points[t].covariance + predicted_rotation *
                                                                  cluster.covariances[k] *
                                                                  predicted_rotation.transpose();
    result.matches.push_back(match);
  }
  return result;
}

int manage_cluster_features(FeatureCluster& cluster, const ClusterMatches& matches,
                            const ClusterPose& pose, const FeatureClusterOptions& options) {
  if (!pose.valid) return 0;
  for (std::size_t m = 0; m < matches.cluster_index.size(); ++m) {
    const int k = matches.cluster_index[m];
    ++cluster.attempts[k];
    if (!pose.inlier[m]) ++cluster.failures[k];
  }
  std::vector<int> keep;
  for (std::size_t k = 0; k < cluster.size(); ++k) {
    const bool bad = cluster.attempts[k] >= options.min_attempts &&
                     cluster.failures[k] > options.max_failure_rate * cluster.attempts[k];
    if (!bad) keep.push_back(static_cast<int>(k));
  }
  const int dropped = static_cast<int>(cluster.size() - keep.size());
  if (dropped == 0) return 0;
  FeatureCluster kept = cluster;
  kept.points.clear();
  kept.covariances.clear();
  kept.attempts.clear();
  kept.failures.clear();
  kept.descriptors.create(static_cast<int>(keep.size()), cluster.descriptors.cols, CV_32F);
  for (std::size_t j = 0; j < keep.size(); ++j) {
    const int k = keep[j];
    kept.points.push_back(cluster.points[k]);
    kept.covariances.push_back(cluster.covariances[k]);
    kept.attempts.push_back(cluster.attempts[k]);
    kept.failures.push_back(cluster.failures[k]);
    cluster.descriptors.row(k).copyTo(kept.descriptors.row(static_cast<int>(j)));
  }
  kept.features_dropped += dropped;
  cluster = std::move(kept);
  return dropped;
}

int refine_cluster_structure(FeatureCluster& cluster, const ClusterMatches& matches,
                             const ClusterPose& pose, const FrameFeatures& features,
                             double min_view_change_rad) {
  if (!pose.valid || pose.inlier.size() != matches.cluster_index.size()) return 0;
  const Eigen::Matrix3d R = so3::exp(pose.rotation);
  const Eigen::Matrix3d last = so3::exp(cluster.last_refined_rotation);
  if (so3::log(R * last.transpose()).norm() < min_view_change_rad) return 0;
  cluster.last_refined_rotation = pose.rotation;
  ++cluster.refinements;
  const Eigen::Matrix3d translation_covariance = pose.covariance.topLeftCorner<3, 3>();
  const Eigen::Matrix3d rotation_covariance = pose.covariance.bottomRightCorner<3, 3>();
  int updated = 0;
  for (std::size_t m = 0; m < matches.cluster_index.size(); ++m) {
    if (!pose.inlier[m]) continue;
    const auto k = static_cast<std::size_t>(matches.cluster_index[m]);
    const auto t = static_cast<std::size_t>(matches.frame_index[m]);
    const Eigen::Vector3d camera_point = features.points[t].position;
    const Eigen::Vector3d observed = R.transpose() * (camera_point - pose.translation);
    const Eigen::Matrix3d lever = so3::hat(R * cluster.points[k]);
    const Eigen::Matrix3d observed_covariance =
        R.transpose() *
        (features.points[t].covariance + translation_covariance +
         lever * rotation_covariance * lever.transpose()) *
        R;
    const Eigen::LLT<Eigen::Matrix3d> stored_llt(cluster.covariances[k]);
    const Eigen::LLT<Eigen::Matrix3d> observed_llt(observed_covariance);
    if (stored_llt.info() != Eigen::Success || observed_llt.info() != Eigen::Success) continue;
    const Eigen::Matrix3d stored_information = stored_llt.solve(Eigen::Matrix3d::Identity());
    const Eigen::Matrix3d observed_information = observed_llt.solve(Eigen::Matrix3d::Identity());
    const Eigen::Matrix3d fused_covariance = (stored_information + observed_information).inverse();
    const Eigen::Vector3d fused = fused_covariance * (stored_information * cluster.points[k] +
                                                      observed_information * observed);
    if (!fused.allFinite() || !fused_covariance.allFinite()) continue;
    cluster.points[k] = fused;
    cluster.covariances[k] = 0.5 * (fused_covariance + fused_covariance.transpose());
    ++updated;
  }
  return updated;
}

}  // namespace ekfslam::pipelines::swing
