#include "ekfslam/io/euroc.hpp"

#include <fmt/format.h>

#include <Eigen/LU>
#include <charconv>
#include <fstream>
#include <map>
#include <stdexcept>
#include <string>

#include "ekfslam/io/opencv_storage.hpp"

namespace ekfslam {
namespace fs = std::filesystem;

namespace {

std::string_view trim(std::string_view text) {
  while (!text.empty() && (text.front() == ' ' || text.front() == '\t')) text.remove_prefix(1);
  while (!text.empty() && (text.back() == ' ' || text.back() == '\t' || text.back() == '\r')) {
    text.remove_suffix(1);
  }
  return text;
}

}  // namespace

EurocCameraSensor read_euroc_camera_sensor(const fs::path& sensor_yaml) {
  const cv::FileStorage storage = open_opencv_storage(sensor_yaml);
  const fs::path& f = sensor_yaml;
  const cv::FileNode model = storage["camera_model"];
  if (!model.empty() && (!model.isString() || model.string() != "pinhole")) {
    throw std::runtime_error(
        fmt::format("{}: key 'camera_model': only 'pinhole' is supported", f.string()));
  }
  const cv::FileNode distortion_model = require_storage_node(storage, f, "distortion_model");
  if (!distortion_model.isString() || distortion_model.string() != "radial-tangential") {
    throw std::runtime_error(fmt::format(
        "{}: key 'distortion_model': only 'radial-tangential' is supported", f.string()));
  }
  const std::vector<double> resolution =
      read_storage_numbers(storage["resolution"], f, "resolution", {2});
  const std::vector<double> intrinsics =
      read_storage_numbers(storage["intrinsics"], f, "intrinsics", {4});
  const std::vector<double> coefficients = read_storage_numbers(
      storage["distortion_coefficients"], f, "distortion_coefficients", {4, 5});
  const auto width = static_cast<int>(resolution[0]);
  const auto height = static_cast<int>(resolution[1]);
  if (width <= 0 || height <= 0 || width != resolution[0] || height != resolution[1]) {
    throw std::runtime_error(fmt::format(
        "{}: key 'resolution': expected two positive integers [width, height]", f.string()));
  }
  if (!(intrinsics[0] > 0.0) || !(intrinsics[1] > 0.0)) {
    throw std::runtime_error(
        fmt::format("{}: key 'intrinsics': focal lengths fu, fv must be positive", f.string()));
  }
  vision::RadTanDistortion distortion;
  distortion.k1 = coefficients[0];
  distortion.k2 = coefficients[1];
  distortion.p1 = coefficients[2];
  distortion.p2 = coefficients[3];
  distortion.k3 = coefficients.size() > 4 ? coefficients[4] : 0.0;
  EurocCameraSensor sensor;
  sensor.camera = vision::PinholeCamera(intrinsics[0], intrinsics[1], intrinsics[2], intrinsics[3],
                                        width, height, distortion);
  const cv::FileNode T_BS = require_storage_node(storage, f, "T_BS");
  if (!T_BS.isMap()) {
    throw std::runtime_error(
        fmt::format("{}: key 'T_BS': expected a map with rows, cols, data", f.string()));
  }
  const std::vector<double> data = read_storage_numbers(T_BS["data"], f, "T_BS/data", {16});
  Eigen::Matrix4d T;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) T(r, c) = data[static_cast<std::size_t>(4 * r + c)];
  }
  const Eigen::Matrix3d R = T.topLeftCorner<3, 3>();
  const double orthonormality =
      (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (orthonormality > 1e-6 || R.determinant() < 0.0 ||
      (T.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() > 0.0) {
    throw std::runtime_error(fmt::format(
        "{}: key 'T_BS': not a rigid transform (|R^T R - I| = {:.3g}, last row {} {} {} {})",
        f.string(), orthonormality, T(3, 0), T(3, 1), T(3, 2), T(3, 3)));
  }
  sensor.T_body_camera.linear() = R;
  sensor.T_body_camera.translation() = T.topRightCorner<3, 1>();
  const cv::FileNode rate = storage["rate_hz"];
  if (!rate.empty()) {
    if (!rate.isInt() && !rate.isReal()) {
      throw std::runtime_error(fmt::format("{}: key 'rate_hz': expected a number", f.string()));
    }
    sensor.rate_hz = static_cast<double>(rate);
  }
  return sensor;
}

std::vector<EurocImage> read_euroc_image_list(const fs::path& data_csv) {
  std::error_code error;
  std::ifstream stream(data_csv);
  if (!stream || fs::is_directory(data_csv, error)) {
    throw std::runtime_error(fmt::format("{}: cannot open file", data_csv.string()));
  }
  const fs::path image_dir = data_csv.parent_path() / "data";
  std::vector<EurocImage> images;
  std::string line;
  std::size_t line_number = 0;
  const auto fail = [&](const std::string& what) {
    throw std::runtime_error(fmt::format("{}:{}: {}", data_csv.string(), line_number, what));
  };
  while (std::getline(stream, line)) {
    ++line_number;
    const std::string_view text = trim(line);
    if (text.empty() || text.front() == '#') continue;
    const std::size_t comma = text.find(',');
    if (comma == std::string_view::npos || text.find(',', comma + 1) != std::string_view::npos) {
      fail("expected 'timestamp [ns],filename'");
    }
    const std::string_view stamp_text = trim(text.substr(0, comma));
    const std::string_view name = trim(text.substr(comma + 1));
    EurocImage image;
    const auto [end, parse_error] = std::from_chars(
        stamp_text.data(), stamp_text.data() + stamp_text.size(), image.timestamp_ns);
    if (parse_error != std::errc{} || end != stamp_text.data() + stamp_text.size() ||
        stamp_text.empty() || image.timestamp_ns < 0) {
      fail(fmt::format("timestamp '{}' is not a non-negative integer (nanoseconds)", stamp_text));
    }
    if (name.empty()) fail("empty file name");
    if (!images.empty() && image.timestamp_ns <= images.back().timestamp_ns) {
      fail(fmt::format("timestamp {} does not increase (previous {})", image.timestamp_ns,
                       images.back().timestamp_ns));
    }
    image.file = image_dir / std::string(name);
    if (!fs::is_regular_file(image.file, error)) {
      fail(fmt::format("image {} is missing", image.file.string()));
    }
    images.push_back(std::move(image));
  }
  if (images.empty()) {
    throw std::runtime_error(fmt::format("{}:{}: no images listed", data_csv.string(),
                                         std::max<std::size_t>(line_number, 1)));
  }
  return images;
}

EurocStereoSequence read_euroc_stereo(const fs::path& directory) {
  const fs::path mav = directory / "mav0";
  if (!fs::is_directory(mav)) {
    throw std::runtime_error(
        fmt::format("{}: no mav0/ folder (not an EuRoC ASL layout)", directory.string()));
  }
  EurocStereoSequence sequence;
  sequence.directory = directory;
  sequence.cam0 = read_euroc_camera_sensor(mav / "cam0" / "sensor.yaml");
  sequence.cam1 = read_euroc_camera_sensor(mav / "cam1" / "sensor.yaml");
  sequence.rig.left = sequence.cam0.camera;
  sequence.rig.right = sequence.cam1.camera;
  // p_cam1 = T_BS1^-1 T_BS0 p_cam0.
  const Eigen::Isometry3d T_right_left =
      sequence.cam1.T_body_camera.inverse() * sequence.cam0.T_body_camera;
  sequence.rig.R_right_left = T_right_left.linear();
  sequence.rig.t_right_left = T_right_left.translation();
  sequence.rig.validate();
  const std::vector<EurocImage> left = read_euroc_image_list(mav / "cam0" / "data.csv");
  const std::vector<EurocImage> right = read_euroc_image_list(mav / "cam1" / "data.csv");
  std::map<std::int64_t, fs::path> right_by_stamp;
  for (const EurocImage& image : right) right_by_stamp.emplace(image.timestamp_ns, image.file);
  for (const EurocImage& image : left) {
    const auto found = right_by_stamp.find(image.timestamp_ns);
    if (found == right_by_stamp.end()) continue;
    EurocStereoFrame frame;
    frame.timestamp_ns = image.timestamp_ns;
    frame.time = static_cast<double>(image.timestamp_ns) * 1e-9;
    frame.left_image = image.file;
    frame.right_image = found->second;
    sequence.frames.push_back(std::move(frame));
  }
  if (sequence.frames.empty()) {
    throw std::runtime_error(
        fmt::format("{}: cam0 and cam1 share no timestamp (no stereo frames)", mav.string()));
  }
  const fs::path groundtruth = mav / "state_groundtruth_estimate0" / "data.csv";
  if (fs::exists(groundtruth)) sequence.groundtruth = read_euroc_trajectory(groundtruth);
  return sequence;
}

}  // namespace ekfslam
