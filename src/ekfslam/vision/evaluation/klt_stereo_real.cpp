#include "ekfslam/vision/evaluation/klt_stereo_real.hpp"

#include <fmt/format.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <opencv2/video/tracking.hpp>
#include <stdexcept>

#include "ekfslam/vision/evaluation/stereo_datasets.hpp"
#include "ekfslam/vision/triangulation.hpp"

namespace ekfslam::vision {
namespace {

double median(std::vector<double> values) {
  if (values.empty()) return 0.0;
  const auto mid = values.begin() + static_cast<std::ptrdiff_t>(values.size() / 2);
  std::nth_element(values.begin(), mid, values.end());
  return *mid;
}

std::vector<cv::Point2f> window_centres(const cv::Mat& grey, const ShiTomasiParams& params) {
  std::vector<cv::Point2f> points;
  for (const Corner& corner : detect_shi_tomasi(grey, params)) {
    points.emplace_back(static_cast<float>(corner.x), static_cast<float>(corner.y));
  }
  return points;
}

// A ray of a distorted camera through `pixel` in the world, with
// d(direction)/d(pixel): the undistortion's Jacobian is the inverse of the
// distortion's at the undistorted point.
Ray camera_ray(const PinholeCamera& camera, const Eigen::Isometry3d& T_world_camera,
               const Eigen::Vector2d& pixel, Eigen::Matrix<double, 3, 2>* J_direction_pixel) {
  const Eigen::Vector3d normalized = camera.unproject(pixel);
  Eigen::Matrix2d J_distort;
  camera.distort(normalized.head<2>(), &J_distort);
  const Eigen::Matrix2d J_normalized_pixel =
      J_distort.inverse() * Eigen::Vector2d(1.0 / camera.fx(), 1.0 / camera.fy()).asDiagonal();
  Ray ray;
  ray.origin = T_world_camera.translation();
  ray.direction = T_world_camera.linear() * normalized;
  *J_direction_pixel = T_world_camera.linear().leftCols<2>() * J_normalized_pixel;
  return ray;
}

struct LandmarkSamples {
  std::vector<Eigen::Vector3d> positions;
  std::vector<Eigen::Matrix3d> covariances;
  std::vector<double> depths;
};

std::vector<cv::Point2f> opencv_track(const cv::Mat& from, const cv::Mat& to,
                                      const std::vector<cv::Point2f>& points,
                                      const KltOptions& klt, std::vector<unsigned char>& status) {
  std::vector<cv::Point2f> out = points;
  std::vector<float> error;
  const cv::TermCriteria criteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS,
                                  klt.max_iterations, klt.epsilon);
  const int side = 2 * klt.half_window + 1;
  cv::calcOpticalFlowPyrLK(from, to, points, out, status, error, cv::Size(side, side),
                           klt.pyramid_levels, criteria, cv::OPTFLOW_USE_INITIAL_FLOW);
  return out;
}

double distance(const cv::Point2f& a, const cv::Point2f& b) {
  return std::hypot(static_cast<double>(a.x - b.x), static_cast<double>(a.y - b.y));
}

}  // namespace

