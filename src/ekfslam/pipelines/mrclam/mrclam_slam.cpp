#include "ekfslam/pipelines/mrclam/mrclam_slam.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <deque>
#include <cmath>
#include <iterator>
#include <memory>
#include <optional>
#include <stdexcept>
#include <unordered_map>

#include <Eigen/Cholesky>

#include "ekfslam/association/k_best.hpp"
#include "ekfslam/core/angles.hpp"
#include "ekfslam/core/chi_square.hpp"
#include "ekfslam/eval/alignment.hpp"
#include "ekfslam/eval/consistency.hpp"
#include "ekfslam/models/unicycle.hpp"
#include "ekfslam/pipelines/mrclam/mrclam_refinement.hpp"

namespace ekfslam::pipelines {

MrclamAssociation parse_mrclam_association(const std::string& name) {
  if (name == "known") return MrclamAssociation::kKnown;
  if (name == "nn") return MrclamAssociation::kNearestNeighbour;
  if (name == "jcbb") return MrclamAssociation::kJcbb;
  throw std::invalid_argument(fmt::format("unknown association '{}': use known, nn or jcbb", name));
}

std::string to_string(MrclamAssociation association) {
  switch (association) {
    case MrclamAssociation::kKnown: return "known";
    case MrclamAssociation::kNearestNeighbour: return "nn";
    case MrclamAssociation::kJcbb: return "jcbb";
  }
  return "?";
}

namespace {

// Odometry prediction with white velocity errors: a command held over dt contributes
// (v, omega) errors of variance density / dt, so the pose variance grows linearly in
// time however finely the odometry is sampled. The density follows the motion (alpha
// model), so a robot standing still gains (almost) no uncertainty.
//
// First-estimates Jacobians (Huang, Mourikis & Roumeliotis, IJRR 2010): when the last
// event corrected the pose, the heading column of F couples the new position to the
// pose *before* that correction (its first estimate), so that the linearised system
// keeps the unobservable global translation and rotation of EKF-SLAM unobservable.
// The process noise of one odometry interval (G: the motion's Jacobian in the command).
Eigen::Matrix3d odometry_process_noise(const Eigen::Matrix<double, 3, 2>& G, const Eigen::Vector2d& velocity, double dt,
                                       const MrclamNoiseModel& noise) {
  const Eigen::Vector2d variance = noise.odometry_noise_density(velocity) / dt;
  return G * variance.asDiagonal() * G.transpose();
}

void predict(RangeBearingSlam& slam, const Eigen::Vector2d& velocity, double dt, const MrclamNoiseModel& noise,
             std::optional<Eigen::Vector3d>& first_estimate) {
  if (dt <= 0.0) return;
  Eigen::Matrix3d F;
  Eigen::Matrix<double, 3, 2> G;
  const Eigen::Vector3d next = models::unicycle_predict(slam.pose(), velocity, dt, &F, &G);
  if (first_estimate) {
    F(0, 2) = -(next.y() - first_estimate->y());
    F(1, 2) = next.x() - first_estimate->x();
    first_estimate.reset();
  }
  slam.predict(next, F, odometry_process_noise(G, velocity, dt, noise));
}

// The robot's time line with the odometry shifted by its latency: a reading logged at
// t drives the robot from t + latency. Stable sort keeps odometry before a scan at
// equal times (the stream's order).
MrclamEventStream shifted_stream(const MrclamDataset& dataset, int robot, double latency) {
  MrclamEventStream stream = mrclam_event_stream(dataset, robot);
  if (latency != 0.0) {
    for (auto& e : stream.events) {
      if (e.kind == MrclamEvent::Kind::kOdometry) e.time += latency;
    }
    std::stable_sort(stream.events.begin(), stream.events.end(),
                     [](const MrclamEvent& a, const MrclamEvent& b) { return a.time < b.time; });
  }
  return stream;
}

struct EventStart {
  std::size_t first_event = 0;
  Eigen::Vector3d pose = Eigen::Vector3d::Zero();
};

EventStart find_start(const MrclamEventStream& stream, const PlanarPoseInterpolator& truth, int robot) {
  for (std::size_t i = 0; i < stream.events.size(); ++i) {
    if (const auto pose = truth.at(stream.events[i].time)) return {i, *pose};
  }
  throw std::runtime_error(fmt::format("MRCLAM robot {}: no event lies within the ground truth", robot));
}

// The id under which the camera's self-calibration (range scale error, bearing bias)
// sits in the filter, as a 2-entry block beside the landmarks.
constexpr LandmarkId kCameraCalibrationId = -1000;
constexpr LandmarkId kSeededLandmarkIdOffset = 1000;  // seeded landmarks: 1000 + subject
constexpr double kUnambiguousMargin = 4.6;  // Mahalanobis squared: likelihood ratio 10

// What one reading depends on: the pose, a landmark (a state block, or a fixed map
// point when landmark_offset < 0) and optionally the camera calibration block.
struct ReadingModel {
  Eigen::Index landmark_offset = -1;
  Eigen::Vector2d fixed_landmark = Eigen::Vector2d::Zero();
  Eigen::Index calibration_offset = -1;
};

// z = (r (1 + s), b + beta) with (r, b) the ideal range-bearing of the landmark and
// (s, beta) the calibration, linearised at `x` (a full state vector); the innovation
// is taken at `at` (usually the same vector; FEJ linearises elsewhere).
LinearizedObservation linearize_reading(const models::RangeBearingSensor& sensor, const ReadingModel& model,
                                        const Eigen::VectorXd& x, const Eigen::VectorXd& at,
                                        const Eigen::Vector2d& z, const Eigen::Matrix2d& R) {
  auto evaluate = [&](const Eigen::VectorXd& state, Eigen::Matrix<double, 2, 3>* J_pose, Eigen::Matrix2d* J_landmark,
                      Eigen::Matrix2d* J_calibration) {
    const Eigen::Vector3d pose = state.head<3>();
    const Eigen::Vector2d landmark =
        model.landmark_offset >= 0 ? Eigen::Vector2d(state.segment<2>(model.landmark_offset)) : model.fixed_landmark;
    Eigen::Vector2d h = sensor.observe(pose, landmark, J_pose, J_landmark);
    if (model.calibration_offset >= 0) {
      const double scale = 1.0 + state(model.calibration_offset);
      if (J_calibration != nullptr) *J_calibration = Eigen::Vector2d(h.x(), 1.0).asDiagonal();
      if (J_pose != nullptr) J_pose->row(0) *= scale;
      if (J_landmark != nullptr) J_landmark->row(0) *= scale;
      h.x() *= scale;
      h.y() += state(model.calibration_offset + 1);
    }
    return h;
  };
  Eigen::Matrix<double, 2, 3> J_pose;
  Eigen::Matrix2d J_landmark, J_calibration;
  evaluate(x, &J_pose, &J_landmark, &J_calibration);
  LinearizedObservation obs;
  obs.innovation = models::RangeBearingSensor::residual(z, evaluate(at, nullptr, nullptr, nullptr));
  obs.H = {{0, 0, J_pose}};
  if (model.landmark_offset >= 0) obs.H.push_back({0, model.landmark_offset, J_landmark});
  if (model.calibration_offset >= 0) obs.H.push_back({0, model.calibration_offset, J_calibration});
  obs.R = R;
  return obs;
}

class KnownAssociationUpdater {
 public:
  KnownAssociationUpdater(const MrclamSlamOptions& options, const MrclamDataset* map)
      : options_(options),
        map_(map),
        gate_(chi_square_quantile(options.gate_probability, 2.0)),
        robust_(options.robust_probability < 1.0 ? chi_square_quantile(options.robust_probability, 2.0)
                                                 : std::numeric_limits<double>::infinity()) {}

  /// Adds the camera calibration block (zero mean, the model's prior spread).
  void add_camera_calibration(RangeBearingSlam& slam, const MrclamNoiseModel& noise) {
    const Eigen::Matrix2d prior =
        Eigen::Vector2d(noise.camera_scale_sigma, noise.camera_bearing_bias_sigma).cwiseAbs2().asDiagonal();
    slam.filter().add_landmark(kCameraCalibrationId, Eigen::Vector2d::Zero(), Eigen::Matrix<double, 2, 3>::Zero(),
                               Eigen::Matrix2d::Identity(), prior);
  }

