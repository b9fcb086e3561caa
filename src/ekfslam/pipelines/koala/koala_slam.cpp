#include "ekfslam/pipelines/koala/koala_slam.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <stdexcept>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/core/chi_square.hpp"
#include "ekfslam/models/planar_robot_point_3d.hpp"

namespace ekfslam::pipelines {
namespace {

using Clock = std::chrono::steady_clock;

// CPU time of the calling thread: the pipeline's cost on one core, independent of what
// else the machine runs.
double thread_cpu_seconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

// A (2r+1)^2 crop centred on integer pixel (cx, cy), replicating the image edge.
cv::Mat crop_window(const cv::Mat& image, int cx, int cy, int r) {
  const int side = 2 * r + 1;
  const cv::Rect wanted(cx - r, cy - r, side, side);
  const cv::Rect inside = wanted & cv::Rect(0, 0, image.cols, image.rows);
  if (inside == wanted) return image(wanted).clone();
  cv::Mat out;
  if (inside.area() == 0) {
    out = cv::Mat(side, side, image.type(), cv::Scalar(0));
    return out;
  }
  cv::copyMakeBorder(image(inside), out, inside.y - wanted.y,
                     wanted.y + side - inside.y - inside.height, inside.x - wanted.x,
                     wanted.x + side - inside.x - inside.width, cv::BORDER_REPLICATE);
  return out;
}

Eigen::Matrix2d rotation_2d(double angle) {
  Eigen::Matrix2d R;
  R << std::cos(angle), -std::sin(angle), std::sin(angle), std::cos(angle);
  return R;
}

cv::Point2f to_cv(const Eigen::Vector2d& p) {
  return {static_cast<float>(p.x()), static_cast<float>(p.y())};
}
Eigen::Vector2d to_eigen(const cv::Point2f& p) {
  return {static_cast<double>(p.x), static_cast<double>(p.y)};
}

bool inside_image(const Eigen::Vector2d& p, const cv::Mat& image, double border) {
  return p.allFinite() && p.x() >= border && p.y() >= border && p.x() <= image.cols - 1 - border &&
         p.y() <= image.rows - 1 - border;
}

// Mean squared image derivative along unit direction e over the (2h+1)^2 window at p.
double directional_texture(const vision::KltPyramid& pyramid, const Eigen::Vector2d& p,
                           const Eigen::Vector2d& e, int h) {
  const int b = pyramid.border();
  const int cx = static_cast<int>(std::lround(p.x())) + b;
  const int cy = static_cast<int>(std::lround(p.y())) + b;
  const cv::Mat& gx = pyramid.gradient_x(0);
  const cv::Mat& gy = pyramid.gradient_y(0);
  double sum = 0.0;
  for (int y = cy - h; y <= cy + h; ++y) {
    const float* rx = gx.ptr<float>(y);
    const float* ry = gy.ptr<float>(y);
    for (int x = cx - h; x <= cx + h; ++x) {
      const double d = e.x() * static_cast<double>(rx[x]) + e.y() * static_cast<double>(ry[x]);
      sum += d * d;
    }
  }
  return sum / ((2 * h + 1) * (2 * h + 1));
}

}  // namespace

vision::KltOptions KoalaSlamConfig::default_stereo_klt() {
  vision::KltOptions o;
  o.half_window = 7;
  o.affine_half_window = 7;
  o.pyramid_levels = 3;
  o.affine = true;
  o.photometric = true;
  o.max_dissimilarity = 0.25;
  o.forward_backward = true;
  o.max_forward_backward_error = 0.3;
  return o;
}

vision::KltOptions KoalaSlamConfig::default_track_klt() {
  vision::KltOptions o;
  o.half_window = 7;
  o.affine_half_window = 9;
  o.pyramid_levels = 1;
  o.affine = true;
  o.photometric = true;
  o.max_dissimilarity = 0.3;
  o.forward_backward = false;
  return o;
}

vision::KltOptions KoalaSlamConfig::default_centre_klt() {
  vision::KltOptions o;
  o.half_window = 4;
  o.pyramid_levels = 1;
  o.affine = false;
  o.photometric = true;
  o.max_dissimilarity = 0.35;
  o.forward_backward = false;
  return o;
}

struct KoalaSlam::Landmark {
  LandmarkId id = 0;
  vision::KltPyramid window;           // the stored window (template crop) as a pyramid
  Eigen::Vector3d first_camera_world;  // where it was first seen from (estimate)
  double first_distance = 0.0;
  std::optional<Eigen::Vector3d> truth;
  int observations = 0;
  std::size_t first_step = 0;
};

KoalaSlam::KoalaSlam(const vision::ActiveHead& head, const KoalaSlamConfig& config,
                     const Eigen::Vector3d& initial_pose)
    : head_(head),
      config_(config),
      filter_(3),
      stereo_tracker_(config.stereo_klt),
      track_tracker_(config.track_klt),
      centre_tracker_(config.centre_klt) {
  if (!initial_pose.allFinite() || !(config.pixel_sigma > 0.0) ||
      !(config.reobservation_pixel_sigma > 0.0) || config.template_radius < 8) {
    throw std::invalid_argument("KoalaSlam: bad initial pose or configuration");
  }
  filter_.set_platform(initial_pose, config.initial_sigma.cwiseAbs2().asDiagonal().toDenseMatrix());
}

KoalaSlam::~KoalaSlam() = default;

void KoalaSlam::predict(const Eigen::Vector2d& arc) {
  const Eigen::Vector3d pose = filter_.platform_mean();
  Eigen::Matrix3d F;
  Eigen::Matrix<double, 3, 2> G;
  const Eigen::Vector3d next = config_.motion_model.predict(pose, arc, &F, &G);
  Eigen::Matrix2d control = config_.odometry_noise.covariance(arc);
  control(1, 1) += std::pow(config_.heading_std_per_metre * arc(0), 2);
  filter_.predict(next, F, G * control * G.transpose());
}

KoalaStepStats KoalaSlam::process(const KoalaStepInput& input, const TruthFunction& truth) {
  const auto start = Clock::now();
  const double cpu_start = thread_cpu_seconds();
  KoalaStepStats stats;
  predict(input.odometry_arc);
  for (std::size_t v = 0; v < input.views.size(); ++v) {
    process_view(v, input.views[v], truth, stats);
  }
  ++step_;
  stats.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  stats.cpu_seconds = thread_cpu_seconds() - cpu_start;
  return stats;
}

void KoalaSlam::process_view(std::size_t view_index, const KoalaView& view,
                             const TruthFunction& truth, KoalaStepStats& stats) {
  if (view.left.empty() || view.right.empty() || view.left.type() != CV_8U ||
      view.right.type() != CV_8U || view.left.size() != view.right.size()) {
    throw std::invalid_argument("KoalaSlam: views need two 8-bit grey images of one size");
  }
  using vision::HeadCamera;
  const vision::CameraPose left_pose = head_.camera_pose(HeadCamera::kLeft, view.angles);
  const vision::CameraPose right_pose = head_.camera_pose(HeadCamera::kRight, view.angles);
  const vision::KltPyramid left_pyramid = stereo_tracker_.make_pyramid(view.left);
  const vision::KltPyramid right_pyramid = stereo_tracker_.make_pyramid(view.right);
  const int r = config_.template_radius;
  const double border = config_.image_border;

  // --- Re-observation of known landmarks -------------------------------------------
  Eigen::Vector3d pose = filter_.platform_mean();
  const Eigen::Matrix2d R_pose = rotation_2d(pose(2));
  const Eigen::Vector3d camera_world(pose(0) + (R_pose * left_pose.centre.head<2>())(0),
                                     pose(1) + (R_pose * left_pose.centre.head<2>())(1),
                                     left_pose.centre.z());
  struct Attempt {
    Landmark* landmark;
    Eigen::Vector3d z_predicted;
    Eigen::Vector2d left_predicted;
    Eigen::Vector2d right_predicted;
    Eigen::Vector2d left_tracked;
  };
  std::vector<Attempt> attempts;
  std::vector<Eigen::Vector2d> occupied;  // predicted pixels of landmarks in view
  for (const auto& landmark : landmarks_) {
    const Eigen::Vector3d mean = filter_.landmark_mean(landmark->id);
    const Eigen::Vector3d z = models::planar_point_observe(pose, mean);
    const Eigen::Vector2d left_pixel = head_.project(HeadCamera::kLeft, left_pose, z);
    if (!inside_image(left_pixel, view.left, border)) continue;
    occupied.push_back(left_pixel);
    const Eigen::Vector3d now = mean - camera_world;
    const Eigen::Vector3d first = mean - landmark->first_camera_world;
    const double angle = std::acos(std::clamp(now.normalized().dot(first.normalized()), -1.0, 1.0));
    const double scale = now.norm() / landmark->first_distance;
    if (angle > config_.max_view_angle || scale > config_.max_scale_change ||
        scale < 1.0 / config_.max_scale_change) {
      continue;
    }
    const Eigen::Vector2d right_pixel = head_.project(HeadCamera::kRight, right_pose, z);
    if (!inside_image(right_pixel, view.right, border)) continue;
    ++stats.predicted_visible;
    // Track the stored window into a crop of the current image around the prediction.
    const int cx = static_cast<int>(std::lround(left_pixel.x()));
    const int cy = static_cast<int>(std::lround(left_pixel.y()));
    const vision::KltPyramid current =
        track_tracker_.make_pyramid(crop_window(view.left, cx, cy, r));
    const std::vector<cv::Point2f> centre{
        cv::Point2f(static_cast<float>(r), static_cast<float>(r))};
    const std::vector<cv::Point2f> guess{to_cv(left_pixel - Eigen::Vector2d(cx - r, cy - r))};
    const vision::Track track = track_tracker_.track(landmark->window, current, centre, &guess)[0];
    if (!track.ok()) continue;
    const Eigen::Vector2d tracked = to_eigen(track.point) + Eigen::Vector2d(cx - r, cy - r);
    if ((tracked - left_pixel).norm() > r / 2.0 || !inside_image(tracked, view.left, border)) {
      continue;
    }
    ++stats.tracked;
    attempts.push_back({landmark.get(), z, left_pixel, right_pixel, tracked});
  }

  // Left -> right for the re-observations, started at the predicted disparity.
  std::vector<LinearizedObservation> accepted;
  std::vector<Landmark*> accepted_landmarks;
  if (!attempts.empty()) {
    std::vector<cv::Point2f> points, guesses;
    for (const Attempt& a : attempts) {
      points.push_back(to_cv(a.left_tracked));
      guesses.push_back(to_cv(a.right_predicted + (a.left_tracked - a.left_predicted)));
    }
    const std::vector<vision::Track> stereo =
        stereo_tracker_.track(left_pyramid, right_pyramid, points, &guesses);
    const double gate = chi_square_quantile(config_.gate_probability, 3);
    for (std::size_t i = 0; i < attempts.size(); ++i) {
      if (!stereo[i].ok()) continue;
      const vision::HeadTriangulation t =
          head_.triangulate(view.angles, attempts[i].left_tracked, to_eigen(stereo[i].point),
                            config_.reobservation_pixel_sigma);
      if (!t.midpoint.in_front || t.midpoint.near_parallel ||
          t.midpoint.segment_length > config_.max_ray_miss) {
        continue;
      }
      const LandmarkSlot& slot = filter_.landmark(attempts[i].landmark->id);
      Eigen::Matrix3d J_pose, J_landmark;
      models::planar_point_observe(pose, filter_.landmark_mean(slot.id), &J_pose, &J_landmark);
      LinearizedObservation obs;
      obs.innovation = t.point - attempts[i].z_predicted;
      obs.H = {{0, 0, J_pose}, {0, slot.offset, J_landmark}};
      obs.R = t.covariance;
      if (filter_.mahalanobis_squared(obs) > gate) {
        ++stats.gated_out;
        continue;
      }
      accepted.push_back(std::move(obs));
      accepted_landmarks.push_back(attempts[i].landmark);
    }
  }
  if (!accepted.empty()) {
    // Step 7: one stacked update for the view.
    filter_.update(stack_observations(accepted));
    filter_.set_mean_entry(2, wrap_angle(filter_.platform_mean()(2)));
    for (Landmark* l : accepted_landmarks) ++l->observations;
    stats.reobserved += static_cast<int>(accepted.size());
  }

  // --- New windows (Steps 3-6) -------------------------------------------------------
  const int wanted = std::min(config_.max_new_per_view, config_.target_landmarks_per_view -
                                                            static_cast<int>(accepted.size()));
  if (landmarks_.size() >= config_.max_landmarks || wanted <= 0) return;
  pose = filter_.platform_mean();
  std::vector<vision::Corner> corners = vision::detect_shi_tomasi(view.left, config_.corners);
  std::vector<cv::Point2f> points;
  const double spacing = config_.corners.min_distance;
  for (const vision::Corner& c : corners) {
    if (static_cast<int>(points.size()) >= wanted) break;
    const Eigen::Vector2d p(c.x, c.y);
    bool free = true;
    for (const Eigen::Vector2d& q : occupied) {
      if ((p - q).squaredNorm() < spacing * spacing) {
        free = false;
        break;
      }
    }
    if (!free) continue;
    // The epipolar direction: how the right image of the left ray moves with depth,
    // transferred to the left image (the two views are nearly parallel).
    const vision::Ray ray = head_.pixel_ray(HeadCamera::kLeft, left_pose, p);
    const Eigen::Vector2d near = head_.project(HeadCamera::kRight, right_pose,
                                               ray.origin + 0.5 * ray.direction.normalized());
    const Eigen::Vector2d far = head_.project(HeadCamera::kRight, right_pose,
                                              ray.origin + 3.0 * ray.direction.normalized());
    if (!near.allFinite() || !far.allFinite() || (near - far).norm() < 1e-6) continue;
    if (directional_texture(left_pyramid, p, (near - far).normalized(),
                            config_.stereo_klt.half_window) < config_.min_epipolar_texture) {
      ++stats.epipolar_texture_low;
      continue;
    }
    points.push_back(to_cv(p));
    occupied.push_back(p);
  }
  stats.candidates += static_cast<int>(points.size());
  if (points.empty()) return;
  // Left -> right from the head geometry: the KLT started at the left ray's point at each
  // of a few depths seen by the right camera. Along the epipolar line the floor grid and
  // the textures repeat, so different starts can converge to different matches: a window
  // is kept only when every start that converged agrees (within 1 px) with the first.
  std::vector<vision::Track> stereo(points.size());
  std::vector<bool> converged(points.size(), false), ambiguous(points.size(), false);
  for (const double depth : config_.guess_depths) {
    std::vector<cv::Point2f> guesses(points.size());
    for (std::size_t i = 0; i < points.size(); ++i) {
      const vision::Ray ray = head_.pixel_ray(HeadCamera::kLeft, left_pose, to_eigen(points[i]));
      const Eigen::Vector2d guess = head_.project(HeadCamera::kRight, right_pose,
                                                  ray.origin + depth * ray.direction.normalized());
      guesses[i] = guess.allFinite() ? to_cv(guess) : points[i];
    }
    const std::vector<vision::Track> tracks =
        stereo_tracker_.track(left_pyramid, right_pyramid, points, &guesses);
    for (std::size_t i = 0; i < points.size(); ++i) {
      if (tracks[i].ok()) {
        if (!converged[i]) {
          stereo[i] = tracks[i];
          converged[i] = true;
        } else if (cv::norm(tracks[i].point - stereo[i].point) > 1.0) {
          ambiguous[i] = true;
        }
      } else if (!converged[i] && (stereo[i].status == vision::TrackStatus::kTracked ||
                                   tracks[i].status == vision::TrackStatus::kForwardBackward)) {
        stereo[i] = tracks[i];  // keep the most telling failure for the statistics
      }
    }
  }
  // Occlusion check: small windows at the centre and 5 px left, right, above and below it,
  // each started at the match shifted alike, must stay there. A window astride an
  // occluding edge (a floor line ending behind a box: a T-junction that moves along the
  // edge between the views) matches at one side's disparity; the other side's small
  // window then slides to its own. Run on crops around the window and the match.
  const int check_radius = 16;
  const std::vector<cv::Point2f> offsets{
      {0.0F, 0.0F}, {5.0F, 0.0F}, {-5.0F, 0.0F}, {0.0F, 5.0F}, {0.0F, -5.0F}};
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (!converged[i] || ambiguous[i]) continue;
    const int lx = static_cast<int>(std::lround(points[i].x));
    const int ly = static_cast<int>(std::lround(points[i].y));
    const int rx = static_cast<int>(std::lround(stereo[i].point.x));
    const int ry = static_cast<int>(std::lround(stereo[i].point.y));
    const vision::KltPyramid left_crop =
        centre_tracker_.make_pyramid(crop_window(view.left, lx, ly, check_radius));
    const vision::KltPyramid right_crop =
        centre_tracker_.make_pyramid(crop_window(view.right, rx, ry, check_radius));
    const cv::Point2f left_origin(static_cast<float>(lx - check_radius),
                                  static_cast<float>(ly - check_radius));
    const cv::Point2f right_origin(static_cast<float>(rx - check_radius),
                                   static_cast<float>(ry - check_radius));
    std::vector<cv::Point2f> from, start;
    for (const cv::Point2f& o : offsets) {
      from.push_back(points[i] + o - left_origin);
      start.push_back(stereo[i].point + o - right_origin);
    }
    const std::vector<vision::Track> checks =
        centre_tracker_.track(left_crop, right_crop, from, &start);
    for (std::size_t j = 0; j < checks.size(); ++j) {
      if (checks[j].ok() && cv::norm(checks[j].point - start[j]) > config_.centre_check_radius) {
        ++stats.centre_check_failed;
        ambiguous[i] = true;
        --stats.stereo_ambiguous;  // counted as an occlusion-check failure instead
        break;
      }
    }
  }
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (!converged[i] && stereo[i].ok()) stereo[i].status = vision::TrackStatus::kDiverged;
    if (ambiguous[i]) {
      ++stats.stereo_ambiguous;
      stereo[i].status = vision::TrackStatus::kDiverged;
    }
  }
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (!stereo[i].ok()) {
      if (stereo[i].status == vision::TrackStatus::kDissimilar) {
        ++stats.stereo_dissimilar;
      } else if (stereo[i].status == vision::TrackStatus::kForwardBackward) {
        ++stats.stereo_round_trip;
      } else if (!ambiguous[i]) {
        ++stats.stereo_other;
      }
      continue;
    }
    ++stats.cross_check_passed;
    const Eigen::Vector2d left_pixel = to_eigen(points[i]);
    const vision::HeadTriangulation t =
        head_.triangulate(view.angles, left_pixel, to_eigen(stereo[i].point), config_.pixel_sigma);
    if (!t.midpoint.in_front || t.midpoint.near_parallel ||
        t.midpoint.segment_length > config_.max_ray_miss) {
      ++stats.bad_triangulation;
      continue;
    }
    const double depth = (t.point - left_pose.centre).norm();
    if (depth < config_.min_depth || depth > config_.max_depth) {
      ++stats.bad_triangulation;
      continue;
    }
    if (landmarks_.size() >= config_.max_landmarks) break;
    Eigen::Matrix3d G_pose, G_z;
    const Eigen::Vector3d mean = models::planar_point_inverse(pose, t.point, &G_pose, &G_z);
    auto landmark = std::make_unique<Landmark>();
    landmark->id = next_id_++;
    const int cx = static_cast<int>(std::lround(left_pixel.x()));
    const int cy = static_cast<int>(std::lround(left_pixel.y()));
    landmark->window = track_tracker_.make_pyramid(crop_window(view.left, cx, cy, r));
    const Eigen::Matrix2d R_now = rotation_2d(pose(2));
    landmark->first_camera_world =
        Eigen::Vector3d(pose(0) + (R_now * left_pose.centre.head<2>())(0),
                        pose(1) + (R_now * left_pose.centre.head<2>())(1), left_pose.centre.z());
    landmark->first_distance = (mean - landmark->first_camera_world).norm();
    landmark->first_step = step_;
    if (truth) landmark->truth = truth(view_index, left_pixel);
    filter_.add_landmark(landmark->id, mean, G_pose, G_z, t.covariance);
    landmarks_.push_back(std::move(landmark));
    ++stats.initialised;
  }
}

