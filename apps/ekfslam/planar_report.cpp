#include "planar_report.hpp"

#include <fmt/format.h>

#include <cmath>

#include "ekfslam/core/chi_square.hpp"
#include "ekfslam/io/trajectory_io.hpp"
#include "ekfslam/plot/svg_figure.hpp"

namespace ekfslam::app {

Trajectory planar_to_trajectory(const std::vector<double>& times, const std::vector<Eigen::Vector3d>& poses) {
  std::vector<PlanarStampedPose> rows;
  rows.reserve(poses.size());
  for (std::size_t k = 0; k < poses.size(); ++k) rows.push_back({times[k], poses[k].x(), poses[k].y(), poses[k].z()});
  return planar_trajectory(rows);
}

nlohmann::json statistics_json(const ErrorStatistics& s) {
  return {{"rmse", s.rmse}, {"mean", s.mean}, {"median", s.median}, {"std", s.std},
          {"min", s.min},   {"max", s.max},   {"count", s.count}};
}

PlanarRunFigures write_planar_run(const std::filesystem::path& out, const PlanarRun& run) {
  std::filesystem::create_directories(out);
  PlanarRunFigures figures;
  const Trajectory estimate = planar_to_trajectory(run.times, run.poses);
  write_tum_trajectory(out / "trajectory.tum", estimate);
  figures.has_reference = !run.reference_poses.empty() && run.evaluate_reference;
  figures.has_dead_reckoning = !run.dead_reckoning.empty();
  std::vector<double> dead_reckoning_errors;
  std::vector<double> error_times;
  if (figures.has_reference) {
    const Trajectory reference = planar_to_trajectory(run.reference_times, run.reference_poses);
    write_tum_trajectory(out / "reference.tum", reference);
    // The estimate is recorded at (or very near) the reference times: associate with a
    // tolerance of half a record interval.
    const AssociatedTrajectories pairs = associate_trajectories(reference, estimate, {0.02, 0.0});
    for (const auto& p : pairs.reference) error_times.push_back(p.time - run.reference_times.front());
    figures.ate = absolute_trajectory_error(pairs.reference, pairs.estimate, {AlignmentMode::kNone, 0});
    figures.ate_aligned = absolute_trajectory_error(pairs.reference, pairs.estimate, {AlignmentMode::kSE2, 0});
    figures.json["ate_m"] = statistics_json(figures.ate.statistics);
    figures.json["ate_se2_aligned_m"] = statistics_json(figures.ate_aligned.statistics);
    figures.json["se2_alignment_angle_deg"] =
        std::atan2(figures.ate_aligned.alignment.rotation(1, 0), figures.ate_aligned.alignment.rotation(0, 0)) *
        180.0 / 3.14159265358979323846;
    if (run.reference_has_heading) {
      const RpeResult rpe = relative_pose_error(pairs.reference, pairs.estimate, {});
      figures.json["rpe_translation_m"] = statistics_json(rpe.translation);
      figures.json["rpe_rotation_deg"] = statistics_json(rpe.rotation_deg);
    }
    if (figures.has_dead_reckoning) {
      const Trajectory odometry = planar_to_trajectory(run.times, run.dead_reckoning);
      write_tum_trajectory(out / "dead_reckoning.tum", odometry);
      const AssociatedTrajectories dr_pairs = associate_trajectories(reference, odometry, {0.02, 0.0});
      figures.dead_reckoning_ate =
          absolute_trajectory_error(dr_pairs.reference, dr_pairs.estimate, {AlignmentMode::kNone, 0});
      figures.json["dead_reckoning_ate_m"] = statistics_json(figures.dead_reckoning_ate.statistics);
      dead_reckoning_errors = figures.dead_reckoning_ate.errors;
    }
  } else if (figures.has_dead_reckoning) {
    write_tum_trajectory(out / "dead_reckoning.tum", planar_to_trajectory(run.times, run.dead_reckoning));
  }
  write_landmarks_csv(out / "landmarks.csv", run.landmarks);
  write_landmarks_ply(out / "landmarks.ply", run.landmarks);

  plot::MapPlotData map;
  map.title = run.title;
  for (const auto& p : run.poses) map.estimated_path.push_back(p.head<2>());
  for (const auto& p : run.reference_poses) map.true_path.push_back(p.head<2>());
  map.true_path_label = run.reference_label;
  for (const auto& l : run.landmarks) {
    map.landmark_means.push_back(l.mean.head<2>());
    map.landmark_covariances.push_back(l.covariance.topLeftCorner<2, 2>());
  }
  map.true_landmarks = run.true_landmarks;
  plot::save_map_plot(map, (out / "map.svg").string());

  if (figures.has_reference) {
    plot::TimeSeriesPlotData errors;
    errors.title = fmt::format("Position error against {}", run.reference_label);
    errors.x_label = "time [s]";
    errors.y_label = "error [m]";
    errors.t = error_times;
    errors.series = {{"EKF-SLAM", figures.ate.errors}};
    if (dead_reckoning_errors.size() == figures.ate.errors.size()) {
      errors.series.emplace_back("dead reckoning", dead_reckoning_errors);
    }
    plot::save_time_series_plot(errors, (out / "errors.svg").string());
  }
  if (!run.nees.empty()) {
    const double lo = chi_square_quantile(0.025, 3), hi = chi_square_quantile(0.975, 3);
    std::size_t inside = 0;
    double sum = 0.0;
    for (double v : run.nees) {
      inside += (v >= lo && v <= hi) ? 1 : 0;
      sum += v;
    }
    figures.nees_mean = sum / static_cast<double>(run.nees.size());
    figures.nees_fraction_in_band = static_cast<double>(inside) / static_cast<double>(run.nees.size());
    figures.json["pose_nees_mean"] = figures.nees_mean;
    figures.json["pose_nees_fraction_in_95_band"] = figures.nees_fraction_in_band;
    plot::TimeSeriesPlotData nees;
    nees.title = "Pose NEES (3 dof) with its 95 % band";
    nees.x_label = "time [s]";
    nees.y_label = "NEES";
    const double t0 = run.reference_times.front();
    for (std::size_t k = 0; k < run.nees.size(); ++k) nees.t.push_back(run.reference_times[k] - t0);
    nees.series = {{"pose NEES", run.nees}};
    nees.band_lower = lo;
    nees.band_upper = hi;
    nees.band_label = "95 % chi-square band";
    nees.log_y = true;
    plot::save_time_series_plot(nees, (out / "nees.svg").string());
  }
  return figures;
}

}  // namespace ekfslam::app