  /// Fuses one scan. With first-estimates Jacobians, `pre_update_pose` is set to the
  /// pose before the scan when the scan changed it (for the next prediction).
  void observe(RangeBearingSlam& slam, double time, const std::vector<RangeBearingReading>& readings,
               MrclamSlamResult& result, std::optional<Eigen::Vector3d>& pre_update_pose) {
    std::vector<LinearizedObservation> batch;
    const Eigen::Vector3d prior_pose = slam.pose();
    const Eigen::Index calibration = slam.filter().has_landmark(kCameraCalibrationId)
                                         ? slam.filter().landmark(kCameraCalibrationId).offset
                                         : -1;
    bool updated = false;
    bool established_fused = false;  // a reading of a mapped, not provisional landmark
    const double now = time;
    for (const auto& reading : readings) {
      Eigen::Matrix2d R = slam.config().measurement_noise(reading.range_bearing);
      if (options_.correlation_window > 0.0) {
        std::deque<double>& recent = recent_readings_[reading.landmark];
        while (!recent.empty() && now - recent.front() > options_.correlation_window) recent.pop_front();
        recent.push_back(now);
        const auto n = static_cast<double>(recent.size());
        const double rho_r = options_.noise.range_error_correlation, rho_b = options_.noise.bearing_error_correlation;
        R(0, 0) *= (1.0 - rho_r) + rho_r * n;
        R(1, 1) *= (1.0 - rho_b) + rho_b * n;
      }
      ReadingModel model;
      model.calibration_offset = calibration;
      if (map_ != nullptr) {
        const MrclamLandmark* truth = map_->landmark(static_cast<int>(reading.landmark));
        if (truth == nullptr) continue;
        model.fixed_landmark = truth->position;
        // The survey's own uncertainty, mapped into the reading.
        Eigen::Matrix<double, 2, 3> J_pose;
        Eigen::Matrix2d J_landmark;
        slam.config().sensor.observe(slam.pose(), truth->position, &J_pose, &J_landmark);
        R += J_landmark * truth->std_dev.cwiseAbs2().asDiagonal() * J_landmark.transpose();
      } else if (!slam.filter().has_landmark(reading.landmark)) {
        if (options_.replace_provisional_landmarks && holding(slam, calibration)) {
          restart(provisional_[reading.landmark], reading, R, odometry_pose_);
          initialize(slam, reading, calibration, R);
          first_landmark_[reading.landmark] = slam.filter().landmark_mean(reading.landmark);
          ++result.initialized;
          continue;
        }
        if (holding(slam, calibration)) {
          // Hold the latest reading; its odometry-relative pose restarts here.
          Pending& pending = pending_[reading.landmark];
          if (pending.readings == 0) pending.first_time = now;
          ++pending.readings;
          pending.reading = reading;
          pending.R = R;
          pending.anchor = odometry_pose_;
          pending.relative_covariance.setZero();
          continue;
        }
        pending_.erase(reading.landmark);  // the heading is known again: place it from here
        initialize(slam, reading, calibration, R);
        first_landmark_[reading.landmark] = slam.filter().landmark_mean(reading.landmark);
        ++result.initialized;
        continue;
      } else {
        model.landmark_offset = slam.filter().landmark(reading.landmark).offset;
        if (options_.association == MrclamAssociation::kKnown) note_ambiguity(slam, reading, result);
        if (const auto it = provisional_.find(reading.landmark); it != provisional_.end()) {
          restart(it->second, reading, R, odometry_pose_);
        } else {
          established_fused = true;
        }
      }
      const Eigen::VectorXd x = slam.filter().mean();
      LinearizedObservation obs = linearize_reading(slam.config().sensor, model, x, x, reading.range_bearing, R);
      // Gate on the Jacobians at the current estimate.
      const double d2 = slam.filter().mahalanobis_squared(obs);
      if (d2 > gate_) {
        ++result.rejected;
        continue;
      }
      if (options_.first_estimates_jacobians) {
        // Jacobians at the first estimates (pose before this scan, landmark as first
        // placed); the innovation stays at the current estimate.
        Eigen::VectorXd first = x;
        first.head<3>() = prior_pose;
        if (model.landmark_offset >= 0) {
          // A first estimate the landmark has since moved far from would linearise
          // badly (FEJ's weak spot after a poor initialisation): re-anchor it.
          Eigen::Vector2d& anchor = first_landmark_.at(reading.landmark);
          if ((anchor - x.segment<2>(model.landmark_offset)).norm() > options_.first_estimate_reset_distance) {
            anchor = x.segment<2>(model.landmark_offset);
            ++result.first_estimate_resets;
          }
          first.segment<2>(model.landmark_offset) = anchor;
        }
        obs.H = linearize_reading(slam.config().sensor, model, first, x, reading.range_bearing, R).H;
      }
      if (d2 > robust_) {
        // Huber: beyond the threshold the weight falls as 1/|residual|, i.e. the
        // noise grows as sqrt(NIS / threshold).
        R *= std::sqrt(d2 / robust_);
        obs.R = R;
        ++result.downweighted;
      }
      ++result.updates;
      updated = true;
      if (options_.batch_update) {
        batch.push_back(std::move(obs));
        continue;
      }
      if (options_.iterations <= 1 || options_.first_estimates_jacobians) {
        slam.filter().update(std::move(obs), options_.covariance_form);
      } else {
        iterated_update(slam, model, reading.range_bearing, R);
      }
      slam.filter().set_mean_entry(2, wrap_angle(slam.filter().mean()(2)));
    }
    if (!batch.empty()) {
      slam.filter().update(stack_observations(batch), options_.covariance_form);
      slam.filter().set_mean_entry(2, wrap_angle(slam.filter().mean()(2)));
    }
    if (updated && options_.first_estimates_jacobians && map_ == nullptr) pre_update_pose = prior_pose;
    release_pending(slam, now, calibration, result);
    review_provisional(slam, prior_pose.z(), established_fused, calibration, result);
  }

  /// The factors (range, bearing) by which observe() scales the noise of a reading of
  /// `id` at `time`: its errors correlate with the landmark's readings in the window.
  Eigen::Vector2d correlated_noise_scale(LandmarkId id, double time) const {
    if (options_.correlation_window <= 0.0) return Eigen::Vector2d::Ones();
    double n = 1.0;
    if (const auto it = recent_readings_.find(id); it != recent_readings_.end()) {
      for (const double t : it->second) n += time - t <= options_.correlation_window ? 1.0 : 0.0;
    }
    const double rho_r = options_.noise.range_error_correlation, rho_b = options_.noise.bearing_error_correlation;
    return {(1.0 - rho_r) + rho_r * n, (1.0 - rho_b) + rho_b * n};
  }

  /// Delayed initialisation: the odometry-only pose (a chain in its own frame) and, per
  /// held landmark, the covariance of that pose relative to the held reading's.
  void advance_odometry(const Eigen::Vector2d& velocity, double dt, const MrclamNoiseModel& noise) {
    if (options_.delayed_initialization_heading_sigma <= 0.0 || dt <= 0.0) return;
    Eigen::Matrix3d F;
    Eigen::Matrix<double, 3, 2> G;
    const Eigen::Vector3d next = models::unicycle_predict(odometry_pose_, velocity, dt, &F, &G);
    if (!pending_.empty() || !provisional_.empty()) {
      const Eigen::Matrix3d Q = odometry_process_noise(G, velocity, dt, noise);
      for (auto& [id, pending] : pending_) {
        pending.relative_covariance = F * pending.relative_covariance * F.transpose() + Q;
      }
      for (auto& [id, pending] : provisional_) {
        pending.relative_covariance = F * pending.relative_covariance * F.transpose() + Q;
      }
    }
    odometry_pose_ = next;
  }

 private:
  // How separable the landmarks are, on the known run's own map and pose: the
  // landmarks other than the reading's own that pass the association's gate (with
  // the reading's own noise), and whether one of them is nearer than the true one.
  void note_ambiguity(const RangeBearingSlam& slam, const RangeBearingReading& reading,
                      MrclamSlamResult& result) const {
    if (slam.filter().has_landmark(kCameraCalibrationId)) return;
    const double own = slam.filter().mahalanobis_squared(slam.linearize(reading.landmark, reading.range_bearing));
    bool compatible = false, nearer = false;
    double nearest_other = std::numeric_limits<double>::infinity();
    for (const LandmarkSlot& slot : slam.filter().landmarks()) {
      if (slot.id == reading.landmark) continue;
      const double d2 = slam.filter().mahalanobis_squared(slam.linearize(slot.id, reading.range_bearing));
      compatible = compatible || d2 <= gate_;
      nearer = nearer || d2 < own;
      nearest_other = std::min(nearest_other, d2);
    }
    ++result.separability_readings;
    result.separability_other_compatible += compatible ? 1 : 0;
    result.separability_other_nearer += nearer ? 1 : 0;
    // Abstaining on ambiguity, as scripts/mrclam_association_floor.py does against the
    // survey: pair only when the runner-up is 4.6 (a likelihood ratio of 10) farther.
    const double best = std::min(own, nearest_other), runner_up = std::max(own, nearest_other);
    if (best <= gate_ && runner_up - best >= kUnambiguousMargin) {
      ++result.separability_unambiguous;
      result.separability_unambiguous_wrong += nearer ? 1 : 0;
    }
  }

