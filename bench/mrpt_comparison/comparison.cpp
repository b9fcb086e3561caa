#include "comparison.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include <mrpt/obs/CActionRobotMovement2D.h>
#include <mrpt/obs/CActionRobotMovement3D.h>
#include <mrpt/obs/CObservationBearingRange.h>
#include <mrpt/poses/CPose2D.h>
#include <mrpt/poses/CPose3D.h>
#include <mrpt/poses/CPosePDFGaussian.h>
#include <mrpt/slam/CRangeBearingKFSLAM2D.h>
#include <mrpt/system/datetime.h>
#include <mrpt/typemeta/TEnumType.h>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/io/trajectory_io.hpp"
#include "ekfslam/pipelines/range_bearing/range_bearing_slam.hpp"

namespace ekfslam::mrpt_comparison {

using Clock = std::chrono::steady_clock;

Eigen::Vector3d compose_se2(const Eigen::Vector3d& pose, const Eigen::Vector3d& increment,
                            Eigen::Matrix3d* J_pose, Eigen::Matrix3d* J_increment) {
  const double c = std::cos(pose.z());
  const double s = std::sin(pose.z());
  const double ux = increment.x();
  const double uy = increment.y();
  const Eigen::Vector3d result(pose.x() + c * ux - s * uy, pose.y() + s * ux + c * uy,
                               wrap_angle(pose.z() + increment.z()));
  if (J_pose) {
    *J_pose << 1.0, 0.0, -s * ux - c * uy,  //
        0.0, 1.0, c * ux - s * uy,          //
        0.0, 0.0, 1.0;
  }
  if (J_increment) {
    *J_increment << c, -s, 0.0,  //
        s, c, 0.0,               //
        0.0, 0.0, 1.0;
  }
  return result;
}

Eigen::Vector3d between_se2(const Eigen::Vector3d& from, const Eigen::Vector3d& to) {
  const double c = std::cos(from.z());
  const double s = std::sin(from.z());
  const Eigen::Vector2d d = to.head<2>() - from.head<2>();
  return {c * d.x() + s * d.y(), -s * d.x() + c * d.y(), wrap_angle(to.z() - from.z())};
}

// ---------------------------------------------------------------------------

Step step_from_mrpt(const mrpt::obs::CActionCollection& action, const mrpt::obs::CSensoryFrame& frame) {
  using namespace mrpt::obs;
  Step step;
  if (action.getActionByClass<CActionRobotMovement3D>()) {
    throw std::runtime_error("rawlog: a CActionRobotMovement3D (3D odometry) in a 2D comparison");
  }
  // The action CRangeBearingKFSLAM2D uses: getBestMovementEstimation(), converted to a
  // Gaussian exactly as its OnTransitionNoise() does.
  if (const CActionRobotMovement2D::Ptr movement = action.getBestMovementEstimation()) {
    const mrpt::poses::CPosePDFGaussian gaussian(*movement->poseChange);
    step.has_odometry = true;
    step.increment = Eigen::Vector3d(gaussian.mean.x(), gaussian.mean.y(), gaussian.mean.phi());
    step.increment_covariance = gaussian.cov.asEigen();
  } else {
    step.has_odometry = false;
  }
  const CObservationBearingRange::Ptr observation = frame.getObservationByClass<CObservationBearingRange>();
  if (!observation) throw std::runtime_error("rawlog: a sensory frame without a CObservationBearingRange");
  step.time = mrpt::Clock::toDouble(observation->timestamp);
  const mrpt::poses::CPose2D mount(observation->sensorLocationOnRobot);
  step.sensor_mount = Eigen::Vector3d(mount.x(), mount.y(), mount.phi());
  step.max_range = observation->maxSensorDistance;
  step.field_of_view = observation->fieldOfView_yaw;
  for (const auto& m : observation->sensedData) {
    if (m.pitch != 0.0f) throw std::runtime_error("rawlog: a bearing-range reading with pitch in a 2D comparison");
    // CRangeBearingKFSLAM2D reads range and yaw as stored (float) and ignores
    // per-reading covariances (validCovariances): so do we.
    step.readings.push_back({static_cast<double>(m.range), static_cast<double>(m.yaw), m.landmarkID});
  }
  return step;
}

MrptPair step_to_mrpt(const Step& step) {
  using namespace mrpt::obs;
  MrptPair pair;
  pair.action = CActionCollection::Create();
  if (step.has_odometry) {
    CActionRobotMovement2D movement;
    movement.estimationMethod = CActionRobotMovement2D::emOdometry;
    const mrpt::poses::CPose2D mean(step.increment.x(), step.increment.y(), step.increment.z());
    movement.rawOdometryIncrementReading = mean;
    mrpt::math::CMatrixDouble33 covariance;
    covariance.asEigen() = step.increment_covariance;
    movement.poseChange = mrpt::poses::CPosePDF::Ptr(std::make_shared<mrpt::poses::CPosePDFGaussian>(mean, covariance));
    movement.timestamp = mrpt::Clock::fromDouble(step.time);
    pair.action->insert(movement);
  }
  auto observation = CObservationBearingRange::Create();
  observation->timestamp = mrpt::Clock::fromDouble(step.time);
  observation->sensorLabel = "range_bearing";
  observation->sensorLocationOnRobot =
      mrpt::poses::CPose3D(mrpt::poses::CPose2D(step.sensor_mount.x(), step.sensor_mount.y(), step.sensor_mount.z()));
  observation->minSensorDistance = 0.0f;
  observation->maxSensorDistance = static_cast<float>(step.max_range);
  observation->fieldOfView_yaw = static_cast<float>(step.field_of_view);
  observation->validCovariances = false;
  for (const Reading& r : step.readings) {
    CObservationBearingRange::TMeasurement m;
    m.range = static_cast<float>(r.range);
    m.yaw = static_cast<float>(r.bearing);
    m.pitch = 0.0f;
    m.landmarkID = static_cast<int32_t>(r.id);
    m.covariance.setZero();
    observation->sensedData.push_back(m);
  }
  pair.frame = CSensoryFrame::Create();
  pair.frame->insert(observation);
  return pair;
}

// ---------------------------------------------------------------------------

namespace {

void configure_mrpt(mrpt::slam::CRangeBearingKFSLAM2D& slam, const MrptFilterOptions& options) {
  if (options.ini) slam.loadOptions(*options.ini);
  if (options.std_sensor_range) slam.options.std_sensor_range = static_cast<float>(*options.std_sensor_range);
  if (options.std_sensor_yaw) slam.options.std_sensor_yaw = static_cast<float>(*options.std_sensor_yaw);
  if (options.data_assoc_method) {
    slam.options.data_assoc_method =
        mrpt::typemeta::TEnumType<mrpt::slam::TDataAssociationMethod>::name2value(*options.data_assoc_method);
  }
  if (options.kf_method) {
    slam.KF_options.method = mrpt::typemeta::TEnumType<mrpt::bayes::TKFMethod>::name2value(*options.kf_method);
  }
  if (options.data_assoc_IC_chi2_thres) slam.options.data_assoc_IC_chi2_thres = *options.data_assoc_IC_chi2_thres;
  // Quiet: the per-iteration debug lines and "performance warnings" would be timed too.
  slam.setMinLoggingLevel(mrpt::system::LVL_ERROR);
  slam.KF_options.enable_profiler = false;
}

}  // namespace

MrptNoise mrpt_noise(const MrptFilterOptions& options) {
  mrpt::slam::CRangeBearingKFSLAM2D slam;
  configure_mrpt(slam, options);
  MrptNoise noise;
  noise.std_sensor_range = static_cast<double>(slam.options.std_sensor_range);
  noise.std_sensor_yaw = static_cast<double>(slam.options.std_sensor_yaw);
  for (int i = 0; i < 3; ++i) noise.stds_no_odometry(i) = static_cast<double>(slam.options.stds_Q_no_odo[i]);
  noise.kf_method = mrpt::typemeta::TEnumType<mrpt::bayes::TKFMethod>::value2name(slam.KF_options.method);
  noise.data_assoc_method =
      mrpt::typemeta::TEnumType<mrpt::slam::TDataAssociationMethod>::value2name(slam.options.data_assoc_method);
  noise.data_assoc_IC_chi2_thres = slam.options.data_assoc_IC_chi2_thres;
  return noise;
}

FilterRun run_mrpt(const std::vector<MrptPair>& pairs, const MrptFilterOptions& options) {
  mrpt::slam::CRangeBearingKFSLAM2D slam;
  configure_mrpt(slam, options);
  // reset() puts the robot at (0, 0, 0) with zero covariance; move the start, keep it certain.
  auto& x = slam.internal_getXkk();
  x[0] = options.initial_pose.x();
  x[1] = options.initial_pose.y();
  x[2] = options.initial_pose.z();
  slam.internal_getPkk().asEigen() = options.initial_covariance;

  FilterRun run;
  run.name = "MRPT";
  run.poses.reserve(pairs.size());
  run.step_seconds.reserve(pairs.size());
  mrpt::poses::CPosePDFGaussian pose;
  std::size_t next_progress = 0;
  for (std::size_t k = 0; k < pairs.size(); ++k) {
    mrpt::obs::CActionCollection::Ptr action = pairs[k].action;
    mrpt::obs::CSensoryFrame::Ptr frame = pairs[k].frame;
    const auto t0 = Clock::now();
    slam.processActionObservation(action, frame);
    const auto t1 = Clock::now();
    run.step_seconds.push_back(std::chrono::duration<double>(t1 - t0).count());
    slam.getCurrentRobotPose(pose);
    run.poses.emplace_back(pose.mean.x(), pose.mean.y(), pose.mean.phi());
    run.max_state_size = std::max<std::size_t>(run.max_state_size, static_cast<std::size_t>(x.size()));
    run.landmark_counts.push_back(static_cast<std::size_t>(x.size() - 3) / 2);
    if (options.progress && k >= next_progress) {
      fmt::print(stderr, "\r  MRPT    {:3.0f} % (step {}, {} landmarks, {:.1f} s)",
                 100.0 * static_cast<double>(k) / static_cast<double>(pairs.size()), k, (x.size() - 3) / 2,
                 std::accumulate(run.step_seconds.begin(), run.step_seconds.end(), 0.0));
      next_progress = k + pairs.size() / 100 + 1;
    }
  }
  if (options.progress) fmt::print(stderr, "\r  MRPT    100 %                      \n");
  for (double s : run.step_seconds) run.total_seconds += s;

  std::vector<mrpt::math::TPoint2D> positions;
  std::map<unsigned int, mrpt::maps::CLandmark::TLandmarkID> ids;
  mrpt::math::CVectorDouble state;
  mrpt::math::CMatrixDouble covariance;
  slam.getCurrentState(pose, positions, ids, state, covariance);
  for (std::size_t i = 0; i < positions.size(); ++i) {
    const auto it = ids.find(static_cast<unsigned int>(i));
    const std::int64_t id = it != ids.end() ? static_cast<std::int64_t>(it->second) : static_cast<std::int64_t>(i);
    run.landmarks[id] = Eigen::Vector2d(positions[i].x, positions[i].y);
  }
  return run;
}

FilterRun run_ekfslam(const std::vector<Step>& steps, const EkfslamFilterOptions& options) {
  pipelines::RangeBearingSlamConfig config;
  config.sigma_range = options.sigma_range;
  config.sigma_bearing = options.sigma_bearing;
  config.covariance_form = CovarianceUpdateForm::kStandard;
  if (!steps.empty()) config.sensor.mount = steps.front().sensor_mount;
  if (!options.unknown_association) {
    // MRPT's semantics (see the header): no gate, no confirmation, no removal, one
    // batched update per scan.
    config.confirmations_to_initialize = 1;
    config.gate_probability = 1.0 - 1e-15;  // chi2(2) quantile ~69: nothing real fails it
    config.max_consecutive_rejections = 0;
    config.batch_update = true;
  } else {
    config.gate_probability = options.gate_probability;
    config.max_range = options.max_range;
    config.field_of_view = options.field_of_view;
    if (options.mrpt_map_management) {
      config.confirmations_to_initialize = 1;
      config.max_consecutive_rejections = 0;
      config.detection_min_visible = 0;
      config.probation_scans = 0;
    }
  }
  pipelines::RangeBearingSlam slam(config, options.initial_pose, options.initial_covariance);

  FilterRun run;
  run.name = "ekfslam";
  run.poses.reserve(steps.size());
  run.step_seconds.reserve(steps.size());
  std::vector<pipelines::RangeBearingReading> known, fresh;
  std::vector<Eigen::Vector2d> unknown;
  const Eigen::Matrix3d Q_no_odometry = options.stds_no_odometry.cwiseAbs2().asDiagonal();
  std::size_t next_progress = 0;
  for (std::size_t k = 0; k < steps.size(); ++k) {
    const Step& step = steps[k];
    if (step.sensor_mount != config.sensor.mount) {
      throw std::runtime_error("the sensor pose on the robot changes between steps: not supported");
    }
    const auto t0 = Clock::now();
    // MRPT does not predict while the map is empty; in ekfslam's own unknown-association
    // mode the filter always predicts.
    if (options.unknown_association || slam.filter().landmark_count() > 0) {
      if (step.has_odometry) {
        Eigen::Matrix3d J_pose, J_increment;
        const Eigen::Vector3d next = compose_se2(slam.pose(), step.increment, &J_pose, &J_increment);
        slam.predict(next, J_pose, J_increment * step.increment_covariance * J_increment.transpose());
      } else {
        slam.predict(slam.pose(), Eigen::Matrix3d::Identity(), Q_no_odometry);
      }
    }
    if (!options.unknown_association) {
      known.clear();
      fresh.clear();
      for (const Reading& r : step.readings) {
        (slam.filter().has_landmark(r.id) ? known : fresh).push_back({r.id, Eigen::Vector2d(r.range, r.bearing)});
      }
      if (!known.empty() && options.fuse_everything) {
        std::vector<LinearizedObservation> batch;
        for (const auto& r : known) batch.push_back(slam.linearize(r.landmark, r.range_bearing));
        slam.filter().update(stack_observations(batch), config.covariance_form);
        slam.filter().set_mean_entry(2, wrap_angle(slam.filter().mean()(2)));
      } else if (!known.empty()) {
        run.rejected += slam.observe_known(known).rejected;
      }
      if (!fresh.empty()) run.rejected += slam.observe_known(fresh).rejected;
    } else {
      unknown.clear();
      for (const Reading& r : step.readings) unknown.emplace_back(r.range, r.bearing);
      run.rejected += slam.observe_unknown(unknown, options.association).rejected;
    }
    const auto t1 = Clock::now();
    run.step_seconds.push_back(std::chrono::duration<double>(t1 - t0).count());
    run.poses.push_back(slam.pose());
    run.max_state_size = std::max<std::size_t>(run.max_state_size, static_cast<std::size_t>(slam.filter().dim()));
    run.landmark_counts.push_back(slam.filter().landmark_count());
    if (options.progress && k >= next_progress) {
      fmt::print(stderr, "\r  ekfslam {:3.0f} % ({} landmarks)", 100.0 * static_cast<double>(k) / static_cast<double>(steps.size()),
                 slam.filter().landmark_count());
      next_progress = k + steps.size() / 20 + 1;
    }
  }
  if (options.progress) fmt::print(stderr, "\r  ekfslam 100 %                      \n");
  for (double s : run.step_seconds) run.total_seconds += s;
  for (const LandmarkSlot& slot : slam.filter().landmarks()) {
    run.landmarks[slot.id] = slam.filter().landmark_mean(slot.id);
  }
  return run;
}

void fold_first_increment(std::vector<Step>& steps, Eigen::Vector3d& pose, Eigen::Matrix3d& covariance) {
  if (steps.empty() || !steps.front().has_odometry) return;
  Step& first = steps.front();
  Eigen::Matrix3d J_pose, J_increment;
  pose = compose_se2(pose, first.increment, &J_pose, &J_increment);
  covariance = J_pose * covariance * J_pose.transpose() +
               J_increment * first.increment_covariance * J_increment.transpose();
  first.increment.setZero();
  first.increment_covariance.setZero();
}

// ---------------------------------------------------------------------------

AteResult planar_ate(const std::vector<Eigen::Vector3d>& truth, const std::vector<Eigen::Vector3d>& estimate,
                     AlignmentMode alignment) {
  if (truth.size() != estimate.size() || truth.empty()) {
    throw std::invalid_argument(fmt::format("planar_ate: {} true poses, {} estimates", truth.size(), estimate.size()));
  }
  std::vector<PlanarStampedPose> reference_rows, estimate_rows;
  for (std::size_t i = 0; i < truth.size(); ++i) {
    const double t = static_cast<double>(i);
    reference_rows.push_back({t, truth[i].x(), truth[i].y(), truth[i].z()});
    estimate_rows.push_back({t, estimate[i].x(), estimate[i].y(), estimate[i].z()});
  }
  return absolute_trajectory_error(planar_trajectory(reference_rows), planar_trajectory(estimate_rows),
                                   {alignment, 0});
}

MapErrors landmark_errors(const std::map<std::int64_t, Eigen::Vector2d>& estimate,
                          const std::map<std::int64_t, Eigen::Vector2d>& truth) {
  MapErrors errors;
  Eigen::Matrix2Xd estimated(2, 0), reference(2, 0);
  for (const auto& [id, position] : estimate) {
    const auto it = truth.find(id);
    if (it == truth.end()) {
      ++errors.without_truth;
      continue;
    }
    estimated.conservativeResize(2, estimated.cols() + 1);
    reference.conservativeResize(2, reference.cols() + 1);
    estimated.col(estimated.cols() - 1) = position;
    reference.col(reference.cols() - 1) = it->second;
  }
  errors.matched = static_cast<std::size_t>(estimated.cols());
  if (errors.matched > 0) errors.statistics = landmark_map_error(estimated, reference, AlignmentMode::kNone).statistics;
  return errors;
}

double max_pose_difference(const std::vector<Eigen::Vector3d>& a, const std::vector<Eigen::Vector3d>& b) {
  double worst = 0.0;
  for (std::size_t i = 0; i < std::min(a.size(), b.size()); ++i) {
    worst = std::max(worst, (a[i].head<2>() - b[i].head<2>()).norm());
  }
  return worst;
}

double max_heading_difference(const std::vector<Eigen::Vector3d>& a, const std::vector<Eigen::Vector3d>& b) {
  double worst = 0.0;
  for (std::size_t i = 0; i < std::min(a.size(), b.size()); ++i) {
    worst = std::max(worst, std::abs(wrap_angle(a[i].z() - b[i].z())));
  }
  return worst;
}

double max_landmark_difference(const std::map<std::int64_t, Eigen::Vector2d>& a,
                               const std::map<std::int64_t, Eigen::Vector2d>& b) {
  double worst = 0.0;
  for (const auto& [id, position] : a) {
    const auto it = b.find(id);
    if (it != b.end()) worst = std::max(worst, (position - it->second).norm());
  }
  return worst;
}

// ---------------------------------------------------------------------------

double mean_microseconds(const std::vector<double>& seconds) {
  if (seconds.empty()) return 0.0;
  double sum = 0.0;
  for (double s : seconds) sum += s;
  return 1e6 * sum / static_cast<double>(seconds.size());
}

double median_microseconds(std::vector<double> seconds) {
  if (seconds.empty()) return 0.0;
  const std::size_t mid = seconds.size() / 2;
  std::nth_element(seconds.begin(), seconds.begin() + static_cast<std::ptrdiff_t>(mid), seconds.end());
  double median = seconds[mid];
  if (seconds.size() % 2 == 0) {
    median = 0.5 * (median + *std::max_element(seconds.begin(), seconds.begin() + static_cast<std::ptrdiff_t>(mid)));
  }
  return 1e6 * median;
}

std::string format_duration(double seconds) {
  const double a = std::abs(seconds);
  if (a >= 1.0) return fmt::format("{:.3f} s", seconds);
  if (a >= 1e-3) return fmt::format("{:.3f} ms", 1e3 * seconds);
  return fmt::format("{:.2f} us", 1e6 * seconds);
}

void print_table(const std::vector<std::string>& header, const std::vector<TableRow>& rows,
                 std::size_t left_columns, bool last_left) {
  const std::size_t columns = header.size();
  std::vector<std::size_t> widths(columns, 0);
  for (std::size_t c = 0; c < columns; ++c) widths[c] = header[c].size();
  for (const TableRow& row : rows) {
    widths[0] = std::max(widths[0], row.label.size());
    for (std::size_t c = 0; c < row.cells.size() && c + 1 < columns; ++c) {
      widths[c + 1] = std::max(widths[c + 1], row.cells[c].size());
    }
  }
  auto left = [&](std::size_t c) { return c < left_columns || (last_left && c + 1 == columns); };
  auto line = [&](const std::vector<std::string>& cells) {
    std::string out = "|";
    for (std::size_t c = 0; c < columns; ++c) {
      const std::string& text = c < cells.size() ? cells[c] : std::string();
      out += left(c) ? fmt::format(" {:<{}} |", text, widths[c]) : fmt::format(" {:>{}} |", text, widths[c]);
    }
    fmt::print("{}\n", out);
  };
  line(header);
  std::string rule = "|";
  for (std::size_t c = 0; c < columns; ++c) {
    rule += left(c) ? fmt::format("{:-<{}}|", "", widths[c] + 2) : fmt::format("{:-<{}}:|", "", widths[c] + 1);
  }
  fmt::print("{}\n", rule);
  for (const TableRow& row : rows) {
    std::vector<std::string> cells{row.label};
    cells.insert(cells.end(), row.cells.begin(), row.cells.end());
    line(cells);
  }
}

}  // namespace ekfslam::mrpt_comparison