TriangulationSpreadFigures euroc_triangulation_spread(const EurocStereoSequence& sequence,
                                                      const RealKltOptions& options) {
  if (!sequence.groundtruth) {
    throw std::runtime_error(
        fmt::format("{}: the spread needs the Vicon ground truth", sequence.directory.string()));
  }
  if (sequence.frames.size() < 3) {
    throw std::runtime_error(fmt::format("{}: {} frames, need at least 3",
                                         sequence.directory.string(), sequence.frames.size()));
  }
  KltOptions klt = options.klt;
  klt.forward_backward = true;
  klt.max_forward_backward_error = options.round_trip_px;
  const KltTracker tracker(klt);
  const Eigen::Matrix2d pixel_covariance =
      Eigen::Matrix2d::Identity() * options.pixel_sigma * options.pixel_sigma;
  // Right camera in the left camera's frame: p_right = R p_left + t.
  Eigen::Isometry3d T_left_right = Eigen::Isometry3d::Identity();
  T_left_right.linear() = sequence.rig.R_right_left.transpose();
  T_left_right.translation() = -sequence.rig.R_right_left.transpose() * sequence.rig.t_right_left;

  const cv::Mat first_left = read_gray_image(sequence.frames.front().left_image);
  const KltPyramid first_pyramid = tracker.make_pyramid(first_left);
  const std::vector<cv::Point2f> windows = window_centres(first_left, options.windows);
  std::vector<cv::Point2f> last_left = windows;
  std::vector<bool> alive(windows.size(), true);
  std::vector<LandmarkSamples> samples(windows.size());
  std::vector<double> segments;

  for (const EurocStereoFrame& frame : sequence.frames) {
    const cv::Mat left = read_gray_image(frame.left_image);
    const cv::Mat right = read_gray_image(frame.right_image);
    const KltPyramid left_pyramid = tracker.make_pyramid(left);
    const KltPyramid right_pyramid = tracker.make_pyramid(right);
    // Over time from the first image (no drift), started where the last frame ended.
    const std::vector<Track> temporal =
        tracker.track(first_pyramid, left_pyramid, windows, &last_left);
    std::vector<cv::Point2f> left_points;
    std::vector<std::size_t> ids;
    for (std::size_t i = 0; i < windows.size(); ++i) {
      if (!alive[i]) continue;
      if (!temporal[i].ok()) {
        alive[i] = false;
        continue;
      }
      last_left[i] = temporal[i].point;
      left_points.push_back(temporal[i].point);
      ids.push_back(i);
    }
    const std::vector<Track> stereo = tracker.track(left_pyramid, right_pyramid, left_points);
    const Eigen::Isometry3d T_world_left =
        pose_at(*sequence.groundtruth, frame.time, sequence.directory.string()) *
        sequence.cam0.T_body_camera;
    const Eigen::Isometry3d T_world_right = T_world_left * T_left_right;
    for (std::size_t k = 0; k < ids.size(); ++k) {
      if (!stereo[k].ok()) continue;
      Eigen::Matrix<double, 3, 2> J_left, J_right;
      const Ray left_ray =
          camera_ray(sequence.cam0.camera, T_world_left,
                     Eigen::Vector2d(left_points[k].x, left_points[k].y), &J_left);
      const Ray right_ray =
          camera_ray(sequence.cam1.camera, T_world_right,
                     Eigen::Vector2d(stereo[k].point.x, stereo[k].point.y), &J_right);
      const MidpointTriangulation tri = triangulate_midpoint(left_ray, right_ray);
      if (!tri.in_front || tri.near_parallel) continue;
      const Eigen::Matrix3d covariance = midpoint_covariance(
          midpoint_pixel_jacobian(tri, J_left, J_right), pixel_covariance, pixel_covariance);
      LandmarkSamples& landmark = samples[ids[k]];
      landmark.positions.push_back(tri.midpoint);
      landmark.covariances.push_back(covariance);
      landmark.depths.push_back((tri.midpoint - left_ray.origin).norm());
      segments.push_back(tri.segment_length * 1e3);
    }
  }

  TriangulationSpreadFigures figures;
  figures.frames = static_cast<int>(sequence.frames.size());
  figures.windows = static_cast<int>(windows.size());
  figures.model_pixel_sigma = options.pixel_sigma;
  figures.median_segment_mm = median(segments);
  std::vector<double> frame_counts, depths, spread_depth, predicted_depth, spread_lateral,
      predicted_lateral;
  double nees_sum = 0.0;
  int nees_count = 0;
  for (const LandmarkSamples& landmark : samples) {
    const auto n = static_cast<int>(landmark.positions.size());
    if (n < std::max(options.min_frames, 3)) continue;
    ++figures.landmarks;
    frame_counts.push_back(n);
    depths.push_back(median(landmark.depths));
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    Eigen::Matrix3d predicted = Eigen::Matrix3d::Zero();
    for (int i = 0; i < n; ++i) {
      mean += landmark.positions[static_cast<std::size_t>(i)];
      predicted += landmark.covariances[static_cast<std::size_t>(i)];
    }
    mean /= n;
    predicted /= n;
    Eigen::Matrix3d sample = Eigen::Matrix3d::Zero();
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector3d e = landmark.positions[static_cast<std::size_t>(i)] - mean;
      sample += e * e.transpose();
      nees_sum += e.dot(landmark.covariances[static_cast<std::size_t>(i)].ldlt().solve(e)) * n /
                  (n - 1.0);
      ++nees_count;
    }
    sample /= (n - 1.0);
    // Along the predicted major axis (the depth direction) and in the plane across it.
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(predicted);
    const Eigen::Vector3d major = eigen.eigenvectors().col(2);
    predicted_depth.push_back(std::sqrt(eigen.eigenvalues()(2)) * 1e3);
    spread_depth.push_back(std::sqrt(major.dot(sample * major)) * 1e3);
    const double predicted_across = 0.5 * (eigen.eigenvalues()(0) + eigen.eigenvalues()(1));
    const double sample_across = 0.5 * (sample.trace() - major.dot(sample * major));
    predicted_lateral.push_back(std::sqrt(predicted_across) * 1e3);
    spread_lateral.push_back(std::sqrt(std::max(sample_across, 0.0)) * 1e3);
  }
  if (figures.landmarks == 0) {
    throw std::runtime_error(fmt::format("{}: no window triangulated in {} frames",
                                         sequence.directory.string(), options.min_frames));
  }
  figures.median_frames_per_landmark = median(frame_counts);
  figures.median_depth_m = median(depths);
  figures.median_spread_depth_mm = median(spread_depth);
  figures.median_predicted_depth_mm = median(predicted_depth);
  figures.median_spread_lateral_mm = median(spread_lateral);
  figures.median_predicted_lateral_mm = median(predicted_lateral);
  figures.nees_mean = nees_sum / nees_count;
  figures.fitted_pixel_sigma = options.pixel_sigma * std::sqrt(figures.nees_mean / 3.0);
  figures.fitted_pixel_sigma_depth =
      options.pixel_sigma * figures.median_spread_depth_mm / figures.median_predicted_depth_mm;
  figures.fitted_pixel_sigma_lateral =
      options.pixel_sigma * figures.median_spread_lateral_mm / figures.median_predicted_lateral_mm;
  return figures;
}

