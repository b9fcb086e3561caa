#include "ekfslam/pipelines/range_bearing/sim2d_unknown.hpp"

#include <algorithm>
#include <cmath>
#include <ctime>
#include <limits>
#include <map>
#include <random>
#include <unordered_map>

namespace ekfslam::pipelines {

namespace {

double thread_seconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

}  // namespace

RangeBearingSlamConfig matched_unknown_config(const sim::Sim2dConfig& config) {
  RangeBearingSlamConfig slam = matched_slam_config(config);
  slam.max_range = config.max_range;
  slam.field_of_view = config.field_of_view;
  return slam;
}

Sim2dUnknownResult run_sim2d_unknown(const sim::Simulation2d& simulation,
                                     const RangeBearingSlamConfig& config, AssociationMethod method,
                                     const Eigen::Vector3d& initial_sigma) {
  // The same prior draw as run_sim2d_slam.
  std::mt19937_64 prior_rng(simulation.config.seed * 0x2545F4914F6CDD1DULL + 3);
  std::normal_distribution<double> normal;
  const Eigen::Vector3d initial_error(initial_sigma.x() * normal(prior_rng),
                                      initial_sigma.y() * normal(prior_rng),
                                      initial_sigma.z() * normal(prior_rng));
  RangeBearingSlam slam(config, simulation.world.initial_pose + initial_error,
                        initial_sigma.cwiseAbs2().asDiagonal());
  Sim2dUnknownResult result;
  const std::size_t n = simulation.steps.size();
  result.estimated_poses.reserve(n);
  result.true_poses.reserve(n);
  result.pose_covariances.reserve(n);
  result.assigned.reserve(n);
  result.tentative_ids.reserve(n);
  std::vector<Eigen::Vector2d> readings;
  double filter_time = 0.0;
  for (const auto& step : simulation.steps) {
    readings.clear();
    for (const auto& r : step.readings) {
      readings.push_back(r.range_bearing);
      result.outliers += r.outlier ? 1 : 0;
    }
    const double t0 = thread_seconds();
    slam.predict_unicycle(step.odometry, simulation.config.dt);
    ScanStatistics stats = slam.observe_unknown(readings, method);
    const double elapsed = thread_seconds() - t0;
    filter_time += elapsed;
    result.max_scan_seconds = std::max(result.max_scan_seconds, elapsed);
    result.association_seconds += stats.association_seconds;
    result.max_association_seconds =
        std::max(result.max_association_seconds, stats.association_seconds);
    result.readings += static_cast<long>(readings.size());
    result.updates += stats.updated;
    result.initialized += stats.initialized;
    result.rejected += stats.rejected;
    result.ambiguous += stats.ambiguous;
    result.removed += stats.removed;
    result.capped_scans += stats.association_complete ? 0 : 1;
    result.max_nodes = std::max(result.max_nodes, stats.association_nodes);
    result.total_nodes += stats.association_nodes;
    result.pairs_tested += stats.pairs_tested;
    result.assigned.push_back(std::move(stats.assigned));
    result.tentative_ids.push_back(std::move(stats.tentative_ids));
    result.estimated_poses.push_back(slam.pose());
    result.true_poses.push_back(step.true_pose);
    result.pose_covariances.push_back(slam.pose_covariance());
  }
  result.filter_seconds = filter_time;
  for (const auto& slot : slam.filter().landmarks()) {
    LandmarkEstimate estimate;
    estimate.id = slot.id;
    estimate.mean = slam.filter().landmark_mean(slot.id);
    estimate.covariance = slam.filter().landmark_covariance(slot.id);
    result.landmarks.push_back(estimate);
  }
  return result;
}

AssociationScore score_associations(const sim::Simulation2d& simulation,
                                    const Sim2dUnknownResult& result, double match_radius) {
  constexpr std::int64_t kClutter = -2;
  auto truth_of = [](const sim::SimulatedReading& r) {
    return r.outlier ? kClutter : r.landmark_index;
  };
  // Votes: filter landmark -> (true index -> readings).
  std::unordered_map<LandmarkId, std::map<std::int64_t, long>> votes;
  for (std::size_t k = 0; k < simulation.steps.size(); ++k) {
    const auto& readings = simulation.steps[k].readings;
    for (std::size_t i = 0; i < readings.size(); ++i) {
      const std::int64_t t = truth_of(readings[i]);
      if (result.assigned[k][i] >= 0) ++votes[result.assigned[k][i]][t];
      if (result.tentative_ids[k][i] >= 0) ++votes[result.tentative_ids[k][i]][t];
    }
  }
  std::unordered_map<LandmarkId, std::int64_t> truth;
  for (const auto& [id, tally] : votes) {
    std::int64_t best = kClutter;
    long most = -1;
    for (const auto& [t, count] : tally) {
      if (count > most) {
        most = count;
        best = t;
      }
    }
    truth[id] = best;
  }
  AssociationScore score;
  std::vector<char> seen(simulation.world.landmarks.size(), 0);
  for (std::size_t k = 0; k < simulation.steps.size(); ++k) {
    const auto& readings = simulation.steps[k].readings;
    for (std::size_t i = 0; i < readings.size(); ++i) {
      const auto& r = readings[i];
      if (!r.outlier) {
        ++score.good_readings;
        seen[static_cast<std::size_t>(r.landmark_index)] = 1;
      }
      const LandmarkId id = result.assigned[k][i];
      if (id < 0) continue;
      ++score.assigned;
      if (r.outlier) {
        ++score.wrong;
        ++score.outliers_assigned;
      } else if (truth.at(id) != r.landmark_index) {
        ++score.wrong;
      } else {
        ++score.good_paired;
      }
    }
  }
  for (const char s : seen) score.true_landmarks_seen += s ? 1 : 0;
  std::unordered_map<std::int64_t, int> maps_to;
  for (const auto& l : result.landmarks) {
    ++score.map_landmarks;
    const auto it = truth.find(l.id);
    const std::int64_t t = it == truth.end() ? kClutter : it->second;
    if (t == kClutter) ++score.clutter_landmarks;
    double nearest = std::numeric_limits<double>::infinity();
    for (const auto& p : simulation.world.landmarks)
      nearest = std::min(nearest, (p - l.mean).norm());
    if (nearest > match_radius) ++score.unmatched_landmarks;
    if (t != kClutter && ++maps_to[t] > 1) ++score.duplicate_landmarks;
  }
  double sse = 0.0;
  for (std::size_t k = 0; k < result.true_poses.size(); ++k) {
    sse += (result.estimated_poses[k] - result.true_poses[k]).head<2>().squaredNorm();
  }
  score.ate_rmse = result.true_poses.empty()
                       ? 0.0
                       : std::sqrt(sse / static_cast<double>(result.true_poses.size()));
  return score;
}

}  // namespace ekfslam::pipelines
