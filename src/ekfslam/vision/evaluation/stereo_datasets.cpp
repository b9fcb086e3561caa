#include "ekfslam/vision/evaluation/stereo_datasets.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cstdlib>
#include <memory>
#include <stdexcept>

#include "ekfslam/io/kitti_odometry.hpp"

namespace ekfslam::vision {
namespace fs = std::filesystem;

fs::path shared_datasets_dir() {
  if (const char* from_environment = std::getenv("EKFSLAM_DATASETS")) return from_environment;
  return EKFSLAM_DATASETS_DIR;
}

namespace {

void require_file(const fs::path& file) {
  if (!fs::is_regular_file(file)) {
    throw std::runtime_error(fmt::format(
        "{}: missing (shared data set not found; set EKFSLAM_DATASETS to the datasets folder)",
        file.string()));
  }
}

std::vector<fs::path> sorted_pngs(const fs::path& dir) {
  if (!fs::is_directory(dir)) {
    throw std::runtime_error(fmt::format("{}: not a directory", dir.string()));
  }
  std::vector<fs::path> files;
  for (const fs::directory_entry& entry : fs::directory_iterator(dir)) {
    if (entry.is_regular_file() && entry.path().extension() == ".png")
      files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end());
  return files;
}


}  // namespace

// Pose at time t by linear interpolation of position and slerp of rotation between
// the bracketing samples; clamps to the ends (within 50 ms), throws beyond.
Eigen::Isometry3d pose_at(const Trajectory& trajectory, double t, const std::string& name) {
  const auto after =
      std::lower_bound(trajectory.begin(), trajectory.end(), t,
                       [](const StampedPose& pose, double time) { return pose.time < time; });
  if (after == trajectory.begin() || after == trajectory.end()) {
    const StampedPose& end = after == trajectory.begin() ? trajectory.front() : trajectory.back();
    if (std::abs(end.time - t) > 0.05) {
      throw std::runtime_error(fmt::format("{}: no ground truth near t = {:.6f} s", name, t));
    }
    return end.pose;
  }
  const StampedPose& b = *after;
  const StampedPose& a = *(after - 1);
  const double span = b.time - a.time;
  const double s = span > 0.0 ? (t - a.time) / span : 0.0;
  const Eigen::Quaterniond qa(a.pose.linear());
  const Eigen::Quaterniond qb(b.pose.linear());
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  out.linear() = qa.slerp(s, qb).toRotationMatrix();
  out.translation() = (1.0 - s) * a.pose.translation() + s * b.pose.translation();
  return out;
}


std::vector<GroundTruthPair> middlebury_pairs(const fs::path& datasets) {
  const fs::path middlebury = datasets / "middlebury_stereo";
  const fs::path aloe = datasets / "opencv_samples" / "middlebury_aloe";
  std::vector<GroundTruthPair> pairs = {
      {"tsukuba", middlebury / "tsukuba" / "im3.png", middlebury / "tsukuba" / "im4.png",
       middlebury / "tsukuba" / "disp3.pgm", 16.0, 31},
      {"venus", middlebury / "venus" / "im2.png", middlebury / "venus" / "im6.png",
       middlebury / "venus" / "disp2.pgm", 8.0, 31},
      {"aloe", aloe / "aloeL.jpg", aloe / "aloeR.jpg", aloe / "aloeGT.png", 1.0, 255},
  };
  for (const GroundTruthPair& pair : pairs) {
    require_file(pair.left);
    require_file(pair.right);
    require_file(pair.ground_truth);
  }
  return pairs;
}

StereoSequence kitti_layout_sequence(const std::string& name, const fs::path& dir,
                                     int max_disparity) {
  auto kitti = std::make_shared<KittiOdometrySequence>(read_kitti_odometry(dir));
  StereoSequence sequence;
  sequence.name = name;
  sequence.rig = kitti->rig;
  sequence.frame_count = kitti->frames.size();
  sequence.max_disparity = max_disparity;
  sequence.load = [kitti](std::size_t k) {
    return std::make_pair(read_gray_image(kitti->frames.at(k).left_image),
                          read_gray_image(kitti->frames.at(k).right_image));
  };
  if (kitti->poses) {
    std::vector<Eigen::Isometry3d> poses;
    for (const StampedPose& pose : *kitti->poses) poses.push_back(pose.pose);
    sequence.T_world_left = std::move(poses);
  }
  return sequence;
}

StereoSequence image_folder_sequence(const std::string& name, const fs::path& left,
                                     const fs::path& right, const RectifiedStereo& rig,
                                     int max_disparity) {
  auto left_files = std::make_shared<std::vector<fs::path>>(sorted_pngs(left));
  auto right_files = std::make_shared<std::vector<fs::path>>(sorted_pngs(right));
  if (left_files->empty() || left_files->size() != right_files->size()) {
    throw std::runtime_error(
        fmt::format("{} and {}: need the same non-zero number of PNGs ({} vs {})", left.string(),
                    right.string(), left_files->size(), right_files->size()));
  }
  for (std::size_t i = 0; i < left_files->size(); ++i) {
    if ((*left_files)[i].filename() != (*right_files)[i].filename()) {
      throw std::runtime_error(fmt::format("{}: no right image of the same name in {}",
                                           (*left_files)[i].string(), right.string()));
    }
  }
  StereoSequence sequence;
  sequence.name = name;
  sequence.rig = rig;
  sequence.frame_count = left_files->size();
  sequence.max_disparity = max_disparity;
  sequence.load = [left_files, right_files](std::size_t k) {
    return std::make_pair(read_gray_image(left_files->at(k)), read_gray_image(right_files->at(k)));
  };
  return sequence;
}

RectifiedStereo kitti_2011_09_26_rig() {
  RectifiedStereo rig;
  rig.f = 721.5377;
  rig.cx = 609.5593;
  rig.cy = 172.854;
  rig.baseline = 0.5372;
  rig.width = 1242;
  rig.height = 375;
  return rig;
}

StereoSequence euroc_rectified_sequence(const std::string& name, const EurocStereoSequence& euroc,
                                        const StereoRectifier& rectifier, int max_disparity) {
  auto frames = std::make_shared<std::vector<EurocStereoFrame>>(euroc.frames);
  auto shared_rectifier = std::make_shared<StereoRectifier>(rectifier);
  StereoSequence sequence;
  sequence.name = name;
  sequence.rig = rectifier.rectified();
  sequence.frame_count = frames->size();
  sequence.max_disparity = max_disparity;
  sequence.load = [frames, shared_rectifier](std::size_t k) {
    cv::Mat left, right;
    shared_rectifier->rectify(read_gray_image(frames->at(k).left_image),
                              read_gray_image(frames->at(k).right_image), left, right);
    return std::make_pair(left, right);
  };
  if (euroc.groundtruth) {
    Eigen::Isometry3d T_cam_rect = Eigen::Isometry3d::Identity();
    T_cam_rect.linear() = rectifier.R_rect_left().transpose();
    std::vector<Eigen::Isometry3d> poses;
    for (const EurocStereoFrame& frame : *frames) {
      poses.push_back(pose_at(*euroc.groundtruth, frame.time, name) * euroc.cam0.T_body_camera *
                      T_cam_rect);
    }
    sequence.T_world_left = std::move(poses);
  }
  return sequence;
}

}  // namespace ekfslam::vision