  // A new landmark from the inverse model, through the current calibration estimate;
  // its cross-covariances with pose and calibration follow from the Jacobians.
  static void initialize(RangeBearingSlam& slam, const RangeBearingReading& reading, Eigen::Index calibration,
                         const Eigen::Matrix2d& R) {
    Eigen::Vector2d z = reading.range_bearing;
    Eigen::Matrix2d dz_dcalibration = Eigen::Matrix2d::Zero();
    if (calibration >= 0) {
      const double scale = 1.0 + slam.filter().mean()(calibration);
      dz_dcalibration = Eigen::Vector2d(-z.x() / (scale * scale), -1.0).asDiagonal();
      z = Eigen::Vector2d(z.x() / scale, z.y() - slam.filter().mean()(calibration + 1));
    }
    Eigen::Matrix<double, 2, 3> G_pose;
    Eigen::Matrix2d G_z;
    const Eigen::Vector2d position = slam.config().sensor.inverse(slam.pose(), z, &G_pose, &G_z);
    std::vector<JacobianBlock> G_x{{0, 0, G_pose}};
    if (calibration >= 0) G_x.push_back({0, calibration, G_z * dz_dcalibration});
    slam.filter().add_landmark(reading.landmark, position, G_x, G_z, R);
  }

  // Iterated EKF (Gauss-Newton on the posterior): relinearise at the latest iterate,
  // always correcting the prior. The state is small (3 + 2 x 15 + 2), so copying the
  // filter is cheap.
  void iterated_update(RangeBearingSlam& slam, const ReadingModel& model, const Eigen::Vector2d& z,
                       const Eigen::Matrix2d& R) {
    const EkfSlam prior = slam.filter();
    const Eigen::VectorXd x0 = prior.mean();
    Eigen::VectorXd x = x0;
    EkfSlam posterior = prior;
    for (int i = 0; i < options_.iterations; ++i) {
      LinearizedObservation obs = linearize_reading(slam.config().sensor, model, x, x, z, R);
      // v_i = z - h(x_i) - H_i (x_0 - x_i)
      Eigen::VectorXd dx = x0 - x;
      dx(2) = wrap_angle(dx(2));
      for (const auto& block : obs.H) obs.innovation -= block.J * dx.segment(block.col, block.J.cols());
      obs.innovation(1) = wrap_angle(obs.innovation(1));
      posterior = prior;
      posterior.update(std::move(obs), options_.covariance_form);
      x = posterior.mean();
    }
    slam.filter() = posterior;
  }

  struct Pending {
    RangeBearingReading reading;
    Eigen::Matrix2d R = Eigen::Matrix2d::Identity();
    Eigen::Vector3d anchor = Eigen::Vector3d::Zero();  ///< odometry-chain pose at the reading
    Eigen::Matrix3d relative_covariance = Eigen::Matrix3d::Zero();
    double first_time = 0.0;
    long readings = 0;
  };

  // Whether a new landmark is held: the heading's variance *relative to the map* (the
  // pose's conditioned on the landmarks; the map's own, shared heading uncertainty does
  // not misplace a landmark relative to the others) exceeds the threshold. With no
  // landmark mapped there is nothing to re-observe, so nothing is held.
  // Provisional landmarks (re-placement mode) do not count as the map here.
  bool holding(const RangeBearingSlam& slam, Eigen::Index calibration) const {
    const double threshold = options_.delayed_initialization_heading_sigma;
    if (threshold <= 0.0 || calibration >= 0 || map_ != nullptr) return false;
    return relative_heading_variance(slam) > threshold * threshold;
  }

  // The heading variance conditioned on the established (not provisional) landmarks;
  // 0 with none.
  double relative_heading_variance(const RangeBearingSlam& slam) const {
    std::vector<Eigen::Index> offsets;
    for (const LandmarkSlot& slot : slam.filter().landmarks()) {
      if (!provisional_.contains(slot.id)) offsets.push_back(slot.offset);
    }
    if (offsets.empty()) return 0.0;
    const Eigen::MatrixXd P = slam.filter().covariance();
    const auto m = static_cast<Eigen::Index>(2 * offsets.size());
    Eigen::MatrixXd map_block(m, m);
    Eigen::VectorXd cross(m);
    for (Eigen::Index a = 0; a < m; ++a) {
      const Eigen::Index row = offsets[static_cast<std::size_t>(a / 2)] + a % 2;
      cross(a) = P(row, 2);
      for (Eigen::Index b = 0; b < m; ++b) map_block(a, b) = P(row, offsets[static_cast<std::size_t>(b / 2)] + b % 2);
    }
    return P(2, 2) - cross.dot(map_block.ldlt().solve(cross));
  }

  static void restart(Pending& pending, const RangeBearingReading& reading, const Eigen::Matrix2d& R,
                      const Eigen::Vector3d& anchor) {
    pending.reading = reading;
    pending.R = R;
    pending.anchor = anchor;
    pending.relative_covariance.setZero();
  }

  // The landmark the held reading gives, as an equivalent reading from the current
  // odometry-chain pose o: z = h(o, g(anchor, z_held)), its noise adding the relative
  // odometry's covariance (the filter's pose then places it).
  static LinearizedObservation equivalent_reading(const models::RangeBearingSensor& sensor,
                                                  const Eigen::Vector3d& odometry_pose, const Pending& pending) {
    Eigen::Matrix2d G_z;
    const Eigen::Vector2d landmark = sensor.inverse(pending.anchor, pending.reading.range_bearing, nullptr, &G_z);
    Eigen::Matrix<double, 2, 3> J_pose;
    Eigen::Matrix2d J_landmark;
    LinearizedObservation out;
    out.innovation = sensor.observe(odometry_pose, landmark, &J_pose, &J_landmark);
    const Eigen::Matrix2d J_z = J_landmark * G_z;
    out.R = J_pose * pending.relative_covariance * J_pose.transpose() + J_z * pending.R * J_z.transpose();
    return out;
  }

  void place(RangeBearingSlam& slam, const Pending& pending, Eigen::Index calibration) {
    const LinearizedObservation z = equivalent_reading(slam.config().sensor, odometry_pose_, pending);
    initialize(slam, {pending.reading.landmark, z.innovation}, calibration, z.R);
    first_landmark_[pending.reading.landmark] = slam.filter().landmark_mean(pending.reading.landmark);
  }

  // Re-places the provisional landmarks, each from its latest reading through the
  // corrected pose. (Moving them as a rigid set, by the SE(2) transform that best carries
  // the filter's estimates to those placements, measured worse: robot 2 landmarks 0.154
  // against 0.145 m, docs/mrclam_slam.md.)
  void replace_provisional(RangeBearingSlam& slam, Eigen::Index calibration, MrclamSlamResult& result) {
    for (const auto& [id, pending] : provisional_) {
      slam.filter().remove_landmark(id);
      place(slam, pending, calibration);
      ++result.delayed_initializations;
    }
  }

  // Re-placement mode, after a scan: once a mapped (not provisional) landmark has been
  // re-sighted, the heading corrections since are summed; if they exceed the threshold
  // the provisional landmarks were placed from a heading that far off and the EKF's
  // linearised correlations will not rotate them back: they are removed and placed
  // again from their latest readings through the corrected pose. Once the heading
  // relative to the mapped landmarks is known again without that, they are kept.
  void review_provisional(RangeBearingSlam& slam, double prior_heading, bool established_fused,
                          Eigen::Index calibration, MrclamSlamResult& result) {
    if (provisional_.empty()) return;
    if (established_fused) heading_correction_ += wrap_angle(slam.pose().z() - prior_heading);
    if (std::abs(heading_correction_) > options_.provisional_replacement_correction) {
      replace_provisional(slam, calibration, result);
      provisional_.clear();
      heading_correction_ = 0.0;
      return;
    }
    if (established_fused && !holding(slam, calibration)) {
      provisional_.clear();
      heading_correction_ = 0.0;
    }
  }

  // Places the held landmarks once the heading is known again (or after the maximum hold).
  void release_pending(RangeBearingSlam& slam, double now, Eigen::Index calibration, MrclamSlamResult& result) {
    if (pending_.empty()) return;
    const bool heading_known = !holding(slam, calibration);
    for (auto it = pending_.begin(); it != pending_.end();) {
      const Pending& pending = it->second;
      if (!heading_known && now - pending.first_time < options_.delayed_initialization_max_seconds) {
        ++it;
        continue;
      }
      place(slam, pending, calibration);
      ++result.initialized;
      ++result.delayed_initializations;
      it = pending_.erase(it);
    }
  }

  const MrclamSlamOptions& options_;
  const MrclamDataset* map_;
  Eigen::Vector3d odometry_pose_ = Eigen::Vector3d::Zero();
  std::map<LandmarkId, Pending> pending_;
  std::map<LandmarkId, Pending> provisional_;  ///< re-placement mode: placed, latest reading
  double heading_correction_ = 0.0;
  std::unordered_map<LandmarkId, Eigen::Vector2d> first_landmark_;
  std::unordered_map<LandmarkId, std::deque<double>> recent_readings_;
  double gate_;
  double robust_;
};

// Unknown association: the times of the readings each filter landmark received
// (fused, or gathered while tentative) in the last correlation window, for the
// correlated-error variance scale of RangeBearingSlamConfig::paired_noise. The known
// path keeps the same count per barcode (KnownAssociationUpdater::observe).
class RecentReadings {
 public:
  explicit RecentReadings(double window) : window_(window) {}
  /// Forgets readings older than the window; call once per scan, before the scan.
  void advance(double now) {
    for (auto it = times_.begin(); it != times_.end();) {
      std::deque<double>& recent = it->second;
      while (!recent.empty() && now - recent.front() > window_) recent.pop_front();
      it = recent.empty() ? times_.erase(it) : std::next(it);
    }
  }
  void add(LandmarkId id, double time) { times_[id].push_back(time); }
  /// Readings of `id` in the window, a new one included.
  double count_with_new(LandmarkId id) const {
    const auto it = times_.find(id);
    return 1.0 + (it == times_.end() ? 0.0 : static_cast<double>(it->second.size()));
  }