std::vector<TrackerSurvivalFigures> track_survival(const StereoSequence& sequence,
                                                   const RealKltOptions& options) {
  if (sequence.frame_count < 11) {
    throw std::runtime_error(
        fmt::format("{}: {} frames, need at least 11", sequence.name, sequence.frame_count));
  }
  KltOptions klt = options.klt;
  klt.forward_backward = true;
  klt.max_forward_backward_error = options.round_trip_px;
  const KltTracker tracker(klt);

  TrackerSurvivalFigures ours, opencv;
  ours.tracker = "ekfslam affine KLT";
  opencv.tracker = "cv::calcOpticalFlowPyrLK";
  std::vector<cv::Mat> lefts, rights;
  for (std::size_t k = 0; k < sequence.frame_count; ++k) {
    auto [left, right] = sequence.load(k);
    lefts.push_back(left);
    rights.push_back(right);
  }
  const std::vector<cv::Point2f> windows = window_centres(lefts.front(), options.windows);
  ours.windows = opencv.windows = static_cast<int>(windows.size());
  const int last_step = static_cast<int>(sequence.frame_count) - 1;
  ours.last_step = opencv.last_step = last_step;

  // Over time, frame to frame: a window dies at its first failed step.
  {
    std::vector<cv::Point2f> ours_points = windows, cv_points = windows;
    std::vector<bool> ours_alive(windows.size(), true), cv_alive(windows.size(), true);
    KltPyramid previous = tracker.make_pyramid(lefts.front());
    for (int step = 1; step <= last_step; ++step) {
      const auto k = static_cast<std::size_t>(step);
      const KltPyramid current = tracker.make_pyramid(lefts[k]);
      const std::vector<Track> tracks = tracker.track(previous, current, ours_points);
      for (std::size_t i = 0; i < windows.size(); ++i) {
        if (!ours_alive[i]) continue;
        if (tracks[i].ok()) {
          ours_points[i] = tracks[i].point;
        } else {
          ours_alive[i] = false;
        }
      }
      std::vector<unsigned char> forward, backward;
      const std::vector<cv::Point2f> next = opencv_track(lefts[k - 1], lefts[k], cv_points, klt,
                                                         forward);
      const std::vector<cv::Point2f> back = opencv_track(lefts[k], lefts[k - 1], next, klt,
                                                         backward);
      const cv::Rect image(0, 0, lefts[k].cols, lefts[k].rows);
      for (std::size_t i = 0; i < windows.size(); ++i) {
        if (!cv_alive[i]) continue;
        if (forward[i] && backward[i] && image.contains(next[i]) &&
            distance(back[i], cv_points[i]) <= options.round_trip_px) {
          cv_points[i] = next[i];
        } else {
          cv_alive[i] = false;
        }
      }
      previous = current;
      if (step == 10 || step == last_step) {
        const auto share = [&](const std::vector<bool>& alive) {
          return static_cast<double>(std::count(alive.begin(), alive.end(), true)) /
                 static_cast<double>(std::max<std::size_t>(windows.size(), 1));
        };
        (step == 10 ? ours.survival_10 : ours.survival_last) = share(ours_alive);
        (step == 10 ? opencv.survival_10 : opencv.survival_last) = share(cv_alive);
      }
    }
  }

  // Left to right in every frame, cross-checked by the round trip; the row
  // difference of a rectified pair is the truth for the correspondence's row.
  int ours_pass = 0, cv_pass = 0, ours_epipolar = 0, cv_epipolar = 0, tried = 0;
  std::vector<double> ours_rows, cv_rows;
  for (std::size_t k = 0; k < sequence.frame_count; ++k) {
    const std::vector<cv::Point2f> points = window_centres(lefts[k], options.windows);
    tried += static_cast<int>(points.size());
    const std::vector<Track> tracks = tracker.track(tracker.make_pyramid(lefts[k]),
                                                    tracker.make_pyramid(rights[k]), points);
    for (std::size_t i = 0; i < points.size(); ++i) {
      if (!tracks[i].ok()) {
        ++ours.stereo_failures[to_string(tracks[i].status)];
        continue;
      }
      ++ours_pass;
      const double row = std::abs(static_cast<double>(tracks[i].point.y - points[i].y));
      ours_rows.push_back(row);
      if (row < 1.0) ++ours_epipolar;
    }
    std::vector<unsigned char> forward, backward;
    const std::vector<cv::Point2f> right = opencv_track(lefts[k], rights[k], points, klt, forward);
    const std::vector<cv::Point2f> back = opencv_track(rights[k], lefts[k], right, klt, backward);
    for (std::size_t i = 0; i < points.size(); ++i) {
      if (!forward[i] || !backward[i]) {
        ++opencv.stereo_failures["lost"];
        continue;
      }
      if (distance(back[i], points[i]) > options.round_trip_px) {
        ++opencv.stereo_failures["round trip"];
        continue;
      }
      ++cv_pass;
      const double row = std::abs(static_cast<double>(right[i].y - points[i].y));
      cv_rows.push_back(row);
      if (row < 1.0) ++cv_epipolar;
    }
  }
  const auto fill = [tried](TrackerSurvivalFigures& f, int pass, int epipolar,
                            std::vector<double> rows) {
    f.stereo_windows = tried;
    f.cross_check_pass = tried > 0 ? static_cast<double>(pass) / tried : 0.0;
    f.epipolar_share = pass > 0 ? static_cast<double>(epipolar) / pass : 0.0;
    f.median_row_error_px = median(std::move(rows));
  };
  fill(ours, ours_pass, ours_epipolar, std::move(ours_rows));
  fill(opencv, cv_pass, cv_epipolar, std::move(cv_rows));
  return {ours, opencv};
}

}  // namespace ekfslam::vision
