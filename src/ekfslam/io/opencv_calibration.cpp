#include "ekfslam/io/opencv_calibration.hpp"

#include <fmt/format.h>

#include <Eigen/LU>
#include <opencv2/core/persistence.hpp>
#include <stdexcept>
#include <string>

#include "ekfslam/io/opencv_storage.hpp"

namespace ekfslam {
namespace fs = std::filesystem;

vision::StereoRig OpenCvStereoCalibration::rig() const {
  if (!R_right_left || !t_right_left) {
    throw std::runtime_error(
        "OpenCV stereo calibration: no extrinsics (R, T); give the extrinsics file too");
  }
  vision::StereoRig out;
  out.left = left;
  out.right = right;
  out.R_right_left = *R_right_left;
  out.t_right_left = *t_right_left;
  out.validate();
  return out;
}

vision::PinholeCamera read_opencv_camera(const fs::path& file, int width, int height) {
  const cv::FileStorage storage = open_opencv_storage(file);
  const fs::path& f = file;
  if (width <= 0 || height <= 0) {
    if (!storage["image_width"].empty() || !storage["image_height"].empty()) {
      width = read_storage_int(storage, f, "image_width");
      height = read_storage_int(storage, f, "image_height");
    }
  }
  return camera_from_storage(storage, f, "camera_matrix", "distortion_coefficients", width, height);
}

OpenCvStereoCalibration read_opencv_stereo_calibration(
    const fs::path& intrinsics_file, int width, int height,
    const std::optional<fs::path>& extrinsics_file) {
  const cv::FileStorage intrinsics = open_opencv_storage(intrinsics_file);
  OpenCvStereoCalibration out;
  out.left = camera_from_storage(intrinsics, intrinsics_file, "M1", "D1", width, height);
  out.right = camera_from_storage(intrinsics, intrinsics_file, "M2", "D2", width, height);
  const fs::path extrinsics_path = extrinsics_file.value_or(intrinsics_file);
  const cv::FileStorage extrinsics =
      extrinsics_file ? open_opencv_storage(*extrinsics_file) : intrinsics;
  if (!extrinsics["R"].empty() || !extrinsics["T"].empty() || extrinsics_file) {
    const cv::Mat R = read_storage_matrix(extrinsics, extrinsics_path, "R", 3, 3);
    const cv::Mat T = read_storage_matrix(extrinsics, extrinsics_path, "T", 3, 1);
    Eigen::Matrix3d rotation;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) rotation(r, c) = R.at<double>(r, c);
    }
    const double orthonormality =
        (rotation.transpose() * rotation - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
    if (orthonormality > 1e-6 || rotation.determinant() < 0.0) {
      throw std::runtime_error(
          fmt::format("{}: key 'R': not a rotation (|R^T R - I| = {:.3g}, det {:.4f})",
                      extrinsics_path.string(), orthonormality, rotation.determinant()));
    }
    out.R_right_left = rotation;
    out.t_right_left = Eigen::Vector3d(T.at<double>(0), T.at<double>(1), T.at<double>(2));
  }
  return out;
}

}  // namespace ekfslam
