#include "ekfslam/pipelines/swing/swing_slam.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <ctime>
#include <limits>
#include <numbers>
#include <opencv2/imgcodecs.hpp>
#include <optional>
#include <stdexcept>

#include "ekfslam/core/ekf_slam.hpp"
#include "ekfslam/core/so3.hpp"
#include "ekfslam/io/data_file_reader.hpp"
#include "ekfslam/io/kitti_odometry.hpp"
#include "ekfslam/models/relative_point_3d.hpp"
#include "ekfslam/pipelines/swing/swing_angle.hpp"

namespace ekfslam::pipelines::swing {
namespace fs = std::filesystem;
using Eigen::Matrix3d;
using Eigen::Vector3d;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

std::size_t count_png(const fs::path& folder) {
  if (!fs::is_directory(folder)) return 0;
  std::size_t n = 0;
  for (const auto& entry : fs::directory_iterator(folder)) {
    if (entry.is_regular_file() && entry.path().extension() == ".png") ++n;
  }
  return n;
}

}  // namespace

SwingSequence read_swing_sequence(const fs::path& directory) {
  if (!fs::is_directory(directory)) {
    throw std::runtime_error(fmt::format("{}: not a directory", directory.string()));
  }
  SwingSequence sequence;
  sequence.directory = directory;
  sequence.rig = read_kitti_calibration(directory / "calib.txt");
  DataFileReader times(directory / "times.txt");
  double previous = -std::numeric_limits<double>::infinity();
  while (times.next_row()) {
    times.require_field_count(1, "time in seconds");
    const double time = times.number(0, "time");
    times.require_not_before(time, previous, "time");
    previous = time;
    SwingSequenceFrame frame;
    frame.index = static_cast<int>(sequence.frames.size());
    frame.time = time;
    const std::string name = fmt::format("{:06d}.png", frame.index);
    frame.left_image = directory / "image_0" / name;
    frame.right_image = directory / "image_1" / name;
    sequence.frames.push_back(std::move(frame));
  }
  if (sequence.frames.empty()) times.fail_empty("frame times");
  const std::size_t left_count = count_png(directory / "image_0");
  const std::size_t right_count = count_png(directory / "image_1");
  if (left_count != right_count) {
    sequence.warnings.push_back(fmt::format(
        "{}: image_0 holds {} images, image_1 {}: frames without both images are predicted only",
        directory.string(), left_count, right_count));
  }
  if (left_count != sequence.frames.size() || right_count != sequence.frames.size()) {
    sequence.warnings.push_back(fmt::format("{}: times.txt lists {} frames, image_0 {}, image_1 {}",
                                            directory.string(), sequence.frames.size(), left_count,
                                            right_count));
  }
  // The image size: from the first readable left image.
  for (const SwingSequenceFrame& frame : sequence.frames) {
    if (!fs::is_regular_file(frame.left_image)) continue;
    const cv::Mat first = cv::imread(frame.left_image.string(), cv::IMREAD_GRAYSCALE);
    if (first.empty()) continue;
    sequence.rig.width = first.cols;
    sequence.rig.height = first.rows;
    break;
  }
  if (sequence.rig.width == 0) {
    throw std::runtime_error(fmt::format("{}: no readable image in image_0", directory.string()));
  }
  sequence.rig.validate();
  return sequence;
}

namespace {

struct CalibrationPose {
  bool valid = false;
  Matrix3d rotation = Matrix3d::Identity();
  Vector3d position = Vector3d::Zero();
  Matrix3d position_covariance = Matrix3d::Zero();
  double rotation_variance = 0.0;  // mean per axis (rad^2), for the axis fit's weights
  std::size_t result_index = 0;  // into result.frames
};

struct ClusterMeasurement {
  std::size_t cluster = 0;
  ClusterMatches matches;
  ClusterPose pose;
  bool well_tracked = false;
};

class SwingSlamRunner {
 public:
  SwingSlamRunner(const SwingSequence& sequence, const SwingSlamOptions& options)
      : sequence_(sequence), options_(options), front_end_(sequence.rig, options.front_end) {
    if (!options_.geometric_verification) {
      options_.pose.outlier_factor = std::numeric_limits<double>::infinity();
      options_.pose.max_variance_factor = 0.0;
    }
  }

