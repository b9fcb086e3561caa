#include "ekfslam/pipelines/mrclam/mrclam_slam.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <stdexcept>
#include <unordered_map>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/core/chi_square.hpp"
#include "ekfslam/eval/alignment.hpp"
#include "ekfslam/eval/consistency.hpp"
#include "ekfslam/models/unicycle.hpp"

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
  const Eigen::Vector2d variance = noise.odometry_noise_density(velocity) / dt;
  slam.predict(next, F, G * variance.asDiagonal() * G.transpose());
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

// The observation of a point at `landmark` (state block at `offset`, or a fixed map
// point when offset < 0) linearised at the given pose and landmark means.
LinearizedObservation linearize_at(const RangeBearingSlam& slam, const Eigen::Vector3d& pose,
                                   const Eigen::Vector2d& landmark, Eigen::Index offset,
                                   const Eigen::Vector2d& z, const Eigen::Matrix2d& R) {
  Eigen::Matrix<double, 2, 3> J_pose;
  Eigen::Matrix2d J_landmark;
  const Eigen::Vector2d predicted = slam.config().sensor.observe(pose, landmark, &J_pose, &J_landmark);
  LinearizedObservation obs;
  obs.innovation = models::RangeBearingSensor::residual(z, predicted);
  obs.H = {{0, 0, J_pose}};
  if (offset >= 0) obs.H.push_back({0, offset, J_landmark});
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

  /// Fuses one scan. With first-estimates Jacobians, `pre_update_pose` is set to the
  /// pose before the scan when the scan changed it (for the next prediction).
  void observe(RangeBearingSlam& slam, const std::vector<RangeBearingReading>& readings, MrclamSlamResult& result,
               std::optional<Eigen::Vector3d>& pre_update_pose) {
    std::vector<LinearizedObservation> batch;
    const Eigen::Vector3d prior_pose = slam.pose();
    bool updated = false;
    for (const auto& reading : readings) {
      const Eigen::Matrix2d R0 = slam.config().measurement_noise(reading.range_bearing);
      Eigen::Vector2d landmark;
      Eigen::Index offset = -1;
      Eigen::Matrix2d R = R0;
      if (map_ != nullptr) {
        const MrclamLandmark* truth = map_->landmark(static_cast<int>(reading.landmark));
        if (truth == nullptr) continue;
        landmark = truth->position;
        // The survey's own uncertainty, mapped into the reading.
        Eigen::Matrix<double, 2, 3> J_pose;
        Eigen::Matrix2d J_landmark;
        slam.config().sensor.observe(slam.pose(), landmark, &J_pose, &J_landmark);
        R += J_landmark * truth->std_dev.cwiseAbs2().asDiagonal() * J_landmark.transpose();
      } else if (!slam.filter().has_landmark(reading.landmark)) {
        slam.initialize_landmark(reading.landmark, reading.range_bearing);
        first_landmark_[reading.landmark] = slam.filter().landmark_mean(reading.landmark);
        ++result.initialized;
        continue;
      } else {
        offset = slam.filter().landmark(reading.landmark).offset;
        landmark = slam.filter().mean().segment<2>(offset);
      }
      LinearizedObservation obs = linearize_at(slam, slam.pose(), landmark, offset, reading.range_bearing, R);
      // Gate on the Jacobians at the current estimate.
      const double d2 = slam.filter().mahalanobis_squared(obs);
      if (d2 > gate_) {
        ++result.rejected;
        continue;
      }
      if (options_.first_estimates_jacobians) {
        // Jacobians at the first estimates (pose before this scan, landmark as first
        // placed); the innovation stays at the current estimate.
        Eigen::Vector2d first = landmark;
        if (offset >= 0) {
          // A first estimate the landmark has since moved far from would linearise
          // badly (FEJ's weak spot after a poor initialisation): re-anchor it.
          Eigen::Vector2d& anchor = first_landmark_.at(reading.landmark);
          if ((anchor - landmark).norm() > options_.first_estimate_reset_distance) {
            anchor = landmark;
            ++result.first_estimate_resets;
          }
          first = anchor;
        }
        obs.H = linearize_at(slam, prior_pose, first, offset, reading.range_bearing, R).H;
      }
      double inflation = 1.0;
      if (d2 > robust_) {
        // Huber: beyond the threshold the weight falls as 1/|residual|, i.e. the
        // noise grows as NIS / threshold.
        inflation = std::sqrt(d2 / robust_);
        ++result.downweighted;
      }
      R = R * inflation;
      obs.R = R;
      ++result.updates;
      updated = true;
      if (options_.batch_update) {
        batch.push_back(std::move(obs));
        continue;
      }
      if (options_.iterations <= 1 || options_.first_estimates_jacobians) {
        slam.filter().update(std::move(obs), options_.covariance_form);
      } else {
        iterated_update(slam, landmark, offset, reading.range_bearing, R);
      }
      slam.filter().set_mean_entry(2, wrap_angle(slam.filter().mean()(2)));
    }
    if (!batch.empty()) {
      slam.filter().update(stack_observations(batch), options_.covariance_form);
      slam.filter().set_mean_entry(2, wrap_angle(slam.filter().mean()(2)));
    }
    if (updated && options_.first_estimates_jacobians && map_ == nullptr) pre_update_pose = prior_pose;
  }

 private:
  // Iterated EKF (Gauss-Newton on the posterior): relinearise at the latest iterate,
  // always correcting the prior. The state is small (3 + 2 x 15), so copying the
  // filter is cheap.
  void iterated_update(RangeBearingSlam& slam, const Eigen::Vector2d& prior_landmark, Eigen::Index offset,
                       const Eigen::Vector2d& z, const Eigen::Matrix2d& R) {
    const EkfSlam prior = slam.filter();
    const Eigen::Vector3d pose0 = prior.platform_mean();
    Eigen::Vector3d pose = pose0;
    Eigen::Vector2d landmark = prior_landmark;
    EkfSlam posterior = prior;
    for (int i = 0; i < options_.iterations; ++i) {
      LinearizedObservation obs = linearize_at(slam, pose, landmark, offset, z, R);
      // v_i = z - h(x_i) - H_i (x_0 - x_i)
      Eigen::Vector3d dpose = pose0 - pose;
      dpose.z() = wrap_angle(dpose.z());
      Eigen::VectorXd correction = obs.H[0].J * dpose;
      if (offset >= 0) correction += obs.H[1].J * (prior_landmark - landmark);
      obs.innovation -= correction;
      obs.innovation(1) = wrap_angle(obs.innovation(1));
      posterior = prior;
      posterior.update(std::move(obs), options_.covariance_form);
      pose = posterior.platform_mean();
      if (offset >= 0) landmark = posterior.mean().segment<2>(offset);
    }
    slam.filter() = posterior;
  }

  const MrclamSlamOptions& options_;
  const MrclamDataset* map_;
  std::unordered_map<LandmarkId, Eigen::Vector2d> first_landmark_;
  double gate_;
  double robust_;
};

