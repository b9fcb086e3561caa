#pragma once
// OpenCV FileStorage calibration files (YAML or XML), as written by OpenCV's
// calibration samples:
//   single camera: camera_matrix, distortion_coefficients, image_width, image_height
//   stereo:        M1, D1, M2, D2 (intrinsics) and optionally R, T (extrinsics:
//                  p_right = R p_left + T), image size from `image_size` or given.
// Errors: std::runtime_error "<file>:<line>: <what>" for parse errors (OpenCV's line),
// "<file>: key '<key>': <what>" for missing or malformed entries.

#include <Eigen/Core>
#include <filesystem>
#include <optional>

#include "ekfslam/vision/pinhole_camera.hpp"
#include "ekfslam/vision/stereo_rig.hpp"

namespace ekfslam {

/// A 3x3 K and 4, 5, 8, 12 or 14 distortion coefficients (beyond k3 must be zero).
/// Image size from image_width / image_height, else `width`/`height` arguments.
vision::PinholeCamera read_opencv_camera(const std::filesystem::path& file, int width = 0,
                                         int height = 0);

struct OpenCvStereoCalibration {
  vision::PinholeCamera left;                   ///< M1, D1
  vision::PinholeCamera right;                  ///< M2, D2
  std::optional<Eigen::Matrix3d> R_right_left;  ///< R, if present
  std::optional<Eigen::Vector3d> t_right_left;  ///< T, if present

  /// The rig; throws std::runtime_error if R or T is missing.
  vision::StereoRig rig() const;
};

/// Reads M1, D1, M2, D2 and, when present, R and T, from one file or from an
/// intrinsics file plus an extrinsics file (OpenCV's stereo_calib writes both).
OpenCvStereoCalibration read_opencv_stereo_calibration(
    const std::filesystem::path& intrinsics_file, int width, int height,
    const std::optional<std::filesystem::path>& extrinsics_file = std::nullopt);

}  // namespace ekfslam