  SwingSlamResult run();

 private:
  void warn(const std::string& message) {
    result_.warnings.push_back(message);
    if (options_.warn) options_.warn(message);
  }
  FrameQuality load(const SwingSequenceFrame& frame, cv::Mat& left, cv::Mat& right) const;
  std::vector<ClusterMeasurement> measure(const FrameFeatures& features, const Matrix3d& camera_R,
                                          const Vector3d& camera_o, double window_radius);
  bool well_tracked(const FeatureCluster& cluster, const ClusterPose& pose) const {
    return pose.valid && pose.inlier_count >= options_.well_tracked_min_inliers &&
           pose.inlier_count >=
               options_.well_tracked_fraction * static_cast<double>(cluster.size());
  }
  Vector3d cluster_origin(std::size_t k) const {
    return ekf_ ? Vector3d(ekf_->landmark_mean(static_cast<LandmarkId>(k))) : origins_[k];
  }
  bool add_cluster(int frame, const FrameFeatures& features, const Matrix3d& orientation);
  void calibration_frame(const SwingSequenceFrame& frame, SwingFrameResult& out);
  bool calibration_done(const SwingFrameResult& out);
  bool finish_calibration();
  void filter_frame(const SwingSequenceFrame& frame, double dt, SwingFrameResult& out);
  void swing_from_filter(SwingFrameResult& out);

