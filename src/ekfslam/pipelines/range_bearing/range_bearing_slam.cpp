#include "ekfslam/pipelines/range_bearing/range_bearing_slam.hpp"

#include "ekfslam/core/angles.hpp"
#include "ekfslam/core/chi_square.hpp"
#include "ekfslam/models/unicycle.hpp"

#include <Eigen/Cholesky>

namespace ekfslam::pipelines {

RangeBearingSlam::RangeBearingSlam(const RangeBearingSlamConfig& config,
                                   const Eigen::Vector3d& initial_pose,
                                   const Eigen::Matrix3d& initial_covariance)
    : config_(config), filter_(3) {
  filter_.set_platform(initial_pose, initial_covariance);
}

void RangeBearingSlam::wrap_heading() { filter_.set_mean_entry(2, wrap_angle(filter_.mean()(2))); }

void RangeBearingSlam::predict_unicycle(const Eigen::Vector2d& odometry, double dt) {
  Eigen::Matrix3d J_pose;
  Eigen::Matrix<double, 3, 2> J_control;
  const Eigen::Vector3d next =
      models::unicycle_predict(filter_.platform_mean(), odometry, dt, &J_pose, &J_control);
  const Eigen::Vector2d sigma(config_.sigma_speed, config_.sigma_turn_rate);
  const Eigen::Matrix3d Q = J_control * sigma.cwiseAbs2().asDiagonal() * J_control.transpose();
  filter_.predict(next, J_pose, Q);
}

void RangeBearingSlam::predict(const Eigen::Vector3d& new_pose, const Eigen::Matrix3d& F,
                               const Eigen::Matrix3d& Q) {
  filter_.predict(new_pose, F, Q);
  wrap_heading();
}

Eigen::Matrix2d RangeBearingSlam::noise_for(const Eigen::Vector2d& range_bearing) const {
  if (config_.measurement_noise) return config_.measurement_noise(range_bearing);
  return Eigen::Vector2d(config_.sigma_range * config_.sigma_range,
                         config_.sigma_bearing * config_.sigma_bearing)
      .asDiagonal();
}

LinearizedObservation RangeBearingSlam::linearize(LandmarkId id,
                                                  const Eigen::Vector2d& range_bearing) const {
  const auto& slot = filter_.landmark(id);
  Eigen::Matrix<double, 2, 3> J_pose;
  Eigen::Matrix2d J_landmark;
  const Eigen::Vector2d predicted = config_.sensor.observe(
      filter_.platform_mean(), filter_.mean().segment<2>(slot.offset), &J_pose, &J_landmark);
  LinearizedObservation obs;
  obs.innovation = models::RangeBearingSensor::residual(range_bearing, predicted);
  obs.H = {{0, 0, J_pose}, {0, slot.offset, J_landmark}};
  obs.R = noise_for(range_bearing);
  return obs;
}

void RangeBearingSlam::initialize_landmark(LandmarkId id, const Eigen::Vector2d& range_bearing) {
  Eigen::Matrix<double, 2, 3> G_pose;
  Eigen::Matrix2d G_z;
  const Eigen::Vector2d position =
      config_.sensor.inverse(filter_.platform_mean(), range_bearing, &G_pose, &G_z);
  filter_.add_landmark(id, position, G_pose, G_z, noise_for(range_bearing));
}

bool RangeBearingSlam::consider_new_landmark(LandmarkId id, const Eigen::Vector2d& range_bearing,
                                             double gate) {
  if (config_.confirmations_to_initialize <= 1) {
    initialize_landmark(id, range_bearing);
    return true;
  }
  Eigen::Matrix<double, 2, 3> G_pose;
  Eigen::Matrix2d G_z;
  const Eigen::Vector2d position =
      config_.sensor.inverse(filter_.platform_mean(), range_bearing, &G_pose, &G_z);
  const Eigen::Matrix2d covariance = G_pose * filter_.platform_covariance() * G_pose.transpose() +
                                     G_z * noise_for(range_bearing) * G_z.transpose();
  const auto it = candidates_.find(id);
  if (it == candidates_.end()) {
    candidates_.emplace(id, Candidate{position, covariance, 1});
    return false;
  }
  Candidate& candidate = it->second;
  // The two placements share the pose error, so C1 + C2 over-states the spread of
  // their difference: a lenient test, which is the safe side for a real landmark.
  const Eigen::Vector2d difference = position - candidate.position;
  const double d2 = difference.dot((candidate.covariance + covariance).ldlt().solve(difference));
  if (d2 > gate) {
    candidate = Candidate{position, covariance, 1};  // the older reading was the odd one out, or this one is
    return false;
  }
  if (++candidate.agreeing < config_.confirmations_to_initialize) return false;
  candidates_.erase(it);
  initialize_landmark(id, range_bearing);
  return true;
}

bool RangeBearingSlam::note_rejection(LandmarkId id, const Eigen::Vector2d& range_bearing,
                                      double gate) {
  if (config_.max_consecutive_rejections <= 0) return false;
  if (++consecutive_rejections_[id] < config_.max_consecutive_rejections) return false;
  consecutive_rejections_.erase(id);
  filter_.remove_landmark(id);
  consider_new_landmark(id, range_bearing, gate);
  return true;
}

ScanStatistics RangeBearingSlam::observe_known(const std::vector<RangeBearingReading>& readings) {
  ScanStatistics stats;
  const double gate = chi_square_quantile(config_.gate_probability, 2.0);
  std::vector<LinearizedObservation> batch;
  for (const auto& reading : readings) {
    if (!filter_.has_landmark(reading.landmark)) {
      if (consider_new_landmark(reading.landmark, reading.range_bearing, gate)) {
        ++stats.initialized;
      } else {
        ++stats.tentative;
      }
      continue;
    }
    LinearizedObservation obs = linearize(reading.landmark, reading.range_bearing);
    if (config_.batch_update) {
      // Gate each reading on its own before batching, so one outlier cannot spoil the batch.
      const double d2 = filter_.mahalanobis_squared(obs);
      if (d2 > gate) {
        ++stats.rejected;
        stats.removed += note_rejection(reading.landmark, reading.range_bearing, gate) ? 1 : 0;
        continue;
      }
      consecutive_rejections_.erase(reading.landmark);
      stats.nis_sum += d2;
      batch.push_back(std::move(obs));
      ++stats.updated;
      continue;
    }
    const PreparedUpdate prepared = filter_.prepare_update(std::move(obs));
    if (prepared.mahalanobis_squared > gate) {
      ++stats.rejected;
      stats.removed += note_rejection(reading.landmark, reading.range_bearing, gate) ? 1 : 0;
      continue;
    }
    consecutive_rejections_.erase(reading.landmark);
    filter_.apply_update(prepared, config_.covariance_form);
    wrap_heading();
    stats.nis_sum += prepared.mahalanobis_squared;
    ++stats.updated;
  }
  if (!batch.empty()) {
    filter_.update(stack_observations(batch), config_.covariance_form);
    wrap_heading();
  }
  return stats;
}

}  // namespace ekfslam::pipelines
