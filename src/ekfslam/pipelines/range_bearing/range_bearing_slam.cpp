#include "ekfslam/pipelines/range_bearing/range_bearing_slam.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <ctime>
#include <unordered_set>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/core/chi_square.hpp"
#include "ekfslam/models/unicycle.hpp"

namespace ekfslam::pipelines {

namespace {

// CPU time of the calling thread: per-scan costs stay meaningful on a loaded machine.
double thread_seconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

// The covariance of the state entries `indices` (symmetric, |indices|^2).
Eigen::MatrixXd gather_covariance(const EkfSlam& filter, const std::vector<Eigen::Index>& indices) {
  const auto k = static_cast<Eigen::Index>(indices.size());
  Eigen::MatrixXd gathered(k, k);
  for (Eigen::Index j = 0; j < k; ++j) {
    // One full column (O(n)), then the rows wanted; entries (i, j) and (j, i) are the
    // same stored number, so the result is exactly symmetric.
    const Eigen::MatrixXd column =
        filter.covariance_columns(indices[static_cast<std::size_t>(j)], 1);
    for (Eigen::Index i = 0; i < k; ++i)
      gathered(i, j) = column(indices[static_cast<std::size_t>(i)], 0);
  }
  return gathered;
}

Eigen::MatrixXd gather_covariance(const CompressedEkfSlam& filter,
                                  const std::vector<Eigen::Index>& indices) {
  return filter.covariance_of(indices);
}

}  // namespace

template <class Filter>
BasicRangeBearingSlam<Filter>::BasicRangeBearingSlam(const RangeBearingSlamConfig& config,
                                                     const Eigen::Vector3d& initial_pose,
                                                     const Eigen::Matrix3d& initial_covariance)
    : config_(config), filter_(3) {
  filter_.set_platform(initial_pose, initial_covariance);
}

// The platform mean, not mean(): the compressed filter's mean() first applies the
// pending correction of the whole map, O(n).
template <class Filter>
void BasicRangeBearingSlam<Filter>::wrap_heading() {
  filter_.set_mean_entry(2, wrap_angle(filter_.platform_mean()(2)));
}

template <class Filter>
void BasicRangeBearingSlam<Filter>::predict_unicycle(const Eigen::Vector2d& odometry, double dt) {
  Eigen::Matrix3d J_pose;
  Eigen::Matrix<double, 3, 2> J_control;
  const Eigen::Vector3d next =
      models::unicycle_predict(filter_.platform_mean(), odometry, dt, &J_pose, &J_control);
  const Eigen::Vector2d sigma(config_.sigma_speed, config_.sigma_turn_rate);
  const Eigen::Matrix3d Q = J_control * sigma.cwiseAbs2().asDiagonal() * J_control.transpose();
  filter_.predict(next, J_pose, Q);
}

template <class Filter>
void BasicRangeBearingSlam<Filter>::predict(const Eigen::Vector3d& new_pose,
                                            const Eigen::Matrix3d& F, const Eigen::Matrix3d& Q) {
  filter_.predict(new_pose, F, Q);
  wrap_heading();
}

template <class Filter>
Eigen::Matrix2d BasicRangeBearingSlam<Filter>::noise_for(
    const Eigen::Vector2d& range_bearing) const {
  if (config_.measurement_noise) return config_.measurement_noise(range_bearing);
  return Eigen::Vector2d(config_.sigma_range * config_.sigma_range,
                         config_.sigma_bearing * config_.sigma_bearing)
      .asDiagonal();
}

template <class Filter>
LinearizedObservation BasicRangeBearingSlam<Filter>::linearize_at(
    LandmarkId /*id*/, const Eigen::Vector2d& landmark_mean, Eigen::Index column,
    const Eigen::Vector2d& range_bearing) const {
  Eigen::Matrix<double, 2, 3> J_pose;
  Eigen::Matrix2d J_landmark;
  const Eigen::Vector2d predicted =
      config_.sensor.observe(filter_.platform_mean(), landmark_mean, &J_pose, &J_landmark);
  LinearizedObservation obs;
  obs.innovation = models::RangeBearingSensor::residual(range_bearing, predicted);
  obs.H = {{0, 0, J_pose}, {0, column, J_landmark}};
  obs.R = noise_for(range_bearing);
  return obs;
}

template <class Filter>
LinearizedObservation BasicRangeBearingSlam<Filter>::linearize(
    LandmarkId id, const Eigen::Vector2d& range_bearing) const {
  // landmark_mean, not mean(): see wrap_heading.
  return linearize_at(id, filter_.landmark_mean(id), filter_.landmark(id).offset, range_bearing);
}

template <class Filter>
void BasicRangeBearingSlam<Filter>::initialize_landmark(LandmarkId id,
                                                        const Eigen::Vector2d& range_bearing) {
  Eigen::Matrix<double, 2, 3> G_pose;
  Eigen::Matrix2d G_z;
  const Eigen::Vector2d position =
      config_.sensor.inverse(filter_.platform_mean(), range_bearing, &G_pose, &G_z);
  filter_.add_landmark(id, position, G_pose, G_z, noise_for(range_bearing));
}

template <class Filter>
bool BasicRangeBearingSlam<Filter>::consider_new_landmark(LandmarkId id,
                                                          const Eigen::Vector2d& range_bearing,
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
    // The older reading was the odd one out, or this one is.
    candidate = Candidate{position, covariance, 1};
    return false;
  }
  if (++candidate.agreeing < config_.confirmations_to_initialize) return false;
  candidates_.erase(it);
  initialize_landmark(id, range_bearing);
  return true;
}