std::vector<KoalaLandmarkEstimate> KoalaSlam::landmarks() const {
  std::vector<KoalaLandmarkEstimate> out;
  for (const auto& l : landmarks_) {
    KoalaLandmarkEstimate e;
    e.id = l->id;
    e.mean = filter_.landmark_mean(l->id);
    e.covariance = filter_.landmark_covariance(l->id);
    e.truth = l->truth;
    e.observations = l->observations;
    e.first_step = l->first_step;
    out.push_back(e);
  }
  return out;
}

KoalaResult run_koala_slam(
    KoalaSource& source, const vision::ActiveHead& head, const KoalaSlamConfig& config,
    const std::function<void(std::size_t, std::size_t, const KoalaStepStats&)>& progress) {
  KoalaResult result;
  KoalaSlam slam(head, config, source.initial_pose());
  result.waypoints = source.waypoints();
  result.times.push_back(0.0);
  result.poses.push_back(slam.pose());
  result.pose_covariances.push_back(slam.filter().platform_covariance());
  const bool has_truth = source.true_pose(0).has_value();
  if (has_truth) result.true_poses.push_back(source.initial_pose());
  const std::size_t count = source.step_count();
  for (std::size_t k = 0; k < count; ++k) {
    const KoalaStepInput input = source.step(k);
    const KoalaSlam::TruthFunction truth = [&source, k](std::size_t view,
                                                        const Eigen::Vector2d& pixel) {
      return source.surface_point(k, view, pixel);
    };
    const KoalaStepStats stats = slam.process(input, truth);
    result.steps.push_back(stats);
    result.pipeline_seconds += stats.seconds;
    result.pipeline_cpu_seconds += stats.cpu_seconds;
    result.motion_seconds += input.duration;
    result.times.push_back(result.motion_seconds);
    result.poses.push_back(slam.pose());
    result.pose_covariances.push_back(slam.filter().platform_covariance());
    if (has_truth) result.true_poses.push_back(*source.true_pose(k));
    if (progress) progress(k, count, stats);
  }
  result.landmarks = slam.landmarks();
  return result;
}

}  // namespace ekfslam::pipelines