  const SwingSequence& sequence_;
  SwingSlamOptions options_;
  SwingFrontEnd front_end_;
  SwingSlamResult result_;
  std::vector<FeatureCluster> clusters_;
  // Per cluster: result.frames index at creation and at each measurement (tracked span).
  std::vector<std::size_t> created_index_;
  std::vector<std::vector<std::size_t>> measured_index_;
  // Calibration phase: cluster world origins and their covariances (chained poses).
  std::vector<Vector3d> origins_;
  std::vector<Matrix3d> origin_covariances_;
  // Calibration: mean per-axis variance of each cluster's orientation (rad^2), 0 for the
  // reference; a chained cluster inherits the pose it was made from.
  std::vector<double> orientation_variances_;
  std::vector<CalibrationPose> calibration_;
  bool world_defined_ = false;
  std::optional<Vector3d> first_rotation_direction_;
  double min_angle_ = 0.0, max_angle_ = 0.0, last_angle_ = 0.0;
  int rest_count_ = 0, lost_count_ = 0;
  std::optional<EkfSlam> ekf_;
  CumulativeSwingAngle cumulative_;
  double gate_probability_ = 0.9999;
};

FrameQuality SwingSlamRunner::load(const SwingSequenceFrame& frame, cv::Mat& left,
                                   cv::Mat& right) const {
  if (!fs::is_regular_file(frame.left_image) || !fs::is_regular_file(frame.right_image)) {
    return FrameQuality::kMissing;
  }
  left = cv::imread(frame.left_image.string(), cv::IMREAD_GRAYSCALE);
  right = cv::imread(frame.right_image.string(), cv::IMREAD_GRAYSCALE);
  if (left.empty() || right.empty()) return FrameQuality::kMissing;
  if (left.cols != sequence_.rig.width || left.rows != sequence_.rig.height ||
      right.size() != left.size()) {
    return FrameQuality::kSizeMismatch;
  }
  const FrameQuality quality = assess_frame(left);
  return quality != FrameQuality::kGood ? quality : assess_frame(right);
}

std::vector<ClusterMeasurement> SwingSlamRunner::measure(const FrameFeatures& features,
                                                         const Matrix3d& camera_R,
                                                         const Vector3d& camera_o,
                                                         double window_radius) {
  std::vector<ClusterMeasurement> measurements;
  FeatureClusterOptions cluster_options = options_.clusters;
  cluster_options.window_radius_px = window_radius;
  for (std::size_t k = 0; k < clusters_.size(); ++k) {
    FeatureCluster& cluster = clusters_[k];
    const Matrix3d R = camera_R.transpose() * cluster.orientation;
    const Vector3d r = so3::log(R);
    if (r.norm() > options_.max_cluster_angle_deg * kDeg) continue;
    const Vector3d z = camera_R.transpose() * (cluster_origin(k) - camera_o);
    ClusterMeasurement m;
    m.cluster = k;
    m.matches = match_feature_cluster(cluster, features, R, z, sequence_.rig, cluster_options);
    if (static_cast<int>(m.matches.matches.size()) < options_.pose.min_matches) continue;
    m.pose = estimate_cluster_pose(m.matches.matches, options_.pose, z, r);
    if (!m.pose.valid) continue;
    m.well_tracked = well_tracked(cluster, m.pose);
    if (std::getenv("EKFSLAM_SWING_DEBUG")) {  // per-cluster pose figures, for tuning
      fmt::print(stderr,
                 "  cluster {} size {} in-image {} matches {} inliers {} res {:.4f} it {}\n", k,
                 cluster.size(), m.matches.predicted_in_image, m.matches.matches.size(),
                 m.pose.inlier_count, m.pose.mean_residual, m.pose.iterations);
    }
    if (options_.structure_refinement_deg > 0.0) {
      refine_cluster_structure(cluster, m.matches, m.pose, features,
                               options_.structure_refinement_deg * kDeg);
    }
    result_.features_dropped +=
        manage_cluster_features(cluster, m.matches, m.pose, options_.clusters);
    measurements.push_back(std::move(m));
  }
  return measurements;
}

bool SwingSlamRunner::add_cluster(int frame, const FrameFeatures& features,
                                  const Matrix3d& orientation) {
  FeatureCluster cluster = make_feature_cluster(static_cast<LandmarkId>(clusters_.size()), frame,
                                                features, orientation, options_.clusters);
  if (cluster.size() == 0) return false;
  clusters_.push_back(std::move(cluster));
  created_index_.push_back(result_.frames.size());
  measured_index_.emplace_back();
  ++result_.clusters_created;
  return true;
}

void SwingSlamRunner::calibration_frame(const SwingSequenceFrame& frame, SwingFrameResult& out) {
  out.calibration = true;
  CalibrationPose pose;
  pose.result_index = result_.frames.size();
  // Prediction for the search windows: constant velocity from the last two valid poses.
  const CalibrationPose* last = nullptr;
  const CalibrationPose* before = nullptr;
  for (auto it = calibration_.rbegin(); it != calibration_.rend(); ++it) {
    if (!it->valid) continue;
    if (last == nullptr) {
      last = &*it;
    } else {
      before = &*it;
      break;
    }
  }
  Matrix3d predicted_R = last ? last->rotation : Matrix3d::Identity();
  Vector3d predicted_o = last ? last->position : Vector3d::Zero();
  if (last && before) {
    predicted_R = last->rotation * before->rotation.transpose() * last->rotation;
    predicted_o = 2.0 * last->position - before->position;
  }
  pose.rotation = predicted_R;
  pose.position = predicted_o;
  if (last) pose.position_covariance = last->position_covariance;

  cv::Mat left, right;
  out.quality = load(frame, left, right);
  if (out.quality != FrameQuality::kGood) {
    warn(fmt::format("frame {}: {}: predicted only", frame.index, to_string(out.quality)));
  } else {
    const FrameFeatures features = front_end_.detect(left, right);
    out.features = static_cast<int>(features.size());
    if (!world_defined_) {
      // The first good frame: the world and the 0 deg reference cluster.
      if (add_cluster(frame.index, features, Matrix3d::Identity())) {
        world_defined_ = true;
        origins_.push_back(Vector3d::Zero());
        origin_covariances_.push_back(Matrix3d::Zero());
        orientation_variances_.push_back(0.0);
        pose = CalibrationPose{true, Matrix3d::Identity(), Vector3d::Zero(), Matrix3d::Zero(),
                               0.0, result_.frames.size()};
        out.measured = true;
        out.matches = static_cast<int>(clusters_.front().size());
      } else {
        warn(
            fmt::format("frame {}: too few cluster features ({} 3D features) for the first "
                        "cluster; waiting for a better frame",
                        frame.index, features.size()));
      }
    } else {
      const std::vector<ClusterMeasurement> measurements =
          measure(features, predicted_R, predicted_o, options_.calibration_window_radius_px);
      const ClusterMeasurement* chosen = nullptr;
      for (const ClusterMeasurement& m : measurements) {
        if (m.well_tracked) {
          chosen = &m;  // the oldest well-tracked cluster: the shortest chain to the world
          break;
        }
      }
      if (chosen == nullptr) {
        for (const ClusterMeasurement& m : measurements) {
          if (chosen == nullptr || m.pose.inlier_count > chosen->pose.inlier_count) chosen = &m;
        }
      }
      bool any_well_tracked = false;
      for (const ClusterMeasurement& m : measurements) {
        any_well_tracked |= m.well_tracked;
        measured_index_[m.cluster].push_back(result_.frames.size());
      }
      if (chosen != nullptr) {
        const FeatureCluster& cluster = clusters_[chosen->cluster];
        const Matrix3d R = so3::exp(chosen->pose.rotation);
        pose.valid = true;
        pose.rotation = cluster.orientation * R.transpose();
        pose.position = origins_[chosen->cluster] - pose.rotation * chosen->pose.translation;
        const Eigen::Matrix<double, 6, 6>& c = chosen->pose.covariance;
        const Matrix3d hz = so3::hat(chosen->pose.translation);
        pose.position_covariance =
            origin_covariances_[chosen->cluster] +
            pose.rotation *
                (c.topLeftCorner<3, 3>() + hz * c.bottomRightCorner<3, 3>() * hz.transpose()) *
                pose.rotation.transpose();
        pose.rotation_variance = orientation_variances_[chosen->cluster] +
                                 c.bottomRightCorner<3, 3>().trace() / 3.0;
        out.measured = true;
        out.matches = chosen->pose.inlier_count;
        out.clusters_measured = static_cast<int>(measurements.size());
        lost_count_ = 0;
        if (!any_well_tracked && add_cluster(frame.index, features, pose.rotation)) {
          origins_.push_back(pose.position);
          origin_covariances_.push_back(pose.position_covariance);
          orientation_variances_.push_back(pose.rotation_variance);
        }
      } else {
        ++lost_count_;
        warn(fmt::format("frame {}: calibration tracking lost (no cluster pose)", frame.index));
      }
    }
  }
  out.pose.linear() = pose.rotation;
  out.pose.translation() = pose.position;
  calibration_.push_back(pose);
}

bool SwingSlamRunner::calibration_done(const SwingFrameResult& out) {
  if (options_.calibration_end_frame >= 0) return out.frame >= options_.calibration_end_frame;
  if (lost_count_ > 5) {
    warn(fmt::format("frame {}: calibration ends: tracking lost for {} frames", out.frame,
                     lost_count_));
    return true;
  }
  const CalibrationPose& pose = calibration_.back();
  if (!pose.valid) {
    rest_count_ = 0;
    return false;
  }
  // A signed angle from frame 0 without the axis: the rotation angle, its sign from the
  // first clear rotation direction.
  const Vector3d v = so3::log(pose.rotation);
  if (!first_rotation_direction_ && v.norm() > 2.0 * kDeg)
    first_rotation_direction_ = v.normalized();
  const double angle =
      first_rotation_direction_ && v.dot(*first_rotation_direction_) < 0.0 ? -v.norm() : v.norm();
  min_angle_ = std::min(min_angle_, angle);
  max_angle_ = std::max(max_angle_, angle);
  rest_count_ = std::abs(angle - last_angle_) < options_.rest_rate_deg * kDeg ? rest_count_ + 1 : 0;
  last_angle_ = angle;
  return max_angle_ - min_angle_ >= options_.calibration_min_span_deg * kDeg &&
         std::abs(angle) < options_.calibration_return_deg * kDeg &&
         rest_count_ >= options_.rest_frames;
}

bool SwingSlamRunner::finish_calibration() {
  std::vector<Matrix3d> rotations;
  std::vector<Vector3d> positions;
  std::vector<double> rotation_variances;
  for (const CalibrationPose& pose : calibration_) {
    if (!pose.valid) continue;
    rotations.push_back(pose.rotation);
    positions.push_back(pose.position);
    rotation_variances.push_back(pose.rotation_variance);
  }
  Vector3d centroid = Vector3d::Zero();
  for (const Vector3d& p : clusters_.front().points) centroid += p;
  centroid /= static_cast<double>(clusters_.front().size());
  SwingAxisFit fit;
  try {
    fit = fit_swing_axis(rotations, positions, options_.axis_fit, centroid,
                         options_.weight_calibration_poses ? rotation_variances
                                                           : std::vector<double>{});
  } catch (const std::invalid_argument& e) {
    result_.failure =
        fmt::format("calibration over frames 0-{} failed: {}",
                    result_.frames.empty() ? 0 : result_.frames.back().frame, e.what());
    return false;
  }
  result_.fit = fit;
  result_.calibrated = true;
  result_.calibration_end_frame = result_.frames.back().frame;
  // Swing angles of the buffered calibration frames.
  Eigen::Matrix<double, 11, 11> covariance = Eigen::Matrix<double, 11, 11>::Zero();
  covariance.bottomRightCorner<5, 5>() = fit.covariance;
  for (const CalibrationPose& pose : calibration_) {
    covariance.topLeftCorner<3, 3>() = pose.position_covariance;
    const SwingAngle a = swing_angle(pose.position, Vector3d::Zero(), fit.centre, fit.inclination,
                                     fit.azimuth, &covariance);
    SwingFrameResult& out = result_.frames[pose.result_index];
    out.swing_rad = cumulative_.update(a.angle_rad);
    out.swing_std_rad = a.std_rad;
  }
  // The filter starts from the last calibration pose.
  const CalibrationPose& last = calibration_.back();
  double rate = 0.0;
  {
    std::vector<std::size_t> valid;
    for (std::size_t i = 0; i < calibration_.size(); ++i) {
      if (calibration_[i].valid) valid.push_back(i);
    }
    if (valid.size() >= 2) {
      const std::size_t b = valid.back();
      const std::size_t a = valid[valid.size() - std::min<std::size_t>(valid.size(), 4)];
      const SwingFrameResult& fa = result_.frames[calibration_[a].result_index];
      const SwingFrameResult& fb = result_.frames[calibration_[b].result_index];
      if (fb.time > fa.time) rate = (fb.swing_rad - fa.swing_rad) / (fb.time - fa.time);
    }
  }
  models::SwingState x;
  x.segment<3>(models::swing_state::kCameraPosition) = last.position;
  x.segment<3>(models::swing_state::kCameraRotation) = so3::log(last.rotation);
  x.segment<3>(models::swing_state::kRotationCentre) = fit.centre;
  x(models::swing_state::kAxisInclination) = fit.inclination;
  x(models::swing_state::kAxisAzimuth) = fit.azimuth;
  x(models::swing_state::kSwingRate) = rate;
  models::SwingMatrix P = models::SwingMatrix::Zero();
  P.block<3, 3>(0, 0) = last.position_covariance + 1e-8 * Matrix3d::Identity();
  P.block<3, 3>(3, 3) = std::pow(options_.initial_rotation_std, 2) * Matrix3d::Identity();
  P.block<5, 5>(6, 6) = fit.covariance;
  P(11, 11) = std::pow(options_.initial_rate_std, 2);
  ekf_.emplace(models::swing_state::kDim);
  ekf_->set_platform(x, P);
  const Eigen::MatrixXd no_platform = Eigen::MatrixXd::Zero(3, models::swing_state::kDim);
  for (std::size_t k = 0; k < clusters_.size(); ++k) {
    ekf_->add_landmark(static_cast<LandmarkId>(k), origins_[k], no_platform, Matrix3d::Identity(),
                       origin_covariances_[k] + 1e-12 * Matrix3d::Identity());
  }
  return true;
}

void SwingSlamRunner::swing_from_filter(SwingFrameResult& out) {
  const EkfSlam& ekf = *ekf_;
  const Eigen::VectorXd mean = ekf.platform_mean();
  const LandmarkSlot& reference = ekf.landmark(0);
  const Eigen::Index ranges[3][2] = {{0, 3}, {reference.offset, 3}, {6, 5}};
  const Eigen::Index at[3] = {0, 3, 6};
  Eigen::Matrix<double, 11, 11> covariance;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      covariance.block(at[i], at[j], ranges[i][1], ranges[j][1]) =
          ekf.covariance_block(ranges[i][0], ranges[j][0], ranges[i][1], ranges[j][1]);
    }
  }
  const SwingAngle a = swing_angle(mean.segment<3>(0), ekf.landmark_mean(0), mean.segment<3>(6),
                                   mean(9), mean(10), &covariance);
  out.swing_rad = cumulative_.update(a.angle_rad);
  out.swing_std_rad = a.std_rad;
  out.pose.linear() = so3::exp(mean.segment<3>(3));
  out.pose.translation() = mean.segment<3>(0);
}

