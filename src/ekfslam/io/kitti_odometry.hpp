#pragma once
// KITTI odometry layout (also used by swing_sample):
//   <dir>/calib.txt   "P0: 12 numbers" and "P1: 12 numbers" (3x4, row-major), other
//                     lines (P2, P3, Tr, ...) ignored; P1[0][3] = -f·B
//   <dir>/image_0/NNNNNN.png, <dir>/image_1/NNNNNN.png   left and right, rectified
//   <dir>/times.txt   one time (s) per frame
//   <dir>/poses.txt   optional: left-camera pose of each frame in frame 0 (3x4)
// Errors: std::runtime_error "<file>:<line>: <what>".

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "ekfslam/io/trajectory_io.hpp"
#include "ekfslam/vision/stereo_rig.hpp"

namespace ekfslam {

struct KittiStereoFrame {
  double time = 0.0;
  std::filesystem::path left_image;
  std::filesystem::path right_image;
};

struct KittiOdometrySequence {
  std::filesystem::path directory;
  vision::RectifiedStereo rig;  ///< from P0, P1; width/height from the first image
  std::vector<KittiStereoFrame> frames;
  std::optional<Trajectory> poses;  ///< left camera in frame 0, times from times.txt
};

/// Reads calib.txt: P0 and P1 must share f, cx, cy (fx = fy), P0 must have no
/// translation and P1 only -f·B in its first row. width/height are left 0.
vision::RectifiedStereo read_kitti_calibration(const std::filesystem::path& calib_file);

/// Reads the whole layout; every frame of times.txt must have both images, and
/// poses.txt, when present, one pose per frame.
KittiOdometrySequence read_kitti_odometry(const std::filesystem::path& directory);

}  // namespace ekfslam