MrclamSlamResult run(const MrclamDataset& dataset, int robot, const MrclamSlamOptions& options, bool known_map) {
  const MrclamNoiseModel& noise = options.noise;
  const MrclamEventStream stream = shifted_stream(dataset, robot, noise.odometry_latency);
  const PlanarPoseInterpolator truth(dataset.robot(robot).groundtruth, 0.25);
  const EventStart start = find_start(stream, truth, robot);

  RangeBearingSlamConfig config;
  config.gate_probability = options.gate_probability;
  config.measurement_noise = [noise](const Eigen::Vector2d& z) {
    const double sr = noise.range_sigma(z.x());
    return Eigen::Vector2d(sr * sr, noise.bearing_sigma * noise.bearing_sigma).asDiagonal().toDenseMatrix();
  };
  // The camera sees about +-30 deg out to ~6 m (checked on the data: no sighting
  // beyond 6.2 m or 31 deg); landmarks predicted outside it are not candidates.
  config.max_range = 6.5;
  config.field_of_view = deg_to_rad(70.0);
  config.covariance_form = options.covariance_form;
  config.batch_update = options.batch_update;
  RangeBearingSlam slam(config, start.pose, Eigen::Vector3d(1e-3, 1e-3, 1e-3).cwiseAbs2().asDiagonal());
  KnownAssociationUpdater updater(options, known_map ? &dataset : nullptr);

  MrclamSlamResult result;
  result.robot = robot;
  result.stream_counts = stream.counts;
  result.events = stream.events.size() - start.first_event;
  // Barcode subject histogram per filter landmark, to score unknown association.
  std::map<LandmarkId, std::map<int, long>> subjects_of;
  std::vector<std::pair<LandmarkId, int>> assigned_readings;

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
  const bool known_association = known_map || options.association == MrclamAssociation::kKnown;
  for (std::size_t i = start.first_event; i < total; ++i) {
    const MrclamEvent& event = stream.events[i];
    const auto t0 = Clock::now();
    predict(slam, velocity, event.time - last_time, noise, pre_update_pose);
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
      if (known_association) {
        updater.observe(slam, known, result, pre_update_pose);
      } else {
        const ScanStatistics stats =
            slam.observe_unknown(unknown, options.association == MrclamAssociation::kJcbb
                                              ? AssociationMethod::kJcbb
                                              : AssociationMethod::kNearestNeighbour);
        for (std::size_t k = 0; k < unknown.size(); ++k) {
          const LandmarkId tentative = k < stats.tentative_ids.size() ? stats.tentative_ids[k] : -1;
          const LandmarkId mapped = k < stats.assigned.size() ? stats.assigned[k] : -1;
          if (tentative >= 0) ++subjects_of[tentative][unknown_subjects[k]];
          if (mapped >= 0) {
            ++subjects_of[mapped][unknown_subjects[k]];
            assigned_readings.emplace_back(mapped, unknown_subjects[k]);
          }
        }
        result.updates += stats.updated;
        result.rejected += stats.rejected;
        result.initialized += stats.initialized;
        result.removed += stats.removed;
      }
    }
    filter_time += Clock::now() - t0;
    if (scan || event.time - last_record >= options.record_interval) {
      last_record = event.time;
      result.times.push_back(event.time);
      result.poses.push_back(slam.pose());
      result.covariances.push_back(slam.pose_covariance());
      if (const auto true_pose = truth.at(event.time)) {
        Eigen::Vector3d error = slam.pose() - *true_pose;
        error.z() = wrap_angle(error.z());
        result.truth_times.push_back(event.time);
        result.truth_poses.push_back(*true_pose);
        result.estimates_at_truth.push_back(slam.pose());
        result.nees.push_back(eval::normalized_error_squared(error, slam.pose_covariance()));
      }
    }
    if (options.progress && i >= next_progress) {
      options.progress(static_cast<double>(i - start.first_event) /
                       static_cast<double>(total - start.first_event));
      next_progress = i + (total - start.first_event) / 20 + 1;
    }
  }
  result.filter_seconds = std::chrono::duration<double>(filter_time).count();
  if (known_map) return result;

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
  for (const auto& [id, subject] : assigned_readings) {
    ++result.associated_readings;
    if (majority[id] != subject) ++result.wrong_associations;
  }
  for (const auto& slot : slam.filter().landmarks()) {
    MrclamLandmarkEstimate estimate;
    estimate.id = slot.id;
    estimate.subject = known_association        ? static_cast<int>(slot.id)
                       : majority.contains(slot.id) ? majority[slot.id]
                                                    : -1;
    estimate.mean = slam.filter().landmark_mean(slot.id);
    estimate.covariance = slam.filter().landmark_covariance(slot.id);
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
  return run(dataset, robot, options, false);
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

double mrclam_ate_rmse(const MrclamSlamResult& result, const std::vector<Eigen::Vector3d>& poses_at_truth) {
  if (poses_at_truth.size() != result.truth_poses.size() || poses_at_truth.empty()) {
    throw std::invalid_argument("mrclam_ate_rmse: one pose per ground-truth time is needed");
  }
  double sum = 0.0;
  for (std::size_t k = 0; k < poses_at_truth.size(); ++k) {
    sum += (poses_at_truth[k].head<2>() - result.truth_poses[k].head<2>()).squaredNorm();
  }
  return std::sqrt(sum / static_cast<double>(poses_at_truth.size()));
}

MrclamRunMetrics mrclam_metrics(const MrclamSlamResult& result) {
  MrclamRunMetrics metrics;
  const std::size_t n = result.truth_poses.size();
  metrics.poses = n;
  if (n == 0) return metrics;
  Eigen::Matrix2Xd estimate(2, n), reference(2, n);
  for (std::size_t k = 0; k < n; ++k) {
    estimate.col(static_cast<Eigen::Index>(k)) = result.estimates_at_truth[k].head<2>();
    reference.col(static_cast<Eigen::Index>(k)) = result.truth_poses[k].head<2>();
  }
  metrics.ate_rmse = std::sqrt((estimate - reference).colwise().squaredNorm().mean());
  const Alignment2d alignment = umeyama_alignment_2d(estimate, reference, false);
  Eigen::Matrix2Xd aligned = (alignment.rotation * estimate).colwise() + alignment.translation;
  metrics.ate_aligned_rmse = std::sqrt((aligned - reference).colwise().squaredNorm().mean());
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