void SwingSlamRunner::filter_frame(const SwingSequenceFrame& frame, double dt,
                                   SwingFrameResult& out) {
  EkfSlam& ekf = *ekf_;
  {
    const models::SwingState x = ekf.platform_mean();
    models::SwingMatrix F;
    const models::SwingState predicted = models::swing_rate_predict(x, dt, &F);
    const models::SwingMatrix Q = models::swing_rate_process_noise(x, dt, options_.process_noise);
    ekf.predict(predicted, F, Q);
  }
  cv::Mat left, right;
  out.quality = load(frame, left, right);
  if (out.quality != FrameQuality::kGood) {
    warn(fmt::format("frame {}: {}: predicted only", frame.index, to_string(out.quality)));
    swing_from_filter(out);
    return;
  }
  const FrameFeatures features = front_end_.detect(left, right);
  out.features = static_cast<int>(features.size());
  Eigen::VectorXd mean = ekf.platform_mean();
  const std::vector<ClusterMeasurement> measurements =
      measure(features, so3::exp(mean.segment<3>(3)), mean.segment<3>(0),
              options_.clusters.window_radius_px);
  bool any_well_tracked = false;
  for (const ClusterMeasurement& m : measurements) {
    mean = ekf.platform_mean();
    const LandmarkId id = static_cast<LandmarkId>(m.cluster);
    Matrix3d J_position, J_rotation, J_point;
    const Vector3d predicted =
        models::relative_point_observe(mean.segment<3>(0), mean.segment<3>(3),
                                       ekf.landmark_mean(id), &J_position, &J_rotation, &J_point);
    LinearizedObservation observation;
    observation.innovation = m.pose.translation - predicted;
    observation.H = {{0, 0, J_position}, {0, 3, J_rotation}, {0, ekf.landmark(id).offset, J_point}};
    observation.R = m.pose.covariance.topLeftCorner<3, 3>() +
                    std::pow(options_.measurement_floor_m, 2) * Matrix3d::Identity();
    if (ekf.update_gated(std::move(observation), gate_probability_)) {
      ++result_.updates;
      measured_index_[m.cluster].push_back(result_.frames.size());
      out.measured = true;
      out.matches += m.pose.inlier_count;
      ++out.clusters_measured;
      any_well_tracked |= m.well_tracked;
    } else {
      ++result_.rejected_updates;
    }
  }
  swing_from_filter(out);
  if (!any_well_tracked) {
    mean = ekf.platform_mean();
    const Matrix3d orientation = so3::exp(mean.segment<3>(3));
    if (add_cluster(frame.index, features, orientation)) {
      // The cluster frame is the current camera frame: its origin is the camera position
      // (inverse of eq. 4 at z = 0; the Jacobian selects o_c, no measurement noise).
      Eigen::MatrixXd G = Eigen::MatrixXd::Zero(3, models::swing_state::kDim);
      G.leftCols<3>().setIdentity();
      ekf.add_landmark(clusters_.back().id, mean.segment<3>(0), G, Matrix3d::Identity(),
                       1e-12 * Matrix3d::Identity());
    }
  }
}

