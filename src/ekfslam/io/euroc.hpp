#pragma once
// EuRoC MAV ASL layout (Burri et al., IJRR 2016):
//   <dir>/mav0/cam0/sensor.yaml   T_BS (4x4 camera-to-body), resolution, intrinsics
//                                 [fu fv cu cv], radial-tangential distortion [k1 k2 p1 p2]
//   <dir>/mav0/cam0/data.csv      "#timestamp [ns],filename", images in cam0/data/
//   <dir>/mav0/cam1/...           the same for the right camera
//   <dir>/mav0/state_groundtruth_estimate0/data.csv   optional body ground truth
// sensor.yaml is read with cv::FileStorage (it starts with %YAML:1.0). Errors:
// std::runtime_error "<file>:<line>: <what>" for CSV files and parse errors,
// "<file>: key '<key>': <what>" for missing or malformed YAML entries.

#include <Eigen/Geometry>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <vector>

#include "ekfslam/io/trajectory_io.hpp"
#include "ekfslam/vision/stereo_rig.hpp"

namespace ekfslam {

struct EurocCameraSensor {
  vision::PinholeCamera camera;
  Eigen::Isometry3d T_body_camera = Eigen::Isometry3d::Identity();  ///< T_BS
  double rate_hz = 0.0;
};

struct EurocImage {
  std::int64_t timestamp_ns = 0;
  std::filesystem::path file;
};

struct EurocStereoFrame {
  std::int64_t timestamp_ns = 0;
  double time = 0.0;  ///< seconds
  std::filesystem::path left_image;
  std::filesystem::path right_image;
};

struct EurocStereoSequence {
  std::filesystem::path directory;
  EurocCameraSensor cam0;
  EurocCameraSensor cam1;
  vision::StereoRig rig;                  ///< cam0 = left, cam1 = right, from T_BS of both
  std::vector<EurocStereoFrame> frames;   ///< frames whose stamp is in both data.csv
  std::optional<Trajectory> groundtruth;  ///< body pose in the world
};

EurocCameraSensor read_euroc_camera_sensor(const std::filesystem::path& sensor_yaml);
/// data.csv of a camera; image paths resolved against <csv dir>/data/. Stamps must
/// increase.
std::vector<EurocImage> read_euroc_image_list(const std::filesystem::path& data_csv);
/// Reads <dir>/mav0/{cam0,cam1} and the ground truth if present.
EurocStereoSequence read_euroc_stereo(const std::filesystem::path& directory);

}  // namespace ekfslam