 private:
  double window_;
  std::unordered_map<LandmarkId, std::deque<double>> times_;
};

// Multiple-hypothesis association (Cox & Leonard 1994; Reid's MHT as a beam): every
// hypothesis is a whole filter with its own map, fed through the known path's updater
// with the ids it assigned, so it keeps the known path's consistency (first-estimate
// Jacobians, provisional placements, correlated-error weighting). Each scan, every
// hypothesis proposes its cheapest one-to-one assignments of the image's readings
// (association::k_best_associations: to mapped landmarks, or to a new landmark at the
// prior cost `new_landmark_cost` + ln det R); the `hypotheses` cheapest children over
// all parents survive. An unmapped neighbour absorbed by a mapped landmark is then a
// branch that lives on until an image showing both, or the fit of later readings,
// decides. With JCBB the proposals must also pass the joint compatibility test.
constexpr LandmarkId kNewLandmarkBase = 0;  // new landmarks get ids 0, 1, 2, ... per hypothesis

// A hypothesis's association history, one node per image, shared with its ancestors
// (copying a hypothesis copies a pointer, not the history).
struct AssociationLogNode {
  std::vector<MrclamAssociationRecord> image;
  std::shared_ptr<AssociationLogNode> previous;

  AssociationLogNode() = default;
  AssociationLogNode(const AssociationLogNode&) = delete;
  AssociationLogNode& operator=(const AssociationLogNode&) = delete;
  // Unlinks the nodes only this one holds in a loop: the default destructor would
  // recurse once per image and could overflow the stack on a long run.
  ~AssociationLogNode() {
    std::shared_ptr<AssociationLogNode> node = std::move(previous);
    while (node && node.use_count() == 1) node = std::move(node->previous);
  }
};

std::vector<MrclamAssociationRecord> flatten(const std::shared_ptr<AssociationLogNode>& node) {
  std::vector<const AssociationLogNode*> nodes;
  for (const AssociationLogNode* n = node.get(); n != nullptr; n = n->previous.get()) nodes.push_back(n);
  std::vector<MrclamAssociationRecord> log;
  for (auto it = nodes.rbegin(); it != nodes.rend(); ++it) log.insert(log.end(), (*it)->image.begin(), (*it)->image.end());
  return log;
}

struct Hypothesis {
  RangeBearingSlam slam;
  KnownAssociationUpdater updater;
  std::optional<Eigen::Vector3d> pre_update_pose;
  MrclamSlamResult counters;
  std::map<LandmarkId, std::map<int, long>> subjects_of;  // every reading a landmark got
  std::map<LandmarkId, std::map<int, long>> fused_of;     // those paired with it once mapped
  std::map<int, LandmarkId> landmark_of_subject;          // barcode-following hypothesis only
  LandmarkId next_id = kNewLandmarkBase;
  double cost = 0.0;
  std::shared_ptr<AssociationLogNode> log;
};

struct HypothesisSearch {
  double search_gate;    // candidates: d^2 up to here (chi-square 2 dof)
  double distance_cap;   // a pairing's d^2 counts at most this much
  double new_landmark_cost;
  int branching;
  int beam;
  bool joint;            // JCBB: proposals must be jointly compatible
  double joint_probability;
  double merge_distance;        // children whose states differ by at most this are merged; 0: never
  bool correlated_likelihood;   // pairing costs with the updater's correlated-error noise
  bool joint_likelihood;        // a scan's pairings inside the gate scored jointly
  double abstain_cost;          // -2 ln of the abstention ratio; 0: off
};

association::CompatibilityTable hypothesis_table(const RangeBearingSlam& slam, const std::vector<Eigen::Vector2d>& z,
                                                 const HypothesisSearch& search) {
  std::vector<LandmarkId> landmarks;
  for (const LandmarkSlot& slot : slam.filter().landmarks()) {
    if (slot.id != kCameraCalibrationId) landmarks.push_back(slot.id);
  }
  association::CompatibilityOptions options;
  options.gate_probability = chi_square_cdf(search.search_gate, 2.0);
  // The few most likely landmarks only: the enumeration is exponential in the readings.
  options.max_candidates_per_reading = 3;
  return association::individual_compatibility(
      slam.filter(), z.size(), landmarks,
      [&](std::size_t k, LandmarkId id) -> std::optional<LinearizedObservation> { return slam.linearize(id, z[k]); },
      options);
}

// -2 log likelihood of every candidate pairing. With the correlated-error likelihood,
// the Mahalanobis distance uses the noise the updater would fuse the reading with
// (one reading's R scaled for the landmark's recent readings): a burst of readings
// sharing one error then counts about once, not once per reading, so a duplicate
// landmark no longer pays for itself by fitting the burst. ln det S stays one
// reading's, the normalisation every alternative shares.
// What the correlated-error weighting adds to one reading's R for this pairing (diagonal).
Eigen::Matrix2d correlated_noise_increment(const KnownAssociationUpdater& updater, const association::Candidate& c,
                                           double time) {
  const Eigen::Vector2d scale = updater.correlated_noise_scale(c.landmark, time);
  return Eigen::Vector2d(c.observation.R(0, 0) * (scale.x() - 1.0), c.observation.R(1, 1) * (scale.y() - 1.0))
      .asDiagonal();
}

std::vector<std::vector<double>> pairing_costs(const association::CompatibilityTable& table,
                                               const KnownAssociationUpdater& updater, double time,
                                               const HypothesisSearch& search) {
  std::vector<std::vector<double>> costs(table.reading_count());
  for (std::size_t k = 0; k < table.reading_count(); ++k) {
    for (const auto& c : table.candidates[k]) {
      double d2 = c.distance_squared;
      if (search.correlated_likelihood) {
        const Eigen::Matrix2d S = c.S + correlated_noise_increment(updater, c, time);
        const Eigen::Vector2d v = c.observation.innovation;
        d2 = v.dot(S.ldlt().solve(v));
      }
      costs[k].push_back(association::pairing_cost(d2, c.S, search.distance_cap));
    }
  }
  return costs;
}

std::vector<double> new_landmark_costs(const RangeBearingSlam& slam, const std::vector<Eigen::Vector2d>& z,
                                       const HypothesisSearch& search) {
  std::vector<double> cost;
  for (const auto& reading : z) {
    cost.push_back(search.new_landmark_cost + std::log(slam.config().measurement_noise(reading).determinant()));
  }
  return cost;
}

// The joint likelihood of an assignment (association::joint_association_cost), with the
// correlated-error inflation of the pairings' noise when that likelihood is on.
double joint_assignment_cost(const EkfSlam& filter, const association::CompatibilityTable& table,
                             const association::Association& a, const std::vector<std::vector<double>>& pairing_cost,
                             const std::vector<double>& new_cost, const KnownAssociationUpdater& updater, double time,
                             const HypothesisSearch& search) {
  std::function<Eigen::MatrixXd(std::size_t, const association::Candidate&)> extra;
  if (search.correlated_likelihood) {
    extra = [&](std::size_t, const association::Candidate& c) -> Eigen::MatrixXd {
      return correlated_noise_increment(updater, c, time);
    };
  }
  return association::joint_association_cost(filter, table, a, pairing_cost, new_cost, search.distance_cap, extra);
}

// Applies one assignment to a copy of the parent (ids: mapped landmark, or < 0 for new).
std::unique_ptr<Hypothesis> apply_assignment(const Hypothesis& parent, double cost, double time,
                                             const std::vector<Eigen::Vector2d>& z, const std::vector<int>& subjects,
                                             const std::vector<LandmarkId>& ids, const std::vector<bool>& held = {}) {
  auto h = std::make_unique<Hypothesis>(parent);
  std::vector<RangeBearingReading> paired;
  auto node = std::make_shared<AssociationLogNode>();
  node->previous = parent.log;
  for (std::size_t k = 0; k < z.size(); ++k) {
    const bool is_new = ids[k] == association::kNoLandmark;
    if (!held.empty() && held[k]) {
      MrclamAssociationRecord record{time, subjects[k], ids[k], false};
      record.withheld = true;
      node->image.push_back(record);
      ++h->counters.withheld_readings;
      continue;
    }
    const LandmarkId id = is_new ? h->next_id++ : ids[k];
    paired.push_back({id, z[k]});
    node->image.push_back({time, subjects[k], id, is_new});
    ++h->subjects_of[id][subjects[k]];
    if (!is_new) ++h->fused_of[id][subjects[k]];
  }
  h->updater.observe(h->slam, time, paired, h->counters, h->pre_update_pose);
  h->cost = cost;
  h->log = std::move(node);
  return h;
}

// One scan for every hypothesis; the survivors come back sorted, cheapest first.
void step_hypotheses(std::vector<std::unique_ptr<Hypothesis>>& hypotheses, double time,
                     const std::vector<Eigen::Vector2d>& z, const std::vector<int>& subjects,
                     const HypothesisSearch& search) {
  struct Child {
    double cost;
    std::size_t parent;
    std::vector<LandmarkId> ids;
    std::vector<bool> held;
  };
  std::vector<Child> children;
  for (std::size_t p = 0; p < hypotheses.size(); ++p) {
    const RangeBearingSlam& slam = hypotheses[p]->slam;
    const association::CompatibilityTable table = hypothesis_table(slam, z, search);
    std::function<bool(const association::Association&)> accept;
    if (search.joint) {
      // The joint test over the pairings inside the fusion gate (those beyond it are
      // readings the updater will reject).
      accept = [&](const association::Association& a) {
        association::Association inside = a;
        for (std::size_t k = 0; k < z.size(); ++k) {
          if (inside.candidate_of_reading[k] >= 0 && inside.chosen(table, k).distance_squared > search.distance_cap) {
            inside.landmark_of_reading[k] = association::kNoLandmark;
            inside.candidate_of_reading[k] = -1;
            --inside.pairings;
          }
        }
        return inside.pairings < 2 || association::jointly_compatible(slam.filter(), table, inside, search.joint_probability);
      };
    }
    const std::vector<std::vector<double>> pairing_cost = pairing_costs(table, hypotheses[p]->updater, time, search);
    const std::vector<double> new_cost = new_landmark_costs(slam, z, search);
    // Joint likelihood: the one-reading ranking proposes three times as many, the joint
    // cost re-ranks them.
    const std::size_t proposals = static_cast<std::size_t>(search.branching) * (search.joint_likelihood ? 3 : 1);
    std::vector<association::ScoredAssociation> best =
        association::k_best_associations(table, pairing_cost, new_cost, proposals, accept);
    if (search.joint_likelihood) {
      for (auto& a : best) {
        a.cost = joint_assignment_cost(slam.filter(), table, a.association, pairing_cost, new_cost,
                                       hypotheses[p]->updater, time, search);
      }
      std::stable_sort(best.begin(), best.end(), [](const auto& x, const auto& y) { return x.cost < y.cost; });
    }
    const std::size_t kept = std::min(best.size(), static_cast<std::size_t>(search.branching));
    for (std::size_t i = 0; i < kept; ++i) {
      const auto& a = best[i];
      std::vector<bool> held;
      if (search.abstain_cost > 0.0) {
        // Ambiguous: another proposal gives the reading another mapped landmark at
        // nearly the same cost. (Counting a new landmark as the other option too was
        // measured and is worse: robot 2 7.2 % wrong, 8 duplicates.)
        held.assign(z.size(), false);
        for (std::size_t k = 0; k < z.size(); ++k) {
          const LandmarkId mine = a.association.landmark_of_reading[k];
          if (mine == association::kNoLandmark) continue;
          for (const auto& b : best) {
            const LandmarkId other = b.association.landmark_of_reading[k];
            if (other != association::kNoLandmark && other != mine && b.cost - a.cost < search.abstain_cost) held[k] = true;
          }
        }
      }
      children.push_back({hypotheses[p]->cost + a.cost, p, a.association.landmark_of_reading, std::move(held)});
    }
  }
  std::sort(children.begin(), children.end(), [](const Child& a, const Child& b) { return a.cost < b.cost; });
  const std::size_t beam = static_cast<std::size_t>(search.beam);
  std::vector<std::unique_ptr<Hypothesis>> next;
  next.reserve(beam);
  // Merging (Cox & Leonard 1994): a child whose state is within merge_distance of a
  // cheaper kept one, element by element, has the same future; it is dropped and the
  // next child takes its place, so the beam spans distinct maps instead of one map's
  // variants (without it the 50 hypotheses span ~5 units of -2 log likelihood, and a
  // decision that costs 20 up front and pays back later is pruned at once).
  const auto duplicate = [&](const Hypothesis& h) {
    const auto m = h.slam.filter().mean();
    for (const auto& kept : next) {
      const auto k = kept->slam.filter().mean();
      if (k.size() == m.size() && (k - m).cwiseAbs().maxCoeff() <= search.merge_distance) return true;
    }
    return false;
  };
  for (const Child& child : children) {
    if (next.size() >= beam) break;
    auto h = apply_assignment(*hypotheses[child.parent], child.cost, time, z, subjects, child.ids, child.held);
    if (search.merge_distance > 0.0 && duplicate(*h)) continue;
    next.push_back(std::move(h));
  }
  hypotheses = std::move(next);
}

// The hypothesis that follows the barcodes, scored by the same likelihood: if it is
// cheaper than the beam's best, the search lost it; if dearer, the model prefers a
// wrong map (MrclamSlamResult::barcode_hypothesis_cost).
void step_barcode_hypothesis(std::unique_ptr<Hypothesis>& h, double time, const std::vector<Eigen::Vector2d>& z,
                             const std::vector<int>& subjects, const HypothesisSearch& search) {
  const association::CompatibilityTable table = hypothesis_table(h->slam, z, search);
  const std::vector<std::vector<double>> pairing_cost = pairing_costs(table, h->updater, time, search);
  const std::vector<double> new_cost = new_landmark_costs(h->slam, z, search);
  std::vector<LandmarkId> ids;
  double cost = h->cost;
  // Joint likelihood: the pairings found among the candidates are scored together.
  association::Association joint = association::empty_association(table);
  double joint_part = 0.0;  // their one-reading costs, replaced by the joint cost
  for (std::size_t k = 0; k < z.size(); ++k) {
    const auto it = h->landmark_of_subject.find(subjects[k]);
    if (it != h->landmark_of_subject.end() && !h->slam.filter().has_landmark(it->second)) {
      ids.push_back(it->second);  // held by the updater: placed when it is fused
      cost += new_cost[k];
      continue;
    }
    if (it == h->landmark_of_subject.end()) {
      h->landmark_of_subject[subjects[k]] = h->next_id + static_cast<LandmarkId>(
          std::count(ids.begin(), ids.end(), association::kNoLandmark));
      ids.push_back(association::kNoLandmark);
      cost += new_cost[k];
      continue;
    }
    ids.push_back(it->second);
    const auto& candidates = table.candidates[k];
    const auto c = std::find_if(candidates.begin(), candidates.end(),
                                [&](const association::Candidate& x) { return x.landmark == it->second; });
    if (c != candidates.end()) {
      const auto index = static_cast<std::size_t>(c - candidates.begin());
      cost += pairing_cost[k][index];
      joint_part += pairing_cost[k][index];
      joint.landmark_of_reading[k] = it->second;
      joint.candidate_of_reading[k] = static_cast<int>(index);
      ++joint.pairings;
    } else {
      // Not among the few nearest: it costs at least the cap.
      const LinearizedObservation obs = h->slam.linearize(it->second, z[k]);
      cost += association::pairing_cost(search.distance_cap, h->slam.filter().innovation_covariance(obs),
                                        search.distance_cap);
    }
  }
  if (search.joint_likelihood && joint.pairings > 0) {
    const std::vector<double> no_new(z.size(), 0.0);  // the joint association has no new landmarks
    cost += joint_assignment_cost(h->slam.filter(), table, joint, pairing_cost, no_new, h->updater, time, search) -
            joint_part;
  }
  h = apply_assignment(*h, cost, time, z, subjects, ids);
}

// What the association refinement needs from an online run: every image's readings,
// the odometry between images and the pose after each.
struct OnlineLog {
  Eigen::Vector3d start_pose = Eigen::Vector3d::Zero();
  Eigen::Matrix3d start_covariance = Eigen::Matrix3d::Zero();
  std::vector<MrclamScanRecord> scans;
};

// The odometry-only pose since the last image, in that image's frame, and its
// covariance under the filter's process noise (the same model as predict()).
struct OdometrySinceScan {
  Eigen::Vector3d delta = Eigen::Vector3d::Zero();
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  void advance(const Eigen::Vector2d& velocity, double dt, const MrclamNoiseModel& noise) {
    if (dt <= 0.0) return;
    Eigen::Matrix3d F;
    Eigen::Matrix<double, 3, 2> G;
    delta = models::unicycle_predict(delta, velocity, dt, &F, &G);
    covariance = F * covariance * F.transpose() + odometry_process_noise(G, velocity, dt, noise);
  }
};

// known_map: localisation against the survey. online_log: record what the refinement
// needs. labels: the known path with these labels (the refinement's) instead of the
// barcodes; held readings are left out.
MrclamSlamResult run(const MrclamDataset& dataset, int robot, const MrclamSlamOptions& options, bool known_map,
                     OnlineLog* online_log = nullptr, const MrclamReadingLabels* labels = nullptr) {
  const MrclamNoiseModel& noise = options.noise;
  const MrclamEventStream stream = shifted_stream(dataset, robot, noise.odometry_latency);
  const PlanarPoseInterpolator truth(dataset.robot(robot).groundtruth, 0.25);
  const EventStart start = find_start(stream, truth, robot);

  RangeBearingSlamConfig config;
  config.gate_probability = options.gate_probability;
  config.measurement_noise = [noise](const Eigen::Vector2d& z) { return noise.reading_covariance(z); };
  // The camera sees about +-30 deg out to ~6 m (checked on the data: no sighting
  // beyond 6.2 m or 31 deg); landmarks predicted outside it are not candidates.
  config.max_range = 6.5;
  config.field_of_view = deg_to_rad(70.0);
  config.covariance_form = options.covariance_form;
  config.batch_update = options.batch_update;
  // Unknown association: the correlated-error weighting of the known path, per pairing
  // (a reading fused into a landmark counts that landmark's recent readings). Only the
  // update is weighted: one reading's spread, what the association tests, is unchanged.
  // No image holds two readings of one barcode (checked on the data).
  config.one_reading_per_landmark = true;
  config.ambiguity_likelihood_ratio = options.ambiguity_likelihood_ratio;
  config.max_initialization_range = options.max_initialization_range;
  config.fusion_gate_probability = options.fusion_gate_probability;
  config.withheld_to_tentative = options.withheld_to_tentative;
  config.fusion_gate_recent_scans = options.fusion_gate_recent_scans;
  config.seldom_seen_exempt_detections = options.seldom_seen_exempt_detections;
  if (options.seed_surveyed_map) {
    // The seeded landmarks have no detection history: the removal tests would take
    // every one not seen in its first scans for clutter.
    config.probation_scans = 0;
    config.detection_min_visible = 0;
  }
  RecentReadings recent_readings(options.correlation_window);
  const bool correlated_unknown = !known_map && options.association != MrclamAssociation::kKnown &&
                                  options.correlation_window > 0.0;
  if (correlated_unknown) {
    const double rho_r = noise.range_error_correlation, rho_b = noise.bearing_error_correlation;
    config.update_noise = [&recent_readings, rho_r, rho_b](LandmarkId id, const Eigen::Vector2d&,
                                                            const Eigen::Matrix2d& R) {
      const double n = recent_readings.count_with_new(id);
      const Eigen::Vector2d root =
          Eigen::Vector2d((1.0 - rho_r) + rho_r * n, (1.0 - rho_b) + rho_b * n).cwiseSqrt();
      return Eigen::Matrix2d(root.asDiagonal() * R * root.asDiagonal());
    };
  }
  const Eigen::Matrix3d start_covariance = Eigen::Vector3d(1e-3, 1e-3, 1e-3).cwiseAbs2().asDiagonal();
  RangeBearingSlam slam(config, start.pose, start_covariance);
  KnownAssociationUpdater updater(options, known_map ? &dataset : nullptr);
  const bool known_association = known_map || options.association == MrclamAssociation::kKnown || labels != nullptr;
  if (online_log != nullptr) {
    online_log->start_pose = start.pose;
    online_log->start_covariance = start_covariance;
  }
  OdometrySinceScan odometry_since_scan;
  std::size_t scan_index = 0;
  std::map<LandmarkId, bool> labelled_landmarks;  // labels: landmarks already started
  if (options.seed_surveyed_map && !known_association) {
    for (const MrclamLandmark& landmark : dataset.landmarks) {
      const Eigen::Vector2d sigma = landmark.std_dev.cwiseMax(0.01);
      // y = z with z the survey: no dependence on the state.
      slam.filter().add_landmark(kSeededLandmarkIdOffset + landmark.subject, landmark.position, std::vector<JacobianBlock>{},
                                 Eigen::Matrix2d::Identity(), Eigen::Matrix2d(sigma.cwiseAbs2().asDiagonal()));
    }
  }
  if (known_association && options.estimate_camera_calibration) updater.add_camera_calibration(slam, noise);
  const bool multi = !known_association && options.hypotheses > 1;
  if (multi && (options.ambiguity_likelihood_ratio != 0.0 || std::isfinite(options.max_initialization_range) ||
                options.fusion_gate_probability < 1.0 || !options.withheld_to_tentative ||
                options.fusion_gate_recent_scans != 0 || options.seldom_seen_exempt_detections != 0 ||
                options.seed_surveyed_map)) {
    throw std::invalid_argument(
        "MRCLAM: the ambiguity ratio, initialisation range, fusion gate, seldom-seen exemption and surveyed-map "
        "seed options apply to the single filter only: set hypotheses to 1 (--hypotheses 1)");
  }
  if (!(options.hypothesis_abstain_ratio == 0.0 || options.hypothesis_abstain_ratio > 1.0)) {
    throw std::invalid_argument(fmt::format(
        "MRCLAM: the abstention likelihood ratio must be 0 (off) or above 1, not {}", options.hypothesis_abstain_ratio));
  }
  if (!known_association && options.hypotheses < 1) {
    throw std::invalid_argument(fmt::format("MRCLAM: hypotheses must be at least 1, not {}", options.hypotheses));
  }
  const HypothesisSearch search{chi_square_quantile(options.hypothesis_search_probability, 2.0),
                                chi_square_quantile(options.gate_probability, 2.0),
                                options.new_landmark_cost,
                                options.hypothesis_branching,
                                options.hypotheses,
                                options.association == MrclamAssociation::kJcbb,
                                slam.config().jcbb.joint_probability,
                                options.hypothesis_merge_distance,
                                options.hypothesis_correlated_likelihood,
                                options.hypothesis_joint_likelihood,
                                options.hypothesis_abstain_ratio > 1.0 ? 2.0 * std::log(options.hypothesis_abstain_ratio) : 0.0};
  std::vector<std::unique_ptr<Hypothesis>> hypotheses;
  std::unique_ptr<Hypothesis> barcode_hypothesis;
  if (multi) {
    hypotheses.push_back(
        std::make_unique<Hypothesis>(Hypothesis{slam, updater, {}, {}, {}, {}, {}, kNewLandmarkBase, 0.0, nullptr}));
    if (options.score_barcode_hypothesis) barcode_hypothesis = std::make_unique<Hypothesis>(*hypotheses.front());
  }

  MrclamSlamResult result;
  result.robot = robot;
  result.stream_counts = stream.counts;
  result.events = stream.events.size() - start.first_event;
  // Barcode subject histogram per filter landmark, to score unknown association.
  std::map<LandmarkId, std::map<int, long>> subjects_of;
  std::vector<std::pair<LandmarkId, int>> assigned_readings;
  std::vector<double> nis_right, nis_wrong;  // NIS of fused readings, by running label

  Eigen::Vector2d velocity = Eigen::Vector2d::Zero();
  std::optional<Eigen::Vector3d> pre_update_pose;
  double last_time = stream.events[start.first_event].time;
  double last_record = -1e300;
  using Clock = std::chrono::steady_clock;
  Clock::duration filter_time{};
  const std::size_t total = stream.events.size();
  std::size_t next_progress = start.first_event;
  std::vector<RangeBearingReading> known;
  std::vector<Eigen::Vector2d> unknown;
  std::vector<int> unknown_subjects;
  for (std::size_t i = start.first_event; i < total; ++i) {
    const MrclamEvent& event = stream.events[i];
    const auto t0 = Clock::now();
    if (multi) {
      for (auto& h : hypotheses) {
        predict(h->slam, velocity, event.time - last_time, noise, h->pre_update_pose);
        h->updater.advance_odometry(velocity, event.time - last_time, noise);
      }
      if (barcode_hypothesis) {
        predict(barcode_hypothesis->slam, velocity, event.time - last_time, noise, barcode_hypothesis->pre_update_pose);
        barcode_hypothesis->updater.advance_odometry(velocity, event.time - last_time, noise);
      }
    } else {
      predict(slam, velocity, event.time - last_time, noise, pre_update_pose);
      if (known_association) updater.advance_odometry(velocity, event.time - last_time, noise);
    }
    if (online_log != nullptr) odometry_since_scan.advance(velocity, event.time - last_time, noise);
    last_time = event.time;
    bool scan = false;
    if (event.kind == MrclamEvent::Kind::kOdometry) {
      velocity = noise.corrected_odometry(event.odometry);
    } else {
      scan = true;
      known.clear();
      unknown.clear();
      unknown_subjects.clear();
      for (const auto& s : event.scan) {
        if (s.is_robot) continue;
        const double bearing = s.range_bearing.y();
        if (std::abs(bearing) > options.max_abs_bearing) continue;
        const Eigen::Vector2d z(noise.corrected_range(s.range_bearing.x(), bearing),
                                noise.corrected_bearing(bearing));
        known.push_back({s.subject, z});
        unknown.push_back(z);
        unknown_subjects.push_back(s.subject);
      }
      result.readings += static_cast<long>(known.size());
      if (labels != nullptr) {
        // The refinement's labels stand in for the barcodes; the barcodes only score.
        if (scan_index >= labels->size() || (*labels)[scan_index].size() != known.size()) {
          throw std::logic_error(fmt::format("MRCLAM robot {}: the refined labels do not match image {}", robot, scan_index));
        }
        std::vector<RangeBearingReading> labelled;
        for (std::size_t k = 0; k < known.size(); ++k) {
          const LandmarkId label = (*labels)[scan_index][k];
          MrclamAssociationRecord record{event.time, unknown_subjects[k], label, false};
          if (label == kHeldReading) {
            record.withheld = true;
            ++result.withheld_readings;
          } else {
            record.started_landmark = !labelled_landmarks[label];
            labelled_landmarks[label] = true;
            labelled.push_back({label, known[k].range_bearing});
            ++subjects_of[label][unknown_subjects[k]];
            if (!record.started_landmark) assigned_readings.emplace_back(label, unknown_subjects[k]);
          }
          result.association_log.push_back(record);
        }
        updater.observe(slam, event.time, labelled, result, pre_update_pose);
      } else if (known_association) {
        updater.observe(slam, event.time, known, result, pre_update_pose);
      } else if (multi) {
        if (!unknown.empty()) {
          step_hypotheses(hypotheses, event.time, unknown, unknown_subjects, search);
          if (barcode_hypothesis) step_barcode_hypothesis(barcode_hypothesis, event.time, unknown, unknown_subjects, search);
        }
      } else {
        if (correlated_unknown) recent_readings.advance(event.time);
        const ScanStatistics stats =
            slam.observe_unknown(unknown, options.association == MrclamAssociation::kJcbb
                                              ? AssociationMethod::kJcbb
                                              : AssociationMethod::kNearestNeighbourOneToOne);
        for (std::size_t k = 0; k < unknown.size(); ++k) {
          const LandmarkId tentative = k < stats.tentative_ids.size() ? stats.tentative_ids[k] : -1;
          const LandmarkId mapped = k < stats.assigned.size() ? stats.assigned[k] : -1;
          if (correlated_unknown && (mapped >= 0 || tentative >= 0)) {
            recent_readings.add(mapped >= 0 ? mapped : tentative, event.time);
          }
          if (tentative >= 0) ++subjects_of[tentative][unknown_subjects[k]];
          if (mapped >= 0 || tentative >= 0) {
            result.association_log.push_back(
                {event.time, unknown_subjects[k], mapped >= 0 ? mapped : tentative, mapped < 0});
          }
          if (mapped >= 0) {
            // Diagnostics: is the reading's barcode another mapped landmark's running
            // label (a wrong pairing between mapped landmarks) or not mapped yet?
            const auto label_of = [&](LandmarkId id) {
              long best = -1;
              int label = -1;
              for (const auto& [subject, count] : subjects_of[id]) {
                if (count > best) {
                  best = count;
                  label = subject;
                }
              }
              return label;
            };
            const int subject = unknown_subjects[k];
            if (label_of(mapped) == subject) {
              nis_right.push_back(stats.fused_nis[k]);
            } else {
              nis_wrong.push_back(stats.fused_nis[k]);
              bool mapped_elsewhere = false;
              for (const auto& slot : slam.filter().landmarks()) {
                if (slot.id != mapped && label_of(slot.id) == subject) mapped_elsewhere = true;
              }
              ++(mapped_elsewhere ? result.running_wrong_barcode_mapped : result.running_wrong_barcode_unmapped);
            }
          }
          if (mapped >= 0) {
            ++subjects_of[mapped][unknown_subjects[k]];
            assigned_readings.emplace_back(mapped, unknown_subjects[k]);
          }
        }
        result.updates += stats.updated;
        result.withheld_readings += stats.withheld;
        result.rejected += stats.rejected;
        result.initialized += stats.initialized;
        result.removed += stats.removed;
      }
    }
    if (scan) {
      if (online_log != nullptr) {
        online_log->scans.push_back({event.time, unknown, (multi ? hypotheses.front()->slam : slam).pose(),
                                     odometry_since_scan.delta, odometry_since_scan.covariance});
        odometry_since_scan = {};
      }
      ++scan_index;
    }
    filter_time += Clock::now() - t0;
    if (scan || event.time - last_record >= options.record_interval) {
      last_record = event.time;
      result.times.push_back(event.time);
      const RangeBearingSlam& current = multi ? hypotheses.front()->slam : slam;
      result.poses.push_back(current.pose());
      result.covariances.push_back(current.pose_covariance());
      if (const auto true_pose = truth.at(event.time)) {
        Eigen::Vector3d error = current.pose() - *true_pose;
        error.z() = wrap_angle(error.z());
        result.truth_times.push_back(event.time);
        result.truth_poses.push_back(*true_pose);
        result.estimates_at_truth.push_back(current.pose());
        result.nees.push_back(eval::normalized_error_squared(error, current.pose_covariance()));
      }
    }
    if (options.progress && i >= next_progress) {
      options.progress(static_cast<double>(i - start.first_event) /
                       static_cast<double>(total - start.first_event));
      next_progress = i + (total - start.first_event) / 20 + 1;
    }
  }
  result.filter_seconds = std::chrono::duration<double>(filter_time).count();
  if (known_map) {
    if (slam.filter().has_landmark(kCameraCalibrationId)) {
      result.camera_calibration = slam.filter().landmark_mean(kCameraCalibrationId);
    }
    return result;
  }

  if (multi) {
    // The cheapest hypothesis is the result: its map, labels and counters.
    const Hypothesis& best = *hypotheses.front();
    subjects_of = best.subjects_of;
    result.association_log = flatten(best.log);
    for (const auto& [id, histogram] : best.fused_of) {
      for (const auto& [subject, count] : histogram) assigned_readings.insert(assigned_readings.end(), static_cast<std::size_t>(count), {id, subject});
    }
    result.updates = best.counters.updates;
    result.rejected = best.counters.rejected;
    result.initialized = best.counters.initialized;
    result.downweighted = best.counters.downweighted;
    result.first_estimate_resets = best.counters.first_estimate_resets;
    result.withheld_readings = best.counters.withheld_readings;
    result.best_hypothesis_cost = best.cost;
    if (barcode_hypothesis) result.barcode_hypothesis_cost = barcode_hypothesis->cost;
  }
  const RangeBearingSlam& final_slam = multi ? hypotheses.front()->slam : slam;
  std::map<LandmarkId, int> majority;
  for (const auto& [id, histogram] : subjects_of) {
    long best = -1;
    for (const auto& [subject, count] : histogram) {
      if (count > best) {
        best = count;
        majority[id] = subject;
      }
    }
  }
  const auto median = [](std::vector<double>& v) {
    if (v.empty()) return 0.0;
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  result.median_nis_running_right = median(nis_right);
  result.median_nis_running_wrong = median(nis_wrong);
  for (const auto& [id, subject] : assigned_readings) {
    ++result.associated_readings;
    if (majority[id] != subject) ++result.wrong_associations;
  }
  for (MrclamAssociationRecord& record : result.association_log) {
    const auto label = majority.find(record.landmark);  // a refinement-held reading has no landmark
    record.landmark_label = label != majority.end() ? label->second : -1;
    record.wrong = !record.started_landmark && !record.withheld && record.landmark_label != record.subject;
  }
  if (final_slam.filter().has_landmark(kCameraCalibrationId)) {
    result.camera_calibration = final_slam.filter().landmark_mean(kCameraCalibrationId);
  }
  std::map<int, int> mapped_per_subject;
  for (const auto& slot : final_slam.filter().landmarks()) {
    if (slot.id == kCameraCalibrationId) continue;
    const bool barcode_ids = known_association && labels == nullptr;
    if (!barcode_ids && majority.contains(slot.id) && ++mapped_per_subject[majority[slot.id]] > 1) {
      ++result.duplicate_landmarks;
    }
    MrclamLandmarkEstimate estimate;
    estimate.id = slot.id;
    estimate.subject = barcode_ids              ? static_cast<int>(slot.id)
                       : majority.contains(slot.id) ? majority[slot.id]
                                                    : -1;
    estimate.mean = final_slam.filter().landmark_mean(slot.id);
    estimate.covariance = final_slam.filter().landmark_covariance(slot.id);
    if (const MrclamLandmark* landmark = dataset.landmark(estimate.subject)) {
      estimate.has_truth = true;
      estimate.truth = landmark->position;
    }
    result.landmarks.push_back(estimate);
  }
  return result;
}

}  // namespace

MrclamSlamResult run_mrclam_slam(const MrclamDataset& dataset, int robot, const MrclamSlamOptions& options) {
  // The refinement starts from the beam's labels; the single filter's log does not hold
  // every reading, so it runs without.
  if (options.association == MrclamAssociation::kKnown || options.refinement_rounds <= 0 || options.hypotheses < 2) {
    return run(dataset, robot, options, false);
  }
  OnlineLog online_log;
  const MrclamSlamResult online = run(dataset, robot, options, false, &online_log);

  // The beam's labels, image by image: its log holds one record per reading, in order.
  MrclamRefinementInput input;
  input.start_pose = online_log.start_pose;
  input.start_covariance = online_log.start_covariance;
  input.scans = online_log.scans;
  std::size_t next_record = 0;
  for (const MrclamScanRecord& scan : input.scans) {
    std::vector<LandmarkId> row;
    for (std::size_t k = 0; k < scan.z.size(); ++k, ++next_record) {
      if (next_record >= online.association_log.size()) throw std::logic_error("MRCLAM: the beam's log is short");
      const MrclamAssociationRecord& record = online.association_log[next_record];
      row.push_back(options.refinement_from_barcodes ? record.subject
                    : record.withheld                ? kHeldReading
                                                     : record.landmark);
    }
    input.labels.push_back(std::move(row));
  }
  for (const MrclamLandmarkEstimate& landmark : online.landmarks) input.landmarks.emplace_back(landmark.id, landmark.mean);
  if (options.refinement_from_barcodes) {  // diagnostic: the barcodes and the survey as the start
    input.landmarks.clear();
    for (const auto& l : dataset.landmarks) input.landmarks.emplace_back(l.subject, l.position);
  }
  const MrclamNoiseModel noise = options.noise;
  input.reading_noise = [noise](const Eigen::Vector2d& z) { return noise.reading_covariance(z); };
  input.error_correlation = {noise.range_error_correlation, noise.bearing_error_correlation};
  MrclamRefinementOptions refinement;
  refinement.shared_offsets = options.refinement_shared_offsets;
  refinement.rounds = options.refinement_rounds;
  refinement.abstain_ratio = options.refinement_abstain_ratio;
  refinement.gate_probability = options.gate_probability;
  refinement.merge_distance = options.refinement_merge_distance;
  refinement.flip_sweeps = options.refinement_flip_sweeps;
  refinement.visit_flip_sweeps = options.refinement_visit_flip_sweeps;
  refinement.odometry_variance_scale = options.refinement_odometry_variance_scale;
  refinement.reading_variance_scale = options.refinement_reading_variance_scale;
  refinement.odometry_huber_threshold = options.refinement_odometry_huber;
  refinement.ambiguity_ratio = options.refinement_ambiguity_ratio;
  refinement.ambiguity_span_segments = options.refinement_ambiguity_span_segments;
  const MrclamRefinementResult refined = refine_mrclam_associations(input, refinement);

  MrclamSlamOptions final_options = options;
  MrclamSlamResult result = run(dataset, robot, final_options, false, nullptr, &refined.labels);
  result.filter_seconds += online.filter_seconds;
  result.online_associated_readings = online.associated_readings;
  result.online_wrong_associations = online.wrong_associations;
  result.online_withheld_readings = online.withheld_readings;
  result.online_duplicate_landmarks = online.duplicate_landmarks;
  result.online_estimates_at_truth = online.estimates_at_truth;
  result.best_hypothesis_cost = online.best_hypothesis_cost;
  result.barcode_hypothesis_cost = online.barcode_hypothesis_cost;
  result.refinement_rounds = refined.rounds;
  result.refinement_changed = refined.changed_per_round;
  result.refinement_cost = refined.cost_per_round;
  result.refinement_odometry_cost = refined.odometry_cost_per_round;
  result.refinement_reading_cost = refined.reading_cost_per_round;
  result.refinement_paired = refined.paired_per_round;
  result.refinement_scans = static_cast<long>(input.scans.size());
  result.refinement_ambiguous_held = refined.ambiguous_held;
  result.refinement_ambiguity_alternatives_tried = refined.ambiguity_alternatives_tried;
  result.refinement_merged = refined.merged;
  result.refinement_dropped = refined.dropped;
  result.refinement_flips_tried = refined.flips_tried;
  result.refinement_flips_kept = refined.flips_kept;
  result.refinement_visit_flips_tried = refined.visit_flips_tried;
  result.refinement_visit_flips_kept = refined.visit_flips_kept;
  return result;
}

MrclamSlamResult run_mrclam_localization(const MrclamDataset& dataset, int robot,
                                         const MrclamSlamOptions& options) {
  return run(dataset, robot, options, true);
}

std::vector<Eigen::Vector3d> mrclam_dead_reckoning(const MrclamDataset& dataset, int robot,
                                                   const std::vector<double>& times,
                                                   const MrclamNoiseModel* corrections) {
  const MrclamEventStream stream =
      shifted_stream(dataset, robot, corrections != nullptr ? corrections->odometry_latency : 0.0);
  const PlanarPoseInterpolator truth(dataset.robot(robot).groundtruth, 0.25);
  const EventStart start = find_start(stream, truth, robot);
  std::vector<Eigen::Vector3d> poses;
  poses.reserve(times.size());
  Eigen::Vector3d pose = start.pose;
  Eigen::Vector2d command = Eigen::Vector2d::Zero();
  double last_time = stream.events[start.first_event].time;
  std::size_t next = start.first_event;
  for (double t : times) {
    while (next < stream.events.size() && stream.events[next].time <= t) {
      const auto& e = stream.events[next++];
      pose = models::unicycle_predict(pose, command, e.time - last_time);
      last_time = e.time;
      if (e.kind == MrclamEvent::Kind::kOdometry) {
        command = corrections != nullptr ? corrections->corrected_odometry(e.odometry) : e.odometry;
      }
    }
    poses.push_back(models::unicycle_predict(pose, command, std::max(0.0, t - last_time)));
  }
  return poses;
}

namespace {

double position_rmse(const Eigen::Matrix2Xd& estimate, const Eigen::Matrix2Xd& reference) {
  return std::sqrt((estimate - reference).colwise().squaredNorm().mean());
}

double aligned_position_rmse(const Eigen::Matrix2Xd& estimate, const Eigen::Matrix2Xd& reference,
                             Alignment2d* alignment_out = nullptr) {
  const Alignment2d alignment = umeyama_alignment_2d(estimate, reference, false);
  if (alignment_out != nullptr) *alignment_out = alignment;
  const Eigen::Matrix2Xd aligned = (alignment.rotation * estimate).colwise() + alignment.translation;
  return position_rmse(aligned, reference);
}

void positions(const std::vector<Eigen::Vector3d>& poses, Eigen::Matrix2Xd& out) {
  out.resize(2, static_cast<Eigen::Index>(poses.size()));
  for (std::size_t k = 0; k < poses.size(); ++k) out.col(static_cast<Eigen::Index>(k)) = poses[k].head<2>();
}

}  // namespace

double mrclam_ate_rmse(const MrclamSlamResult& result, const std::vector<Eigen::Vector3d>& poses_at_truth,
                       bool se2_aligned) {
  if (poses_at_truth.size() != result.truth_poses.size() || poses_at_truth.empty()) {
    throw std::invalid_argument("mrclam_ate_rmse: one pose per ground-truth time is needed");
  }
  Eigen::Matrix2Xd estimate, reference;
  positions(poses_at_truth, estimate);
  positions(result.truth_poses, reference);
  return se2_aligned ? aligned_position_rmse(estimate, reference) : position_rmse(estimate, reference);
}

MrclamRunMetrics mrclam_metrics(const MrclamSlamResult& result) {
  MrclamRunMetrics metrics;
  const std::size_t n = result.truth_poses.size();
  metrics.poses = n;
  if (n == 0) return metrics;
  Eigen::Matrix2Xd estimate, reference;
  positions(result.estimates_at_truth, estimate);
  positions(result.truth_poses, reference);
  metrics.ate_rmse = position_rmse(estimate, reference);
  Alignment2d alignment;
  metrics.ate_aligned_rmse = aligned_position_rmse(estimate, reference, &alignment);
  double raw = 0.0, moved = 0.0;
  for (const auto& l : result.landmarks) {
    if (!l.has_truth) continue;
    ++metrics.landmarks;
    raw += (l.mean - l.truth).squaredNorm();
    moved += (alignment.apply(l.mean) - l.truth).squaredNorm();
  }
  if (metrics.landmarks > 0) {
    metrics.landmark_rmse = std::sqrt(raw / static_cast<double>(metrics.landmarks));
    metrics.landmark_aligned_rmse = std::sqrt(moved / static_cast<double>(metrics.landmarks));
  }
  const double lo = chi_square_quantile(0.025, 3.0), hi = chi_square_quantile(0.975, 3.0);
  std::size_t inside = 0;
  double sum = 0.0;
  for (double v : result.nees) {
    inside += (v >= lo && v <= hi) ? 1 : 0;
    sum += v;
  }
  metrics.nees_mean = sum / static_cast<double>(result.nees.size());
  metrics.nees_fraction_in_band = static_cast<double>(inside) / static_cast<double>(result.nees.size());
  return metrics;
}

}  // namespace ekfslam::pipelines