SwingSlamResult SwingSlamRunner::run() {
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  const std::clock_t cpu_start = std::clock();
  gate_probability_ = options_.gate_probability;
  for (const std::string& w : sequence_.warnings) warn(w);
  const int total = options_.max_frames > 0
                        ? std::min(options_.max_frames, static_cast<int>(sequence_.frames.size()))
                        : static_cast<int>(sequence_.frames.size());
  for (int i = 0; i < total; ++i) {
    const SwingSequenceFrame& frame = sequence_.frames[static_cast<std::size_t>(i)];
    SwingFrameResult out;
    out.frame = frame.index;
    out.time = frame.time;
    if (!ekf_) {
      calibration_frame(frame, out);
      out.landmarks = static_cast<int>(clusters_.size());
      result_.frames.push_back(out);
      if (world_defined_ && calibration_done(out)) {
        if (!finish_calibration()) break;
      }
    } else {
      const double dt = frame.time - result_.frames.back().time;
      filter_frame(frame, dt, out);
      out.landmarks = static_cast<int>(clusters_.size());
      result_.frames.push_back(out);
    }
    if (options_.progress) options_.progress(i + 1, total);
  }
  if (!world_defined_) {
    result_.failure = "no frame had enough features to define the world and the first cluster";
  } else if (!result_.calibrated && result_.failure.empty()) {
    warn("the sequence ended during the calibration swing: fitting the axis to the poses so far");
    finish_calibration();
  }
  if (ekf_) {
    const Eigen::VectorXd mean = ekf_->platform_mean();
    result_.centre = mean.segment<3>(6);
    result_.inclination = mean(9);
    result_.azimuth = mean(10);
    result_.swing_rate = mean(11);
    result_.axis_covariance = ekf_->covariance_block(6, 6, 5, 5);
    result_.axis = models::swing_axis_direction(result_.inclination, result_.azimuth);
  }
  for (std::size_t k = 0; k < clusters_.size(); ++k) {
    const FeatureCluster& cluster = clusters_[k];
    SwingLandmarkResult landmark;
    landmark.id = cluster.id;
    landmark.created_frame = cluster.created_frame;
    landmark.origin = cluster_origin(k);
    landmark.origin_covariance =
        ekf_ ? Matrix3d(ekf_->landmark_covariance(cluster.id)) : origin_covariances_[k];
    landmark.orientation = cluster.orientation;
    for (const Vector3d& p : cluster.points) {
      landmark.world_features.push_back(landmark.origin + cluster.orientation * p);
    }
    landmark.features_at_creation = cluster.features_at_creation;
    landmark.features_dropped = cluster.features_dropped;
    landmark.measurements = static_cast<int>(measured_index_[k].size());
    for (const std::size_t i : measured_index_[k]) {
      if (i >= result_.frames.size() || created_index_[k] >= result_.frames.size()) continue;
      // Wrapped to [-180, 180] deg: a cluster measured again after a full revolution (a
      // loop closure) is as far from its keyframe as the wrapped angle, not 360 deg more.
      const double difference =
          std::remainder(result_.frames[i].swing_rad - result_.frames[created_index_[k]].swing_rad,
                         2.0 * std::numbers::pi);
      landmark.tracked_span_rad = std::max(landmark.tracked_span_rad, std::abs(difference));
    }
    result_.landmarks.push_back(std::move(landmark));
  }
  result_.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  result_.cpu_seconds = static_cast<double>(std::clock() - cpu_start) / CLOCKS_PER_SEC;
  return std::move(result_);
}

}  // namespace

SwingSlamResult run_swing_slam(const SwingSequence& sequence, const SwingSlamOptions& options) {
  return SwingSlamRunner(sequence, options).run();
}

}  // namespace ekfslam::pipelines::swing
