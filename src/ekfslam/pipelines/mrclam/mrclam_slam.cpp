#include "ekfslam/pipelines/mrclam/mrclam_slam.hpp"

#include <fmt/format.h>

#include <chrono>
#include <cmath>
#include <stdexcept>

#include "ekfslam/core/angles.hpp"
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
// time however finely the odometry is sampled.
void predict(RangeBearingSlam& slam, const Eigen::Vector2d& command, double dt,
             const MrclamNoiseModel& noise) {
  if (dt <= 0.0) return;
  Eigen::Matrix3d F;
  Eigen::Matrix<double, 3, 2> G;
  const Eigen::Vector3d next = models::unicycle_predict(slam.pose(), command, dt, &F, &G);
  const Eigen::Vector2d variance(noise.speed_noise_density / dt, noise.turn_rate_noise_density / dt);
  slam.predict(next, F, G * variance.asDiagonal() * G.transpose());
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

}  // namespace

MrclamSlamResult run_mrclam_slam(const MrclamDataset& dataset, int robot, const MrclamSlamOptions& options) {
  const MrclamEventStream stream = mrclam_event_stream(dataset, robot);
  const PlanarPoseInterpolator truth(dataset.robot(robot).groundtruth, 0.25);
  const EventStart start = find_start(stream, truth, robot);

  const MrclamNoiseModel& noise = options.noise;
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
  RangeBearingSlam slam(config, start.pose, Eigen::Vector3d(1e-3, 1e-3, 1e-3).cwiseAbs2().asDiagonal());

  MrclamSlamResult result;
  result.robot = robot;
  result.stream_counts = stream.counts;
  result.events = stream.events.size() - start.first_event;
  // Barcode subject histogram per filter landmark, to score unknown association.
  std::map<LandmarkId, std::map<int, long>> subjects_of;
  std::vector<std::pair<LandmarkId, int>> assigned_readings;

  Eigen::Vector2d command = Eigen::Vector2d::Zero();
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
    predict(slam, command, event.time - last_time, noise);
    last_time = event.time;
    bool scan = false;
    if (event.kind == MrclamEvent::Kind::kOdometry) {
      command = event.odometry;
    } else {
      scan = true;
      known.clear();
      unknown.clear();
      unknown_subjects.clear();
      for (const auto& s : event.scan) {
        if (s.is_robot) continue;
        const Eigen::Vector2d z(noise.corrected_range(s.range_bearing.x()), s.range_bearing.y());
        known.push_back({s.subject, z});
        unknown.push_back(z);
        unknown_subjects.push_back(s.subject);
      }
      result.readings += static_cast<long>(known.size());
      ScanStatistics stats;
      if (options.association == MrclamAssociation::kKnown) {
        stats = slam.observe_known(known);
      } else {
        stats = slam.observe_unknown(unknown, options.association == MrclamAssociation::kJcbb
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
      }
      result.updates += stats.updated;
      result.rejected += stats.rejected;
      result.initialized += stats.initialized;
      result.removed += stats.removed;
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
    estimate.subject = options.association == MrclamAssociation::kKnown ? static_cast<int>(slot.id)
                       : majority.contains(slot.id)                      ? majority[slot.id]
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

std::vector<Eigen::Vector3d> mrclam_dead_reckoning(const MrclamDataset& dataset, int robot,
                                                   const std::vector<double>& times) {
  const MrclamEventStream stream = mrclam_event_stream(dataset, robot);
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
      if (e.kind == MrclamEvent::Kind::kOdometry) command = e.odometry;
    }
    poses.push_back(models::unicycle_predict(pose, command, t - last_time));
  }
  return poses;
}

}  // namespace ekfslam::pipelines
