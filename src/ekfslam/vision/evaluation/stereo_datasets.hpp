#pragma once
// The shared real data sets behind `ekfslam stereo-eval` and the vision tests, each
// wrapped as what the stereo evaluation needs: Middlebury-style pairs with ground
// truth, and rectified stereo sequences with (where known) camera poses.

#include <filesystem>
#include <string>
#include <vector>

#include "ekfslam/io/euroc.hpp"
#include "ekfslam/vision/evaluation/stereo_evaluation.hpp"

namespace ekfslam::vision {

/// $EKFSLAM_DATASETS if set, else the build's EKFSLAM_DATASETS_DIR.
std::filesystem::path shared_datasets_dir();

struct GroundTruthPair {
  std::string name;
  std::filesystem::path left;
  std::filesystem::path right;
  std::filesystem::path ground_truth;
  double ground_truth_scale = 1.0;  ///< grey value = disparity · scale
  int max_disparity = 64;
};

/// Middlebury tsukuba (disp3 ×16), venus (disp2 ×8) and OpenCV's aloe (aloeGT ×1);
/// throws std::runtime_error naming the first missing file.
std::vector<GroundTruthPair> middlebury_pairs(const std::filesystem::path& datasets);

/// A KITTI-odometry-layout folder (swing_sample): rectified frames, poses.txt if
/// present (left camera in frame 0).
StereoSequence kitti_layout_sequence(const std::string& name, const std::filesystem::path& dir,
                                     int max_disparity);

/// Two folders of rectified PNGs paired by sorted file name (kitti_city_stereo:
/// left/, right/), with a rig given by the caller; no poses.
StereoSequence image_folder_sequence(const std::string& name, const std::filesystem::path& left,
                                     const std::filesystem::path& right, const RectifiedStereo& rig,
                                     int max_disparity);

/// Pose at time t: positions interpolated linearly, rotations by slerp between the
/// bracketing samples; clamps to the ends within 50 ms, throws std::runtime_error
/// (naming `name`) beyond.
Eigen::Isometry3d pose_at(const Trajectory& trajectory, double t, const std::string& name);

/// KITTI 2011_09_26 rectified values assumed for kitti_city_stereo (1242x375).
RectifiedStereo kitti_2011_09_26_rig();

/// EuRoC frames rectified with `rectifier` (built from the sequence's rig), poses of
/// the rectified left camera from the Vicon ground truth (interpolated at each frame,
/// T_world_body · T_body_cam0 · R_rect_left^T).
StereoSequence euroc_rectified_sequence(const std::string& name, const EurocStereoSequence& euroc,
                                        const StereoRectifier& rectifier, int max_disparity);

}  // namespace ekfslam::vision