template <class Filter>
bool BasicRangeBearingSlam<Filter>::note_rejection(LandmarkId id,
                                                   const Eigen::Vector2d& range_bearing,
                                                   double gate) {
  if (config_.max_consecutive_rejections <= 0) return false;
  if (++consecutive_rejections_[id] < config_.max_consecutive_rejections) return false;
  consecutive_rejections_.erase(id);
  filter_.remove_landmark(id);
  consider_new_landmark(id, range_bearing, gate);
  return true;
}

template <class Filter>
ScanStatistics BasicRangeBearingSlam<Filter>::observe_known(
    const std::vector<RangeBearingReading>& readings) {
  ScanStatistics stats;
  const double gate = association::chi_square_gate(config_.gate_probability, 2);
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

// ---------------------------------------------------------------------------
// Unknown correspondences.

template <class Filter>
void BasicRangeBearingSlam<Filter>::place_reading(const Eigen::Vector2d& range_bearing,
                                                  Eigen::Vector2d& position,
                                                  Eigen::Matrix2d& covariance) const {
  Eigen::Matrix<double, 2, 3> G_pose;
  Eigen::Matrix2d G_z;
  position = config_.sensor.inverse(filter_.platform_mean(), range_bearing, &G_pose, &G_z);
  covariance = G_pose * filter_.platform_covariance() * G_pose.transpose() +
               G_z * noise_for(range_bearing) * G_z.transpose();
}

template <class Filter>
LandmarkId BasicRangeBearingSlam<Filter>::allocate_id() {
  while (filter_.has_landmark(next_id_)) ++next_id_;
  return next_id_++;
}

template <class Filter>
ScanStatistics BasicRangeBearingSlam<Filter>::observe_unknown(
    const std::vector<Eigen::Vector2d>& readings, AssociationMethod method) {
  ++scan_;
  const double start = thread_seconds();
  ScanStatistics stats;
  const std::size_t n = readings.size();
  stats.assigned.assign(n, -1);
  stats.fused_nis.assign(n, 0.0);
  stats.tentative_ids.assign(n, -1);
  const double gate = association::chi_square_gate(config_.gate_probability, 2);

  // 1. Candidates: mapped landmarks near the footprint (a Euclidean pre-selection,
  //    O(landmarks) cheap tests, so a map of hundreds costs little), and which of
  //    them the sensor should see (prediction inside the footprint shrunk by 2 sigma).
  const Eigen::Vector3d sensor = config_.sensor.sensor_pose(filter_.platform_mean());
  const double half_fov = 0.5 * config_.field_of_view;
  const bool full_circle = config_.field_of_view >= 2.0 * std::numbers::pi;
  const bool footprint_known = std::isfinite(config_.max_range) || !full_circle;
  std::vector<LandmarkId> candidates;
  std::vector<Eigen::Vector2d> candidate_range_bearing;
  const auto mean = filter_.mean();  // one O(n) catch-up of the compressed filter per scan
  for (const LandmarkSlot& slot : filter_.landmarks()) {
    const Eigen::Vector2d relative = mean.template segment<2>(slot.offset) - sensor.head<2>();
    const double distance = relative.norm();
    if (distance > config_.max_range + config_.candidate_margin) continue;
    if (distance <= 10.0 * models::RangeBearingSensor::kMinimumRange) continue;
    const double bearing = wrap_angle(std::atan2(relative.y(), relative.x()) - sensor.z());
    if (!full_circle) {
      const double slack = distance > config_.candidate_margin
                               ? std::asin(config_.candidate_margin / distance)
                               : std::numbers::pi;
      if (std::abs(bearing) > half_fov + slack) continue;
    }
    candidates.push_back(slot.id);
    candidate_range_bearing.emplace_back(distance, bearing);
  }
  // The association reads only the covariance blocks of the pose and the candidates,
  // so it runs on their joint marginal, copied once into a small filter whose
  // "platform" is [pose | candidate 1 | candidate 2 | ...]: the same numbers, read
  // from a (3 + 2k)^2 matrix instead of per-pair block reads of the whole filter (for
  // the compressed filter those would each cost O(nz)).
  std::unordered_map<LandmarkId, Eigen::Index> marginal_column;
  std::vector<Eigen::Index> state_indices = {0, 1, 2};
  Eigen::VectorXd marginal_mean(3 + 2 * static_cast<Eigen::Index>(candidates.size()));
  marginal_mean.head<3>() = mean.template head<3>();
  for (const LandmarkId id : candidates) {
    const Eigen::Index offset = filter_.landmark(id).offset;
    const auto column = static_cast<Eigen::Index>(state_indices.size());
    marginal_column.emplace(id, column);
    marginal_mean.segment<2>(column) = mean.template segment<2>(offset);
    state_indices.push_back(offset);
    state_indices.push_back(offset + 1);
  }
  EkfSlam marginal(static_cast<Eigen::Index>(state_indices.size()));
  marginal.set_platform(marginal_mean, gather_covariance(filter_, state_indices));
  const auto linearize_marginal = [&](LandmarkId id, const Eigen::Vector2d& range_bearing) {
    const Eigen::Index column = marginal_column.at(id);
    return linearize_at(id, marginal_mean.segment<2>(column), column, range_bearing);
  };
  std::vector<LandmarkId> expected;  // predicted in view
  for (std::size_t c = 0; footprint_known && c < candidates.size(); ++c) {
    const double distance = candidate_range_bearing[c].x();
    const double bearing = candidate_range_bearing[c].y();
    const Eigen::Matrix2d S = marginal.innovation_covariance(
        linearize_marginal(candidates[c], candidate_range_bearing[c]));
    const double sigma_range = std::sqrt(S(0, 0));
    const double sigma_bearing = std::sqrt(S(1, 1));
    if (distance + 2.0 * sigma_range <= config_.max_range &&
        (full_circle || std::abs(bearing) + 2.0 * sigma_bearing <= half_fov)) {
      expected.push_back(candidates[c]);
    }
  }

  // 2. Individual compatibility, then the association proper. A reading with no
  //    usable range (noise can push a very close one below zero) is rejected.
  std::vector<char> usable(n, 0);
  for (std::size_t i = 0; i < n; ++i) {
    usable[i] = readings[i].allFinite() &&
                readings[i].x() > 10.0 * models::RangeBearingSensor::kMinimumRange;
  }
  std::vector<Eigen::Vector2d> placed(n, Eigen::Vector2d::Zero());
  if (std::isfinite(config_.association_radius)) {
    for (std::size_t i = 0; i < n; ++i) {
      if (usable[i]) placed[i] = config_.sensor.inverse(filter_.platform_mean(), readings[i]);
    }
  }
  association::CompatibilityOptions options;
  options.gate_probability = config_.gate_probability;
  options.max_candidates_per_reading = config_.max_candidates_per_reading;
  if (std::isfinite(config_.association_radius)) {
    const double r2 = config_.association_radius * config_.association_radius;
    // r2 by value: the filter runs after this block has ended.
    options.pair_filter = [&, r2](std::size_t i, LandmarkId id) {
      return (marginal_mean.segment<2>(marginal_column.at(id)) - placed[i]).squaredNorm() <= r2;
    };
  }
  const association::LinearizeFunction linearize_pair =
      [&](std::size_t i, LandmarkId id) -> std::optional<LinearizedObservation> {
    if (!usable[i]) return std::nullopt;
    return linearize_marginal(id, readings[i]);
  };
  const association::CompatibilityTable table =
      association::individual_compatibility(marginal, n, candidates, linearize_pair, options);
  const association::Association chosen =
      association::associate(marginal, table, method, config_.jcbb);
  stats.pairs_tested = table.pairs_tested;
  stats.association_nodes = chosen.nodes;
  stats.association_complete = chosen.complete;
  stats.association_seconds = thread_seconds() - start;

  // 3. Updates.
  std::unordered_map<LandmarkId, int> detected;
  std::vector<char> to_tentative(n, 0);  // paired, outside the fusion gate
  if (config_.batch_update) {
    if (chosen.pairings > 0) {
      // The table's Jacobians point into the marginal: the same linearisation with
      // the filter's columns.
      std::vector<LinearizedObservation> paired;
      for (std::size_t i = 0; i < n; ++i) {
        if (chosen.candidate_of_reading[i] >= 0) {
          paired.push_back(linearize(chosen.landmark_of_reading[i], readings[i]));
          if (config_.update_noise) {
            paired.back().R =
                config_.update_noise(chosen.landmark_of_reading[i], readings[i], paired.back().R);
          }
        }
      }
      filter_.update(stack_observations(paired), config_.covariance_form);
      wrap_heading();
    }
    for (std::size_t i = 0; i < n; ++i) {
      if (chosen.candidate_of_reading[i] < 0) continue;
      stats.assigned[i] = chosen.landmark_of_reading[i];
      stats.nis_sum += chosen.chosen(table, i).distance_squared;
      ++stats.updated;
      ++detected[stats.assigned[i]];
    }
  } else {
    const bool conservative = config_.ambiguity_likelihood_ratio > 0.0;
    const double fusion_gate =
        config_.fusion_gate_probability < 1.0
            ? association::chi_square_gate(config_.fusion_gate_probability, 2)
            : std::numeric_limits<double>::infinity();
    const double log_ratio = conservative ? std::log(config_.ambiguity_likelihood_ratio) : 0.0;
    // Log-likelihood of reading i as landmark id at the current mean (default noise).
    const auto log_likelihood = [&](std::size_t i, LandmarkId id) {
      const LinearizedObservation obs = linearize(id, readings[i]);
      const Eigen::MatrixXd S = filter_.innovation_covariance(obs);
      const Eigen::LDLT<Eigen::MatrixXd> ldlt(S);
      return -0.5 * obs.innovation.dot(ldlt.solve(obs.innovation)) -
             0.5 * ldlt.vectorD().array().log().sum();
    };
    // The margin of a pairing in the table: its log-likelihood minus the best other's.
    const auto table_margin = [&](std::size_t i) {
      const auto& list = table.candidates[i];
      const auto chosen_index = static_cast<std::size_t>(chosen.candidate_of_reading[i]);
      const auto ll = [](const association::Candidate& c) {
        return -0.5 * c.distance_squared -
               0.5 * Eigen::LDLT<Eigen::MatrixXd>(c.S).vectorD().array().log().sum();
      };
      double best_other = -std::numeric_limits<double>::infinity();
      for (std::size_t c = 0; c < list.size(); ++c) {
        if (c != chosen_index) best_other = std::max(best_other, ll(list[c]));
      }
      return ll(list[chosen_index]) - best_other;
    };
    std::vector<std::size_t> order;
    std::vector<double> margin(n, 0.0);
    for (std::size_t i = 0; i < n; ++i) {
      if (chosen.landmark_of_reading[i] == association::kNoLandmark) continue;
      order.push_back(i);
      if (conservative) margin[i] = table_margin(i);
    }
    if (conservative) {
      std::stable_sort(order.begin(), order.end(),
                       [&](std::size_t a, std::size_t b) { return margin[a] > margin[b]; });
    }
    for (const std::size_t i : order) {
      const LandmarkId id = chosen.landmark_of_reading[i];
      if (conservative && table.candidates[i].size() > 1) {
        const double chosen_ll = log_likelihood(i, id);
        bool ambiguous = false;
        for (const association::Candidate& c : table.candidates[i]) {
          if (c.landmark == id) continue;
          if (log_likelihood(i, c.landmark) >= chosen_ll - log_ratio) {
            ambiguous = true;
            break;
          }
        }
        if (ambiguous) {
          ++stats.withheld;
          ++detected[id];  // seen, most likely: keeps it out of the seldom-seen removal
          continue;
        }
      }
      // Re-linearised at the mean the previous readings of the scan left.
      LinearizedObservation obs = linearize(id, readings[i]);
      if (config_.update_noise) obs.R = config_.update_noise(id, readings[i], obs.R);
      const PreparedUpdate prepared = filter_.prepare_update(std::move(obs));
      if (!(prepared.mahalanobis_squared <= gate)) {
        ++stats.rejected;  // paired at the prior, incompatible after the scan's other readings
        continue;
      }
      const auto last = last_fused_scan_.find(id);
      const bool recent = config_.fusion_gate_recent_scans <= 0 ||
                          (last != last_fused_scan_.end() &&
                           scan_ - last->second <= config_.fusion_gate_recent_scans);
      if (recent && prepared.mahalanobis_squared > fusion_gate) {
        ++stats.withheld;
        ++detected[id];
        to_tentative[i] = config_.withheld_to_tentative ? 1 : 0;
        continue;
      }
      filter_.apply_update(prepared, config_.covariance_form);
      wrap_heading();
      stats.assigned[i] = id;
      stats.fused_nis[i] = prepared.mahalanobis_squared;
      last_fused_scan_[id] = scan_;
      stats.nis_sum += prepared.mahalanobis_squared;
      ++stats.updated;
      ++detected[id];
    }
  }

  // 4. Seldom-seen removal, judged on the scans in which a landmark should have been seen.
  if (footprint_known) {
    for (const LandmarkId id : expected) {
      Visibility& v = visibility_[id];
      ++v.visible;
      if (detected.contains(id)) ++v.detected;
    }
    for (const auto& [id, count] : detected) {
      if (std::find(expected.begin(), expected.end(), id) == expected.end()) {
        Visibility& v = visibility_[id];  // seen although predicted just outside the footprint
        ++v.visible;
        ++v.detected;
      }
    }
    if (config_.detection_min_visible > 0) {
      for (const LandmarkId id : expected) {
        const Visibility& v = visibility_[id];
        if (v.visible < config_.detection_min_visible) continue;
        if (config_.seldom_seen_exempt_detections > 0 &&
            v.detected >= config_.seldom_seen_exempt_detections) {
          continue;
        }
        if (static_cast<double>(v.detected) >= config_.min_detection_ratio * v.visible) continue;
        filter_.remove_landmark(id);
        visibility_.erase(id);
        stats.removed_ids.push_back(id);
        ++stats.removed;
      }
    }
  }

  // ... and probation: landmarks new to the map must be re-observed soon.
  if (config_.probation_scans > 0) {
    std::vector<Probation> kept;
    for (Probation p : probation_) {
      if (!filter_.has_landmark(p.id)) continue;
      if (detected.contains(p.id)) ++p.detections;
      if (p.detections >= config_.probation_min_detections) continue;  // passed
      if (scan_ - p.mapped_scan < config_.probation_scans) {
        kept.push_back(p);
        continue;
      }
      filter_.remove_landmark(p.id);
      visibility_.erase(p.id);
      stats.removed_ids.push_back(p.id);
      ++stats.removed;
    }
    probation_.swap(kept);
  }

  // 5. Readings with no compatible mapped landmark: the tentative stage. Readings
  //    compatible with one but left unpaired are ambiguous and dropped (unless, with
  //    one_reading_per_landmark, every one they are compatible with is taken).
  std::unordered_set<LandmarkId> taken;
  for (const LandmarkId id : chosen.landmark_of_reading) {
    if (id != association::kNoLandmark) taken.insert(id);
  }
  const auto all_candidates_taken = [&](std::size_t i) {
    return std::all_of(table.candidates[i].begin(), table.candidates[i].end(),
                       [&](const association::Candidate& c) { return taken.contains(c.landmark); });
  };
  std::vector<std::size_t> fresh;
  for (std::size_t i = 0; i < n; ++i) {
    if (to_tentative[i]) {
      if (readings[i].x() <= config_.max_initialization_range) fresh.push_back(i);
      continue;
    }
    if (chosen.candidate_of_reading[i] >= 0) continue;
    if (!usable[i]) {
      ++stats.rejected;
      continue;
    }
    if (readings[i].x() > config_.max_initialization_range) continue;
    if (table.has_candidate(i) && !(config_.one_reading_per_landmark && all_candidates_taken(i))) {
      ++stats.ambiguous;
      ++stats.rejected;
      continue;
    }
    fresh.push_back(i);
  }
  handle_new_readings(readings, fresh, gate, stats);
  return stats;
}

template <class Filter>
void BasicRangeBearingSlam<Filter>::handle_new_readings(
    const std::vector<Eigen::Vector2d>& readings, const std::vector<std::size_t>& fresh,
    double gate, ScanStatistics& stats) {
  // Tentatives too old to be confirmed go first.
  std::erase_if(tentatives_, [&](const TentativeLandmark& t) {
    return scan_ - t.first_scan >= config_.tentative_window;
  });
  // Placements from the updated pose, and every gated (reading, tentative) pair.
  std::vector<Eigen::Vector2d> position(fresh.size());
  std::vector<Eigen::Matrix2d> covariance(fresh.size());
  struct Pair {
    double d2;
    std::size_t k;  // index into fresh
    std::size_t t;  // index into tentatives_
  };
  std::vector<Pair> pairs;
  for (std::size_t k = 0; k < fresh.size(); ++k) {
    place_reading(readings[fresh[k]], position[k], covariance[k]);
    for (std::size_t t = 0; t < tentatives_.size(); ++t) {
      // The placements share the pose error, so the summed covariance over-states
      // their difference's spread: a lenient test, the safe side for a real landmark.
      const Eigen::Vector2d difference = position[k] - tentatives_[t].position;
      const double d2 =
          difference.dot((covariance[k] + tentatives_[t].covariance).ldlt().solve(difference));
      if (d2 <= gate) pairs.push_back({d2, k, t});
    }
  }
  // One reading per tentative, nearest first.
  std::stable_sort(pairs.begin(), pairs.end(),
                   [](const Pair& a, const Pair& b) { return a.d2 < b.d2; });
  std::vector<int> tentative_of(fresh.size(), -1);
  std::vector<char> tentative_taken(tentatives_.size(), 0);
  for (const Pair& p : pairs) {
    if (tentative_of[p.k] >= 0 || tentative_taken[p.t]) continue;
    tentative_of[p.k] = static_cast<int>(p.t);
    tentative_taken[p.t] = 1;
  }
  std::vector<char> confirmed(tentatives_.size(), 0);
  const std::size_t existing = tentatives_.size();
  for (std::size_t k = 0; k < fresh.size(); ++k) {
    const std::size_t i = fresh[k];
    if (tentative_of[k] < 0) {
      TentativeLandmark t;
      t.id = allocate_id();
      t.position = position[k];
      t.covariance = covariance[k];
      t.first_scan = t.last_scan = scan_;
      stats.tentative_ids[i] = t.id;
      if (config_.confirmations_to_initialize <= 1) {
        initialize_landmark(t.id, readings[i]);
        probation_.push_back({t.id, scan_, 0});
        stats.initialized_ids.push_back(t.id);
        ++stats.initialized;
        continue;
      }
      tentatives_.push_back(t);
      ++stats.tentative;
      continue;
    }
    const auto t_index = static_cast<std::size_t>(tentative_of[k]);
    TentativeLandmark& t = tentatives_[t_index];
    t.position = position[k];
    t.covariance = covariance[k];
    t.last_scan = scan_;
    stats.tentative_ids[i] = t.id;
    if (++t.agreeing < config_.confirmations_to_initialize) {
      ++stats.tentative;
      continue;
    }
    initialize_landmark(t.id, readings[i]);
    probation_.push_back({t.id, scan_, 0});
    stats.initialized_ids.push_back(t.id);
    ++stats.initialized;
    confirmed[t_index] = 1;
  }
  std::vector<TentativeLandmark> kept;
  kept.reserve(tentatives_.size());
  for (std::size_t t = 0; t < tentatives_.size(); ++t) {
    if (t < existing && confirmed[t]) continue;
    kept.push_back(tentatives_[t]);
  }
  tentatives_.swap(kept);
}

template class BasicRangeBearingSlam<EkfSlam>;
template class BasicRangeBearingSlam<CompressedEkfSlam>;

}  // namespace ekfslam::pipelines
