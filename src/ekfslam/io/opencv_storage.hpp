#pragma once
// Helpers shared by the OpenCV-calibration and EuRoC readers: cv::FileStorage with
// the project's error messages ("<file>:<line>: ..." for parse errors, "<file>: key
// '<key>': ..." for missing or malformed entries).

#include <filesystem>
#include <opencv2/core/persistence.hpp>
#include <string>
#include <vector>

#include "ekfslam/vision/pinhole_camera.hpp"

namespace ekfslam {

/// Opens a YAML/XML FileStorage for reading; OpenCV's parse errors become
/// "<file>:<line>: <OpenCV's message>".
cv::FileStorage open_opencv_storage(const std::filesystem::path& file);

/// The node at `key` (a '/'-free top-level key); throws if missing.
cv::FileNode require_storage_node(const cv::FileStorage& storage, const std::filesystem::path& file,
                                  const std::string& key);
int read_storage_int(const cv::FileStorage& storage, const std::filesystem::path& file,
                     const std::string& key);
/// A sequence of finite numbers; `expected_sizes` empty accepts any length >= 1.
std::vector<double> read_storage_numbers(const cv::FileNode& node,
                                         const std::filesystem::path& file, const std::string& key,
                                         const std::vector<std::size_t>& expected_sizes);
/// An !!opencv-matrix as CV_64F of the given size (rows·cols = n also accepted as a
/// vector of n when rows or cols is 1); throws on anything else or non-finite data.
cv::Mat read_storage_matrix(const cv::FileStorage& storage, const std::filesystem::path& file,
                            const std::string& key, int rows, int cols);
/// A camera from a 3x3 K at `matrix_key` and 4/5/8/12/14 distortion coefficients at
/// `distortion_key` (those beyond k3 must be zero).
vision::PinholeCamera camera_from_storage(const cv::FileStorage& storage,
                                          const std::filesystem::path& file,
                                          const std::string& matrix_key,
                                          const std::string& distortion_key, int width, int height);

}  // namespace ekfslam
