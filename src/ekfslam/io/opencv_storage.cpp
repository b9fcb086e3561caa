#include "ekfslam/io/opencv_storage.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>
#include <regex>
#include <stdexcept>

namespace ekfslam {
namespace fs = std::filesystem;

namespace {

[[noreturn]] void fail_key(const fs::path& file, const std::string& key, const std::string& what) {
  throw std::runtime_error(fmt::format("{}: key '{}': {}", file.string(), key, what));
}

}  // namespace

cv::FileStorage open_opencv_storage(const fs::path& file) {
  std::error_code error;
  if (!fs::is_regular_file(file, error)) {
    throw std::runtime_error(fmt::format("{}: cannot open file", file.string()));
  }
  try {
    cv::FileStorage storage(file.string(), cv::FileStorage::READ);
    if (!storage.isOpened()) {
      throw std::runtime_error(fmt::format(
          "{}: not an OpenCV YAML/XML file (cv::FileStorage cannot open it)", file.string()));
    }
    return storage;
  } catch (const cv::Exception& e) {
    // OpenCV's parsers report "<file>(<line>): <what>".
    static const std::regex kWithLine(R"(.*\((\d+)\): (.*))");
    std::smatch match;
    const std::string message = e.err;
    if (std::regex_match(message, match, kWithLine)) {
      throw std::runtime_error(
          fmt::format("{}:{}: {}", file.string(), match[1].str(), match[2].str()));
    }
    throw std::runtime_error(fmt::format("{}: {}", file.string(), message));
  }
}

cv::FileNode require_storage_node(const cv::FileStorage& storage, const fs::path& file,
                                  const std::string& key) {
  const cv::FileNode node = storage[key];
  if (node.empty() || node.isNone()) fail_key(file, key, "missing");
  return node;
}

int read_storage_int(const cv::FileStorage& storage, const fs::path& file, const std::string& key) {
  const cv::FileNode node = require_storage_node(storage, file, key);
  if (!node.isInt()) fail_key(file, key, "expected an integer");
  return static_cast<int>(node);
}

std::vector<double> read_storage_numbers(const cv::FileNode& node, const fs::path& file,
                                         const std::string& key,
                                         const std::vector<std::size_t>& expected_sizes) {
  if (node.empty() || node.isNone()) fail_key(file, key, "missing");
  if (!node.isSeq()) fail_key(file, key, "expected a sequence of numbers [a, b, ...]");
  std::vector<double> values;
  for (const cv::FileNode& item : node) {
    if (!item.isReal() && !item.isInt()) {
      fail_key(file, key, fmt::format("element {} is not a number", values.size() + 1));
    }
    const double value = static_cast<double>(item);
    if (!std::isfinite(value)) {
      fail_key(file, key, fmt::format("element {} is not finite", values.size() + 1));
    }
    values.push_back(value);
  }
  if (values.empty()) fail_key(file, key, "empty sequence");
  if (!expected_sizes.empty() && std::find(expected_sizes.begin(), expected_sizes.end(),
                                           values.size()) == expected_sizes.end()) {
    std::string sizes;
    for (const std::size_t size : expected_sizes) {
      sizes += (sizes.empty() ? "" : " or ") + std::to_string(size);
    }
    fail_key(file, key, fmt::format("expected {} numbers, found {}", sizes, values.size()));
  }
  return values;
}

cv::Mat read_storage_matrix(const cv::FileStorage& storage, const fs::path& file,
                            const std::string& key, int rows, int cols) {
  const cv::FileNode node = require_storage_node(storage, file, key);
  cv::Mat matrix;
  try {
    node >> matrix;
  } catch (const cv::Exception& e) {
    fail_key(file, key, fmt::format("not an !!opencv-matrix ({})", e.err));
  }
  if (matrix.empty()) fail_key(file, key, "not an !!opencv-matrix (rows, cols, dt, data)");
  if (matrix.channels() != 1) fail_key(file, key, "matrix must have one channel");
  cv::Mat as_double;
  matrix.convertTo(as_double, CV_64F);
  const bool vector_ok = (rows == 1 || cols == 1) &&
                         as_double.total() == static_cast<std::size_t>(rows * cols) &&
                         (as_double.rows == 1 || as_double.cols == 1);
  if (!(as_double.rows == rows && as_double.cols == cols) && !vector_ok) {
    fail_key(file, key,
             fmt::format("expected a {}x{} matrix, found {}x{}", rows, cols, as_double.rows,
                         as_double.cols));
  }
  if (!cv::checkRange(as_double)) fail_key(file, key, "non-finite entries");
  return as_double.reshape(1, rows);
}

vision::PinholeCamera camera_from_storage(const cv::FileStorage& storage, const fs::path& file,
                                          const std::string& matrix_key,
                                          const std::string& distortion_key, int width,
                                          int height) {
  const cv::Mat K = read_storage_matrix(storage, file, matrix_key, 3, 3);
  const auto at = [&](int r, int c) { return K.at<double>(r, c); };
  if (at(0, 1) != 0.0 || at(1, 0) != 0.0 || at(2, 0) != 0.0 || at(2, 1) != 0.0 || at(2, 2) != 1.0) {
    fail_key(file, matrix_key, "not a camera matrix [fx 0 cx; 0 fy cy; 0 0 1] (skew unsupported)");
  }
  if (!(at(0, 0) > 0.0) || !(at(1, 1) > 0.0)) {
    fail_key(file, matrix_key, "focal lengths must be positive");
  }
  const cv::FileNode dnode = require_storage_node(storage, file, distortion_key);
  cv::Mat D;
  try {
    dnode >> D;
  } catch (const cv::Exception& e) {
    fail_key(file, distortion_key, fmt::format("not an !!opencv-matrix ({})", e.err));
  }
  if (D.empty() || (D.rows != 1 && D.cols != 1)) {
    fail_key(file, distortion_key, "expected a 1xN or Nx1 !!opencv-matrix");
  }
  D.convertTo(D, CV_64F);
  D = D.reshape(1, 1);
  const int n = D.cols;
  if (n != 4 && n != 5 && n != 8 && n != 12 && n != 14) {
    fail_key(file, distortion_key,
             fmt::format("expected 4, 5, 8, 12 or 14 coefficients, found {}", n));
  }
  if (!cv::checkRange(D)) fail_key(file, distortion_key, "non-finite coefficients");
  for (int i = 5; i < n; ++i) {
    if (D.at<double>(i) != 0.0) {
      fail_key(file, distortion_key,
               fmt::format("coefficient {} is non-zero: only k1 k2 p1 p2 k3 (radial-tangential) "
                           "are supported",
                           i + 1));
    }
  }
  vision::RadTanDistortion distortion;
  distortion.k1 = D.at<double>(0);
  distortion.k2 = D.at<double>(1);
  distortion.p1 = D.at<double>(2);
  distortion.p2 = D.at<double>(3);
  distortion.k3 = n >= 5 ? D.at<double>(4) : 0.0;
  if (width <= 0 || height <= 0) {
    throw std::runtime_error(fmt::format(
        "{}: no image size (no image_width/image_height keys and none given)", file.string()));
  }
  return {at(0, 0), at(1, 1), at(0, 2), at(1, 2), width, height, distortion};
}

}  // namespace ekfslam
