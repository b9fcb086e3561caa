#include "ekfslam/pipelines/mrclam/mrclam_refinement.hpp"

#include <fmt/format.h>

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <stdexcept>

#include "ekfslam/core/chi_square.hpp"
#include "ekfslam/pipelines/range_bearing/landmark_graph_smoother.hpp"

namespace ekfslam::pipelines {
namespace {

void validate(const MrclamRefinementInput& input, const MrclamRefinementOptions& options) {
  if (input.labels.size() != input.scans.size()) {
    throw std::invalid_argument(fmt::format("refine_mrclam_associations: {} label rows for {} scans",
                                            input.labels.size(), input.scans.size()));
  }
  for (std::size_t s = 0; s < input.scans.size(); ++s) {
    if (input.labels[s].size() != input.scans[s].z.size()) {
      throw std::invalid_argument(fmt::format("refine_mrclam_associations: scan {} has {} readings but {} labels", s,
                                              input.scans[s].z.size(), input.labels[s].size()));
    }
  }
  if (!(options.abstain_ratio > 1.0) || options.rounds < 1 || !(options.gate_probability > 0.0 && options.gate_probability < 1.0) ||
      options.merge_distance < 0.0 || options.min_readings < 1 || options.flip_sweeps < 0 ||
      !(options.neighbour_distance >= 0.0) || !(options.track_gap >= 0.0) || options.track_images < 1 ||
      options.window_margin < 0 || !(options.ambiguity_ratio == 0.0 || options.ambiguity_ratio > 1.0) || options.ambiguity_span_segments < 0 ||
      !(options.odometry_variance_scale > 0.0) || !(options.reading_variance_scale > 0.0)) {
    throw std::invalid_argument(
        "refine_mrclam_associations: rounds >= 1, abstain ratio > 1, gate probability in (0, 1), merge distance >= 0 "
        "and min readings >= 1 are required, and flip sweeps, neighbour distance, track gap and window margin >= 0, "
        "track images >= 1, variance scales > 0, ambiguity ratio 0 or > 1, ambiguity span segments >= 0");
  }
  if (!input.reading_noise) throw std::invalid_argument("refine_mrclam_associations: no reading noise model");
}

// Correlated camera errors: a landmark's readings close in time share one offset that
// carries the correlated part (rho R) of their noise, each keeping (1 - rho) R: the
// equicorrelated model of the filter's correlated-error weighting, charging a common
// error once. times[k], labels[k]: graph reading k's image time and landmark.
void share_correlated_errors(LandmarkGraph& graph, const std::vector<double>& times, const std::vector<LandmarkId>& labels,
                             const Eigen::Vector2d& rho, const MrclamRefinementOptions& options) {
  if (!options.shared_offsets || rho.maxCoeff() <= 0.0) return;
  std::map<LandmarkId, std::vector<std::size_t>> of;
  for (std::size_t k = 0; k < graph.readings.size(); ++k) of[labels[k]].push_back(k);
  for (auto& [label, readings] : of) {
    std::stable_sort(readings.begin(), readings.end(), [&](std::size_t a, std::size_t b) { return times[a] < times[b]; });
    double start = -1e300, last = -1e300;
    int offset = -1;
    for (const std::size_t k : readings) {
      GraphRangeBearingFactor& f = graph.readings[k];
      if (offset < 0 || times[k] - last > options.offset_gap || times[k] - start > options.offset_duration) {
        offset = static_cast<int>(graph.offsets.size());
        graph.offsets.push_back(rho.asDiagonal() * f.covariance);
        start = times[k];
      }
      last = times[k];
      f.covariance = (Eigen::Vector2d::Ones() - rho).asDiagonal() * f.covariance;
      f.offset = offset;
    }
  }
}

LandmarkGraphOptions smoother_options(const MrclamRefinementOptions& options) {
  LandmarkGraphOptions smoother;
  smoother.odometry_huber_threshold = options.odometry_huber_threshold;
  return smoother;
}

// The odometry into `scan`, from graph node `from` to the next. A floor of 1 mm and
// 1 mrad: a short interval's covariance is nearly singular (no sideways motion in the
// unicycle model), which would make the problem stiff.
GraphOdometryFactor odometry_factor(const MrclamScanRecord& scan, int from) {
  return {from, from + 1, scan.odometry_delta, scan.odometry_covariance + Eigen::Matrix3d::Identity() * 1e-6};
}

// The M step: every scan's pose and every labelled landmark, smoothed.
LandmarkGraphSolution smooth_solution(const MrclamRefinementInput& input, const MrclamReadingLabels& labels,
                                      std::map<LandmarkId, Eigen::Vector2d>& map, std::vector<Eigen::Vector3d>& poses,
                                      const MrclamRefinementOptions& options) {
  std::vector<double> times;
  std::vector<LandmarkId> reading_labels;
  LandmarkGraph graph;
  graph.prior_pose = input.start_pose;
  graph.prior_covariance = input.start_covariance;
  // Node 0 is the start; node s + 1 is scan s.
  graph.poses.push_back(input.start_pose);
  graph.poses.insert(graph.poses.end(), poses.begin(), poses.end());
  std::map<LandmarkId, int> index;
  for (const auto& [id, position] : map) {
    index[id] = static_cast<int>(graph.landmarks.size());
    graph.landmarks.push_back(position);
  }
  for (std::size_t s = 0; s < input.scans.size(); ++s) {
    const MrclamScanRecord& scan = input.scans[s];
    graph.odometry.push_back(odometry_factor(scan, static_cast<int>(s)));
    for (std::size_t k = 0; k < scan.z.size(); ++k) {
      const auto it = index.find(labels[s][k]);
      if (it == index.end()) continue;
      graph.readings.push_back({static_cast<int>(s + 1), it->second, scan.z[k], input.reading_noise(scan.z[k])});
      times.push_back(scan.time);
      reading_labels.push_back(labels[s][k]);
    }
  }
  share_correlated_errors(graph, times, reading_labels, input.error_correlation, options);
  LandmarkGraphSolution solution = smooth_landmark_graph(graph, smoother_options(options));
  poses.assign(solution.poses.begin() + 1, solution.poses.end());
  for (const auto& [id, i] : index) map[id] = solution.landmarks[static_cast<std::size_t>(i)];
  return solution;
}

double smooth(const MrclamRefinementInput& input, const MrclamReadingLabels& labels,
              std::map<LandmarkId, Eigen::Vector2d>& map, std::vector<Eigen::Vector3d>& poses,
              const MrclamRefinementOptions& options) {
  return smooth_solution(input, labels, map, poses, options).final_cost;
}

// The E step: each reading against every landmark from its scan's smoothed pose.
// One image's readings paired from `pose`: the nearest landmark when inside the gate
// and `margin` nearer than the runner-up, else held; two readings on one landmark: held.
std::vector<LandmarkId> pair_image(const MrclamScanRecord& scan, const MrclamRefinementInput& input,
                                   const std::map<LandmarkId, Eigen::Vector2d>& map, const Eigen::Vector3d& pose,
                                   double gate, double margin) {
  const models::RangeBearingSensor sensor;
  std::vector<LandmarkId> next(scan.z.size(), kHeldReading);
  for (std::size_t k = 0; k < scan.z.size(); ++k) {
    const Eigen::Matrix2d information = input.reading_noise(scan.z[k]).inverse();
    double best = std::numeric_limits<double>::infinity(), runner_up = best;
    LandmarkId best_id = kHeldReading;
    for (const auto& [id, position] : map) {
      if ((position - pose.head<2>()).norm() <= models::RangeBearingSensor::kMinimumRange) continue;
      const Eigen::Vector2d e = models::RangeBearingSensor::residual(scan.z[k], sensor.observe(pose, position));
      const double d2 = e.dot(information * e);
      if (d2 < best) {
        runner_up = best;
        best = d2;
        best_id = id;
      } else if (d2 < runner_up) {
        runner_up = d2;
      }
    }
    if (best <= gate && runner_up - best >= margin) next[k] = best_id;
  }
  for (std::size_t a = 0; a < next.size(); ++a) {
    for (std::size_t b = a + 1; b < next.size(); ++b) {
      if (next[a] != kHeldReading && next[a] == next[b]) {
        const LandmarkId shared = next[a];
        for (auto& label : next) label = label == shared ? kHeldReading : label;
      }
    }
  }
  return next;
}

// The E step: each reading against every landmark from its scan's smoothed pose.
long relabel(const MrclamRefinementInput& input, const std::map<LandmarkId, Eigen::Vector2d>& map,
             const std::vector<Eigen::Vector3d>& poses, double gate, double margin, MrclamReadingLabels& labels) {
  long changed = 0;
  for (std::size_t s = 0; s < input.scans.size(); ++s) {
    std::vector<LandmarkId> next = pair_image(input.scans[s], input, map, poses[s], gate, margin);
    for (std::size_t k = 0; k < next.size(); ++k) changed += next[k] != labels[s][k] ? 1 : 0;
    labels[s] = std::move(next);
  }
  return changed;
}

// Landmarks that stand for one: the later merges into the earlier. Landmarks with too
// few readings: dropped (their readings held).
void tidy(std::map<LandmarkId, Eigen::Vector2d>& map, MrclamReadingLabels& labels, const MrclamRefinementOptions& options,
          MrclamRefinementResult& result) {
  std::map<LandmarkId, LandmarkId> into;
  for (auto a = map.begin(); a != map.end(); ++a) {
    if (into.contains(a->first)) continue;
    for (auto b = std::next(a); b != map.end(); ++b) {
      if (!into.contains(b->first) && (a->second - b->second).norm() < options.merge_distance) into[b->first] = a->first;
    }
  }
  std::map<LandmarkId, long> count;
  for (auto& row : labels) {
    for (auto& label : row) {
      if (const auto it = into.find(label); it != into.end()) label = it->second;
      if (label != kHeldReading) ++count[label];
    }
  }
  for (const auto& [from, to] : into) map.erase(from);
  result.merged += static_cast<long>(into.size());
  for (auto it = map.begin(); it != map.end();) {
    if (count[it->first] < options.min_readings) {
      for (auto& row : labels) {
        for (auto& label : row) label = label == it->first ? kHeldReading : label;
      }
      it = map.erase(it);
      ++result.dropped;
    } else {
      ++it;
    }
  }
}

// A landmark's readings in successive images.
struct Track {
  LandmarkId landmark = kHeldReading;
  std::size_t first = 0, last = 0;  // scan indices
  bool continues = false;           // split from the landmark's previous track by a context change only
};

std::vector<Track> tracks_of(const MrclamRefinementInput& input, const MrclamReadingLabels& labels,
                             const std::map<LandmarkId, Eigen::Vector2d>& map, bool split_at_context,
                             const MrclamRefinementOptions& options) {
  std::vector<Track> done;
  std::map<LandmarkId, Track> open;
  std::map<LandmarkId, int> images;
  std::map<LandmarkId, std::vector<LandmarkId>> context_of;
  for (std::size_t s = 0; s < labels.size(); ++s) {
    for (const LandmarkId label : labels[s]) {
      if (label == kHeldReading) continue;
      auto it = open.find(label);
      std::vector<LandmarkId> context;
      if (split_at_context && map.contains(label)) {
        for (const LandmarkId other : labels[s]) {
          if (other != label && other != kHeldReading && map.contains(other) &&
              (map.at(other) - map.at(label)).norm() <= options.neighbour_distance) {
            context.push_back(other);
          }
        }
        std::sort(context.begin(), context.end());
      }
      const bool context_changed = split_at_context && it != open.end() && context != context_of[label];
      context_of[label] = context;
      bool continues = false;
      const bool gap = it != open.end() && input.scans[s].time - input.scans[it->second.last].time > options.track_gap;
      const bool full = it != open.end() && images[label] >= options.track_images;
      if (it != open.end() && (gap || full || context_changed)) {
        continues = !gap && !full;  // split by the context alone
        done.push_back(it->second);
        open.erase(it);
        it = open.end();
      }
      if (it == open.end()) {
        open[label] = {label, s, s, continues};
        images[label] = 1;
      } else {
        it->second.last = s;
        ++images[label];
      }
    }
  }
  for (const auto& [label, track] : open) done.push_back(track);
  return done;
}

// The window [first, last] of scans re-fitted, the poses outside and the map held except
// the `free` landmarks, which are re-fitted to all their readings (from the held poses
// outside the window too): its cost at the optimum, the window's poses and the free
// landmarks' positions. Block-coordinate descent on the whole log's cost: what changes
// with a relabelling in the window, the window's poses and the relabelled landmarks, moves.
double window_cost(const MrclamRefinementInput& input, const MrclamReadingLabels& labels,
                   const std::map<LandmarkId, Eigen::Vector2d>& map, const std::vector<Eigen::Vector3d>& poses,
                   std::size_t first, std::size_t last, const std::vector<LandmarkId>& free,
                   const MrclamRefinementOptions& options, std::vector<Eigen::Vector3d>& window_poses,
                   std::map<LandmarkId, Eigen::Vector2d>& free_positions) {
  std::vector<double> times;
  std::vector<LandmarkId> reading_labels;
  constexpr double kHeld = 1e-8;  // the held boundary and map: a prior of 0.1 mm
  LandmarkGraph graph;
  graph.prior_pose = first == 0 ? input.start_pose : poses[first - 1];
  graph.prior_covariance = first == 0 ? input.start_covariance : Eigen::Matrix3d::Identity() * kHeld;
  graph.poses.push_back(graph.prior_pose);
  for (std::size_t s = first; s <= last; ++s) graph.poses.push_back(poses[s]);
  const bool closed = last + 1 < poses.size();
  if (closed) graph.poses.push_back(poses[last + 1]);
  const auto odometry = [&](std::size_t s, int from) { graph.odometry.push_back(odometry_factor(input.scans[s], from)); };
  for (std::size_t s = first; s <= last; ++s) odometry(s, static_cast<int>(s - first));
  if (closed) {
    odometry(last + 1, static_cast<int>(last + 1 - first));
    graph.pose_priors.push_back({static_cast<int>(graph.poses.size() - 1), poses[last + 1],
                                 Eigen::Matrix3d::Identity() * kHeld});
  }
  const auto is_free = [&](LandmarkId id) { return std::find(free.begin(), free.end(), id) != free.end(); };
  std::map<LandmarkId, int> index;
  const auto add_reading = [&](std::size_t s, std::size_t k, int node) {
    const auto it = map.find(labels[s][k]);
    if (it == map.end()) return;
    auto [slot, added] = index.try_emplace(it->first, static_cast<int>(graph.landmarks.size()));
    if (added) {
      graph.landmarks.push_back(it->second);
      if (!is_free(it->first)) {
        graph.landmark_priors.push_back({slot->second, it->second, Eigen::Matrix2d::Identity() * kHeld});
      }
    }
    graph.readings.push_back({node, slot->second, input.scans[s].z[k], input.reading_noise(input.scans[s].z[k])});
    times.push_back(input.scans[s].time);
    reading_labels.push_back(labels[s][k]);
  };
  for (std::size_t s = first; s <= last; ++s) {
    for (std::size_t k = 0; k < labels[s].size(); ++k) add_reading(s, k, static_cast<int>(s - first + 1));
  }
  if (!free.empty()) {
    for (std::size_t s = 0; s < labels.size(); ++s) {
      if (s >= first && s <= last) continue;
      int node = -1;
      for (std::size_t k = 0; k < labels[s].size(); ++k) {
        if (!is_free(labels[s][k]) || !map.contains(labels[s][k])) continue;
        if (node < 0) {
          node = static_cast<int>(graph.poses.size());
          graph.poses.push_back(poses[s]);
          graph.pose_priors.push_back({node, poses[s], Eigen::Matrix3d::Identity() * kHeld});
        }
        add_reading(s, k, node);
      }
    }
  }
  share_correlated_errors(graph, times, reading_labels, input.error_correlation, options);
  const LandmarkGraphSolution solution = smooth_landmark_graph(graph, smoother_options(options));
  window_poses.assign(solution.poses.begin() + 1, solution.poses.begin() + 1 + static_cast<std::ptrdiff_t>(last - first + 1));
  free_positions.clear();
  for (const auto& [id, i] : index) {
    if (is_free(id)) free_positions[id] = solution.landmarks[static_cast<std::size_t>(i)];
  }
  return solution.final_cost;
}

// One sweep of chain flipping; returns the swaps kept. With `ambiguous`, nothing is
// flipped: a reading is marked there when an alternative labelling of a track within the
// likelihood ratio `options.ambiguity_ratio` of the current one labels it differently.
long flip_sweep(const MrclamRefinementInput& input, MrclamReadingLabels& labels,
                std::map<LandmarkId, Eigen::Vector2d>& map, std::vector<Eigen::Vector3d>& poses,
                const MrclamRefinementOptions& options, MrclamRefinementResult& result,
                std::vector<std::vector<bool>>* ambiguous = nullptr) {
  const double gate = chi_square_quantile(options.gate_probability, 2.0);
  const double margin = 2.0 * std::log(options.abstain_ratio);
  // A held reading is scored as at the gate, as an outlier would be: holding a reading
  // must not be cheaper than pairing it well.
  const auto held_in = [&](const MrclamReadingLabels& l, std::size_t first, std::size_t last) {
    long held = 0;
    for (std::size_t s = first; s <= last; ++s) held += static_cast<long>(std::count(l[s].begin(), l[s].end(), kHeldReading));
    return gate * static_cast<double>(held);
  };
  long kept = 0;
  std::vector<Eigen::Vector3d> window_poses, best_poses;
  std::map<LandmarkId, Eigen::Vector2d> positions, best_positions;
  // The ambiguity sweep's tracks: segments where the image's neighbours of the landmark
  // stay the same (a chain shifted along a cluster starts or ends where they change,
  // often inside a track), and runs of up to ambiguity_span_segments of them.
  const bool split = ambiguous != nullptr && options.ambiguity_span_segments > 0;
  std::vector<Track> segments = tracks_of(input, labels, map, split, options);
  std::vector<Track> spans = segments;
  if (split) {
    std::stable_sort(segments.begin(), segments.end(),
                     [](const Track& x, const Track& y) { return x.landmark != y.landmark ? x.landmark < y.landmark : x.first < y.first; });
    for (std::size_t i = 0; i < segments.size(); ++i) {
      Track span = segments[i];
      for (std::size_t j = i + 1; j < segments.size() && j < i + static_cast<std::size_t>(options.ambiguity_span_segments); ++j) {
        if (segments[j].landmark != span.landmark || !segments[j].continues) break;
        span.last = segments[j].last;
        spans.push_back(span);
      }
    }
  }
  for (const Track& track : spans) {
    const auto a = map.find(track.landmark);
    if (a == map.end()) continue;
    // The track's landmark and its neighbours; every relabelling of them among
    // themselves (a swap, or a shift along a cluster of three) over the track's images.
    std::vector<LandmarkId> cluster{track.landmark};
    for (const auto& [b, position] : map) {
      if (b != track.landmark && (position - a->second).norm() <= options.neighbour_distance) cluster.push_back(b);
    }
    if (cluster.size() < 2 || cluster.size() > 4) continue;
    std::sort(cluster.begin(), cluster.end());
    const std::size_t widen = static_cast<std::size_t>(options.window_margin);
    const std::size_t first = track.first > widen ? track.first - widen : 0;
    const std::size_t last = std::min(poses.size() - 1, track.last + widen);
    const double current =
        window_cost(input, labels, map, poses, first, last, cluster, options, best_poses, best_positions) + held_in(labels, first, last);
    double best = current;
    MrclamReadingLabels best_labels;
    std::vector<LandmarkId> image = cluster;
    // Permutations that agree on the cluster labels the track's images hold relabel
    // alike (a track of one landmark alone: 2 of a three-landmark cluster's 5): tried once.
    std::vector<bool> present(cluster.size(), false);
    for (std::size_t s = track.first; s <= track.last; ++s) {
      for (const LandmarkId label : labels[s]) {
        const auto at = std::find(cluster.begin(), cluster.end(), label);
        if (at != cluster.end()) present[static_cast<std::size_t>(at - cluster.begin())] = true;
      }
    }
    std::vector<std::vector<LandmarkId>> tried;
    while (std::next_permutation(image.begin(), image.end())) {
      std::vector<LandmarkId> key;
      for (std::size_t i = 0; i < cluster.size(); ++i) key.push_back(present[i] ? image[i] : kHeldReading);
      if (std::find(tried.begin(), tried.end(), key) != tried.end()) continue;
      tried.push_back(std::move(key));
      MrclamReadingLabels relabelled = labels;
      for (std::size_t s = track.first; s <= track.last; ++s) {
        for (auto& label : relabelled[s]) {
          const auto at = std::find(cluster.begin(), cluster.end(), label);
          if (at != cluster.end()) label = image[static_cast<std::size_t>(at - cluster.begin())];
        }
      }
      ++(ambiguous != nullptr ? result.ambiguity_alternatives_tried : result.flips_tried);
      window_cost(input, relabelled, map, poses, first, last, cluster, options, window_poses, positions);
      // The window's readings paired again from the re-fitted poses (a held reading may
      // now pair, a neighbour's follow), then the window re-fitted to those labels.
      std::map<LandmarkId, Eigen::Vector2d> moved = map;
      for (const auto& [id, position] : positions) moved[id] = position;
      for (std::size_t s = first; s <= last; ++s) {
        relabelled[s] = pair_image(input.scans[s], input, moved, window_poses[s - first], gate, margin);
      }
      const double cost = window_cost(input, relabelled, map, poses, first, last, cluster, options, window_poses, positions) +
                          held_in(relabelled, first, last);
      if (ambiguous != nullptr) {
        if (cost < current + 2.0 * std::log(options.ambiguity_ratio)) {
          for (std::size_t s = first; s <= last; ++s) {
            for (std::size_t k = 0; k < labels[s].size(); ++k) {
              if (relabelled[s][k] != labels[s][k]) (*ambiguous)[s][k] = true;
            }
          }
        }
        continue;
      }
      // 1 unit of -2 log likelihood: below it a swap is noise, and churning.
      if (cost < best - 1.0) {
        best = cost;
        best_labels = std::move(relabelled);
        best_poses = window_poses;
        best_positions = positions;
      }
    }
    if (!best_labels.empty()) {
      labels = std::move(best_labels);
      for (std::size_t s = first; s <= last; ++s) poses[s] = best_poses[s - first];
      for (const auto& [id, position] : best_positions) map[id] = position;
      ++kept;
    }
  }
  result.flips_kept += kept;
  return kept;
}

// Clusters: landmarks linked by chains of neighbours closer than neighbour_distance.
std::vector<std::vector<LandmarkId>> clusters_of(const std::map<LandmarkId, Eigen::Vector2d>& map, double distance) {
  std::map<LandmarkId, LandmarkId> root;
  for (const auto& [id, p] : map) root[id] = id;
  const auto find = [&](LandmarkId id) {
    while (root[id] != id) id = root[id] = root[root[id]];
    return id;
  };
  for (auto a = map.begin(); a != map.end(); ++a) {
    for (auto b = std::next(a); b != map.end(); ++b) {
      if ((a->second - b->second).norm() <= distance) root[find(b->first)] = find(a->first);
    }
  }
  std::map<LandmarkId, std::vector<LandmarkId>> members;
  for (const auto& [id, p] : map) members[find(id)].push_back(id);
  std::vector<std::vector<LandmarkId>> out;
  for (auto& [r, m] : members) {
    if (m.size() >= 2) out.push_back(std::move(m));
  }
  return out;
}

// Chain flipping at the scale of a visit: every run of images that see a cluster (split
// at gaps over visit_gap), every relabelling of the cluster among itself, judged by the
// whole log re-smoothed (the map free: a wrong visit also bends the cluster's geometry,
// which a window with the map held cannot undo). Returns the relabellings kept.
long flip_visits(const MrclamRefinementInput& input, MrclamReadingLabels& labels,
                 std::map<LandmarkId, Eigen::Vector2d>& map, std::vector<Eigen::Vector3d>& poses,
                 const MrclamRefinementOptions& options, MrclamRefinementResult& result) {
  long kept = 0;
  double current = smooth(input, labels, map, poses, options);
  for (const std::vector<LandmarkId>& cluster : clusters_of(map, options.neighbour_distance)) {
    if (cluster.size() > 4) continue;
    const auto in_cluster = [&](LandmarkId id) { return std::find(cluster.begin(), cluster.end(), id) != cluster.end(); };
    std::vector<std::pair<std::size_t, std::size_t>> visits;
    for (std::size_t s = 0; s < labels.size(); ++s) {
      if (std::none_of(labels[s].begin(), labels[s].end(), in_cluster)) continue;
      if (!visits.empty() && input.scans[s].time - input.scans[visits.back().second].time <= options.visit_gap) {
        visits.back().second = s;
      } else {
        visits.emplace_back(s, s);
      }
    }
    for (const auto& [first, last] : visits) {
      std::vector<LandmarkId> image = cluster;  // sorted: the map's order
      double best = current;
      MrclamReadingLabels best_labels;
      std::map<LandmarkId, Eigen::Vector2d> best_map;
      std::vector<Eigen::Vector3d> best_poses;
      while (std::next_permutation(image.begin(), image.end())) {
        MrclamReadingLabels relabelled = labels;
        for (std::size_t s = first; s <= last; ++s) {
          for (auto& label : relabelled[s]) {
            const auto at = std::find(cluster.begin(), cluster.end(), label);
            if (at != cluster.end()) label = image[static_cast<std::size_t>(at - cluster.begin())];
          }
        }
        std::map<LandmarkId, Eigen::Vector2d> trial_map = map;
        std::vector<Eigen::Vector3d> trial_poses = poses;
        ++result.visit_flips_tried;
        const double cost = smooth(input, relabelled, trial_map, trial_poses, options);
        if (cost < best - 1.0) {
          best = cost;
          best_labels = std::move(relabelled);
          best_map = std::move(trial_map);
          best_poses = std::move(trial_poses);
        }
      }
      if (!best_labels.empty()) {
        labels = std::move(best_labels);
        map = std::move(best_map);
        poses = std::move(best_poses);
        current = best;
        ++kept;
      }
    }
  }
  result.visit_flips_kept += kept;
  return kept;
}

}  // namespace

MrclamRefinementResult refine_mrclam_associations(const MrclamRefinementInput& given,
                                                  const MrclamRefinementOptions& options) {
  validate(given, options);
  MrclamRefinementInput input = given;
  for (auto& scan : input.scans) scan.odometry_covariance *= options.odometry_variance_scale;
  input.reading_noise = [noise = given.reading_noise, scale = options.reading_variance_scale](const Eigen::Vector2d& z) {
    return Eigen::Matrix2d(scale * noise(z));
  };
  MrclamRefinementResult result;
  result.labels = input.labels;
  std::map<LandmarkId, Eigen::Vector2d> map(input.landmarks.begin(), input.landmarks.end());
  for (auto& row : result.labels) {
    for (auto& label : row) label = map.contains(label) ? label : kHeldReading;
  }
  std::vector<Eigen::Vector3d> poses;
  poses.reserve(input.scans.size());
  for (const auto& scan : input.scans) poses.push_back(scan.pose);
  const double gate = chi_square_quantile(options.gate_probability, 2.0);
  const double margin = 2.0 * std::log(options.abstain_ratio);
  const auto expectation_maximisation = [&] {
    for (int round = 0; round < options.rounds; ++round) {
      const LandmarkGraphSolution solution = smooth_solution(input, result.labels, map, poses, options);
      result.cost_per_round.push_back(solution.final_cost);
      result.odometry_cost_per_round.push_back(solution.odometry_cost);
      result.reading_cost_per_round.push_back(solution.reading_cost);
      long paired = 0;
      for (const auto& row : result.labels) {
        paired += static_cast<long>(std::count_if(row.begin(), row.end(), [&](LandmarkId l) { return map.contains(l); }));
      }
      result.paired_per_round.push_back(paired);
      const long changed = relabel(input, map, poses, gate, margin, result.labels);
      tidy(map, result.labels, options, result);
      result.changed_per_round.push_back(changed);
      ++result.rounds;
      if (changed == 0) break;
    }
  };
  expectation_maximisation();
  for (int sweep = 0; sweep < options.flip_sweeps; ++sweep) {
    if (flip_sweep(input, result.labels, map, poses, options, result) == 0) break;
    expectation_maximisation();
  }
  for (int sweep = 0; sweep < options.visit_flip_sweeps; ++sweep) {
    if (flip_visits(input, result.labels, map, poses, options, result) == 0) break;
    expectation_maximisation();
  }
  if (options.ambiguity_ratio > 0.0) {
    std::vector<std::vector<bool>> ambiguous;
    for (const auto& row : result.labels) ambiguous.emplace_back(row.size(), false);
    flip_sweep(input, result.labels, map, poses, options, result, &ambiguous);
    for (std::size_t s = 0; s < ambiguous.size(); ++s) {
      for (std::size_t k = 0; k < ambiguous[s].size(); ++k) {
        if (ambiguous[s][k] && result.labels[s][k] != kHeldReading) {
          result.labels[s][k] = kHeldReading;
          ++result.ambiguous_held;
        }
      }
    }
  }
  for (const auto& row : result.labels) {
    for (const LandmarkId label : row) result.held += label == kHeldReading ? 1 : 0;
  }
  result.landmarks.assign(map.begin(), map.end());
  result.poses = std::move(poses);
  return result;
}

}  // namespace ekfslam::pipelines

