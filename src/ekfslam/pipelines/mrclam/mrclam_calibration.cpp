#include "ekfslam/pipelines/mrclam/mrclam_calibration.hpp"

#include <fmt/format.h>

#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <map>
#include <stdexcept>

#include "ekfslam/core/angles.hpp"

namespace ekfslam::pipelines {
namespace {

constexpr double kMadToSigma = 1.4826;  // sigma of a Gaussian from its median absolute deviation

double median(std::vector<double> values) {
  const auto mid = values.begin() + static_cast<std::ptrdiff_t>(values.size() / 2);
  std::nth_element(values.begin(), mid, values.end());
  return *mid;
}

double robust_sigma(const std::vector<double>& values, double center) {
  std::vector<double> deviations;
  deviations.reserve(values.size());
  for (double v : values) deviations.push_back(std::abs(v - center));
  return kMadToSigma * median(std::move(deviations));
}

// Weighted least squares y = a + b x through the bins (weights = bin counts).
Eigen::Vector2d fit_line(const std::vector<Eigen::Vector3d>& xyw) {
  Eigen::MatrixXd A(xyw.size(), 2);
  Eigen::VectorXd y(xyw.size());
  for (std::size_t i = 0; i < xyw.size(); ++i) {
    const double w = std::sqrt(xyw[i].z());
    A(static_cast<Eigen::Index>(i), 0) = w;
    A(static_cast<Eigen::Index>(i), 1) = w * xyw[i].x();
    y(static_cast<Eigen::Index>(i)) = w * xyw[i].y();
  }
  return A.colPivHouseholderQr().solve(y);
}

// Robust linear regression y = A c: iteratively reweighted least squares with Huber
// weights (k = 1.5 robust sigmas), the scale re-estimated from the MAD each round.
Eigen::VectorXd huber_fit(const Eigen::MatrixXd& A, const Eigen::VectorXd& y) {
  Eigen::VectorXd w = Eigen::VectorXd::Ones(y.size());
  Eigen::VectorXd c = Eigen::VectorXd::Zero(A.cols());
  for (int iteration = 0; iteration < 20; ++iteration) {
    const Eigen::VectorXd sw = w.cwiseSqrt();
    c = (sw.asDiagonal() * A).colPivHouseholderQr().solve(sw.asDiagonal() * y);
    const Eigen::VectorXd r = y - A * c;
    std::vector<double> residuals(r.data(), r.data() + r.size());
    const double scale = std::max(1e-9, robust_sigma(residuals, 0.0));
    for (Eigen::Index i = 0; i < r.size(); ++i) {
      const double u = std::abs(r(i)) / (1.5 * scale);
      w(i) = u <= 1.0 ? 1.0 : 1.0 / u;
    }
  }
  return c;
}

// Non-negative least squares for a handful of unknowns: ordinary least squares, then
// the most negative coefficient is pinned to zero and the rest refitted, until none is.
Eigen::VectorXd nonnegative_fit(const Eigen::MatrixXd& A, const Eigen::VectorXd& y) {
  std::vector<bool> active(static_cast<std::size_t>(A.cols()), true);
  Eigen::VectorXd c = Eigen::VectorXd::Zero(A.cols());
  for (Eigen::Index round = 0; round < A.cols(); ++round) {
    std::vector<Eigen::Index> columns;
    for (Eigen::Index j = 0; j < A.cols(); ++j) {
      if (active[static_cast<std::size_t>(j)]) columns.push_back(j);
    }
    if (columns.empty()) break;
    Eigen::MatrixXd B(A.rows(), static_cast<Eigen::Index>(columns.size()));
    for (std::size_t k = 0; k < columns.size(); ++k) B.col(static_cast<Eigen::Index>(k)) = A.col(columns[k]);
    const Eigen::VectorXd sub = B.colPivHouseholderQr().solve(y);
    c.setZero();
    Eigen::Index worst = -1;
    for (std::size_t k = 0; k < columns.size(); ++k) {
      c(columns[k]) = sub(static_cast<Eigen::Index>(k));
      if (sub(static_cast<Eigen::Index>(k)) < 0.0 && (worst < 0 || sub(static_cast<Eigen::Index>(k)) < c(worst))) {
        worst = columns[k];
      }
    }
    if (worst < 0) break;
    active[static_cast<std::size_t>(worst)] = false;
  }
  return c.cwiseMax(0.0);
}

// One odometry window [begin, end) of rows compared with the Vicon motion over the
// same span shifted by the latency.
struct OdometryWindow {
  double span = 0.0;         ///< s
  double logged_turn = 0.0;  ///< integral of logged omega, rad
  double logged_path = 0.0;  ///< integral of logged v, m
  double true_turn = 0.0;    ///< Vicon heading change, rad
  double true_path = 0.0;    ///< Vicon path length along the heading (signed), m
  double v2 = 0.0;           ///< integral of logged v^2 (s m^2/s^2)
  double w2 = 0.0;           ///< integral of logged omega^2
};

std::vector<OdometryWindow> odometry_windows(const MrclamRobotData& data, const PlanarPoseInterpolator& truth,
                                             double window, double latency, std::size_t stride) {
  std::vector<OdometryWindow> windows;
  const auto& odo = data.odometry;
  constexpr double kStep = 0.05;  // s, sampling of the Vicon path
  for (std::size_t begin = 0; begin + 1 < odo.size(); begin += stride) {
    OdometryWindow w;
    std::size_t end = begin;
    while (end + 1 < odo.size() && odo[end + 1].time - odo[begin].time <= window) {
      const double dt = odo[end + 1].time - odo[end].time;
      const Eigen::Vector2d& u = odo[end].velocity;
      w.logged_path += u.x() * dt;
      w.logged_turn += u.y() * dt;
      w.v2 += u.x() * u.x() * dt;
      w.w2 += u.y() * u.y() * dt;
      ++end;
    }
    w.span = odo[end].time - odo[begin].time;
    if (w.span < 0.8 * window) continue;
    const double t0 = odo[begin].time + latency, t1 = odo[end].time + latency;
    auto previous = truth.at(t0);
    if (!previous) continue;
    bool complete = true;
    const int steps = std::max(1, static_cast<int>(std::ceil((t1 - t0) / kStep)));
    for (int k = 1; k <= steps; ++k) {
      const auto pose = truth.at(t0 + (t1 - t0) * k / steps);
      if (!pose) {
        complete = false;
        break;
      }
      const double turn = wrap_angle(pose->z() - previous->z());
      const double heading = previous->z() + 0.5 * turn;
      const Eigen::Vector2d step = pose->head<2>() - previous->head<2>();
      w.true_path += step.x() * std::cos(heading) + step.y() * std::sin(heading);
      w.true_turn += turn;
      previous = pose;
    }
    if (complete) windows.push_back(w);
  }
  return windows;
}

}  // namespace

std::vector<int> mrclam_other_robots(int robot) {
  std::vector<int> others;
  for (int r = 1; r <= kMrclamRobotCount; ++r) {
    if (r != robot) others.push_back(r);
  }
  return others;
}

MrclamNoiseModel calibrate_mrclam_noise(const MrclamDataset& dataset, const std::vector<int>& robots,
                                        const MrclamCalibrationOptions& options) {
  MrclamNoiseModel model;
  std::vector<PlanarPoseInterpolator> truths;
  for (int robot : robots) truths.emplace_back(dataset.robot(robot).groundtruth, 0.25);

  // ---- Camera: every landmark sighting against the Vicon pose and the survey. ----
  struct Sighting {
    double time;
    int subject;
    double range, bearing;     // measured
    double true_range, true_bearing;
    std::size_t robot;  // index into `robots`
  };
  std::vector<Sighting> sightings;
  for (std::size_t k = 0; k < robots.size(); ++k) {
    for (const auto& m : dataset.robot(robots[k]).measurements) {
      int subject = 0;
      if (dataset.classify_barcode(m.barcode, &subject) != MrclamSubjectKind::kLandmark) continue;
      const auto pose = truths[k].at(m.time);
      const MrclamLandmark* landmark = dataset.landmark(subject);
      if (!pose || landmark == nullptr) continue;
      const Eigen::Vector2d d = landmark->position - pose->head<2>();
      sightings.push_back({m.time, subject, m.range_bearing.x(), m.range_bearing.y(), d.norm(),
                           wrap_angle(std::atan2(d.y(), d.x()) - pose->z()), k});
    }
  }
  if (sightings.size() < 200) {
    throw std::invalid_argument(
        fmt::format("MRCLAM calibration: only {} landmark sightings on the given robots", sightings.size()));
  }
  const auto n = static_cast<Eigen::Index>(sightings.size());
  {
    // r_measured - r = c0 + c1 r + c2 r b^2
    Eigen::MatrixXd A(n, options.fit_range_bearing_coeff ? 3 : 2);
    Eigen::VectorXd y(n);
    for (Eigen::Index i = 0; i < n; ++i) {
      const Sighting& s = sightings[static_cast<std::size_t>(i)];
      A(i, 0) = 1.0;
      A(i, 1) = s.true_range;
      if (options.fit_range_bearing_coeff) A(i, 2) = s.true_range * s.bearing * s.bearing;
      y(i) = s.range - s.true_range;
    }
    const Eigen::VectorXd c = huber_fit(A, y);
    model.range_bias0 = c(0);
    model.range_scale = c(1);
    model.range_bearing_coeff = options.fit_range_bearing_coeff ? c(2) : 0.0;
  }
  if (options.fit_bearing_bias) {
    Eigen::MatrixXd A(n, 2);
    Eigen::VectorXd y(n);
    for (Eigen::Index i = 0; i < n; ++i) {
      const Sighting& s = sightings[static_cast<std::size_t>(i)];
      A(i, 0) = 1.0;
      A(i, 1) = s.bearing * s.bearing;
      y(i) = wrap_angle(s.bearing - s.true_bearing);
    }
    const Eigen::VectorXd c = huber_fit(A, y);
    model.bearing_bias0 = c(0);
    model.bearing_bias2 = c(1);
  }
  constexpr double kBinWidth = 1.0;  // m
  constexpr int kBins = 8;
  std::vector<std::vector<double>> range_residuals(kBins);
  std::vector<double> bearing_residuals;
  for (const Sighting& s : sightings) {
    const auto bin = static_cast<std::size_t>(std::min<double>(kBins - 1, s.true_range / kBinWidth));
    range_residuals[bin].push_back(model.corrected_range(s.range, s.bearing) - s.true_range);
    bearing_residuals.push_back(wrap_angle(model.corrected_bearing(s.bearing) - s.true_bearing));
  }
  std::vector<Eigen::Vector3d> sigma_points;
  std::size_t used = 0, outliers = 0;
  for (int b = 0; b < kBins; ++b) {
    const auto& residuals = range_residuals[static_cast<std::size_t>(b)];
    if (residuals.size() < 30) continue;
    const double center = median(residuals);
    const double sigma = robust_sigma(residuals, center);
    sigma_points.emplace_back((b + 0.5) * kBinWidth, sigma, static_cast<double>(residuals.size()));
    used += residuals.size();
    for (double r : residuals) outliers += std::abs(r - center) > 5.0 * sigma ? 1 : 0;
  }
  if (sigma_points.size() < 2) {
    throw std::invalid_argument(fmt::format(
        "MRCLAM calibration: only {} sightings in {} range bins on the given robots", used, sigma_points.size()));
  }
  const Eigen::Vector2d sigma = fit_line(sigma_points);
  // A sigma line must stay positive over the sensor's range: clamp the intercept.
  model.range_sigma_slope = std::max(0.0, sigma(1));
  model.range_sigma0 = std::max(0.01, sigma(0));
  model.bearing_sigma = robust_sigma(bearing_residuals, median(bearing_residuals));
  model.outlier_fraction = static_cast<double>(outliers) / static_cast<double>(used);
  {
    // Correlation of successive readings' normalised errors (same robot, same
    // landmark, < 1 s apart; readings beyond 4 sigma left out as outliers).
    std::map<std::pair<std::size_t, int>, const Sighting*> previous;
    Eigen::Vector2d sxy = Eigen::Vector2d::Zero(), sxx = Eigen::Vector2d::Zero(), syy = Eigen::Vector2d::Zero();
    auto normalised = [&](const Sighting& s) {
      return Eigen::Vector2d(
          (model.corrected_range(s.range, s.bearing) - s.true_range) / model.range_sigma(s.true_range),
          wrap_angle(model.corrected_bearing(s.bearing) - s.true_bearing) / model.bearing_sigma);
    };
    for (const Sighting& s : sightings) {
      const Eigen::Vector2d e = normalised(s);
      if (e.cwiseAbs().maxCoeff() > 4.0) continue;
      const auto key = std::make_pair(s.robot, s.subject);
      const auto it = previous.find(key);
      if (it != previous.end() && s.time - it->second->time < 1.0) {
        const Eigen::Vector2d e0 = normalised(*it->second);
        sxy += e.cwiseProduct(e0);
        sxx += e.cwiseAbs2();
        syy += e0.cwiseAbs2();
      }
      previous[key] = &s;
    }
    if (sxx.minCoeff() > 0.0) {
      const Eigen::Vector2d rho = sxy.cwiseQuotient((sxx.cwiseProduct(syy)).cwiseSqrt()).cwiseMax(0.0).cwiseMin(0.95);
      model.range_error_correlation = rho.x();
      model.bearing_error_correlation = rho.y();
    }
  }
  {
    // Each camera's own range scale error and bearing bias (medians, after the pooled
    // correction): their spread is the prior of the online estimate.
    std::vector<std::vector<double>> scale_errors(robots.size()), bearing_errors(robots.size());
    for (const Sighting& s : sightings) {
      scale_errors[s.robot].push_back(model.corrected_range(s.range, s.bearing) / s.true_range - 1.0);
      bearing_errors[s.robot].push_back(wrap_angle(model.corrected_bearing(s.bearing) - s.true_bearing));
    }
    double scale2 = 0.0, bearing2 = 0.0;
    std::size_t cameras = 0;
    for (std::size_t k = 0; k < robots.size(); ++k) {
      if (scale_errors[k].size() < 30) continue;
      scale2 += std::pow(median(scale_errors[k]), 2);
      bearing2 += std::pow(median(bearing_errors[k]), 2);
      ++cameras;
    }
    if (cameras > 0) {
      // Floors: a handful of cameras pins a spread down only roughly.
      model.camera_scale_sigma = std::max(options.camera_scale_sigma_floor, std::sqrt(scale2 / static_cast<double>(cameras)));
      model.camera_bearing_bias_sigma =
          std::max(options.camera_bearing_bias_sigma_floor, std::sqrt(bearing2 / static_cast<double>(cameras)));
    }
  }
  model.sightings_used = used;

  // ---- Odometry against the Vicon motion. ----
  if (options.fit_latency) {
    // The latency that best lines up short windows of logged turning with the Vicon
    // heading change (turn rate is the sharper signal; speed changes slowly).
    auto cost_of = [&](double latency) {
      double sxx = 0.0, sxy = 0.0, syy = 0.0;
      for (std::size_t k = 0; k < robots.size(); ++k) {
        for (const auto& w : odometry_windows(dataset.robot(robots[k]), truths[k], 0.5, latency, 7)) {
          sxx += w.logged_turn * w.logged_turn;
          sxy += w.logged_turn * w.true_turn;
          syy += w.true_turn * w.true_turn;
        }
      }
      return sxx > 0.0 ? syy - sxy * sxy / sxx : syy;  // residual after the best scale
    };
    // Coarse (0.05 s over 0..0.4 s), then fine (0.01 s) around the best.
    double best_cost = std::numeric_limits<double>::infinity();
    for (int step = 0; step <= 8; ++step) {
      const double cost = cost_of(0.05 * step);
      if (cost < best_cost) {
        best_cost = cost;
        model.odometry_latency = 0.05 * step;
      }
    }
    const double coarse = model.odometry_latency;
    for (int step = -4; step <= 4; ++step) {
      const double latency = coarse + 0.01 * step;
      if (step == 0 || latency < 0.0) continue;
      const double cost = cost_of(latency);
      if (cost < best_cost) {
        best_cost = cost;
        model.odometry_latency = latency;
      }
    }
  }
  const double window = options.odometry_window;
  model.odometry_window = window;
  std::vector<OdometryWindow> windows;
  for (std::size_t k = 0; k < robots.size(); ++k) {
    const auto w = odometry_windows(dataset.robot(robots[k]), truths[k], window, model.odometry_latency,
                                    std::max<std::size_t>(1, static_cast<std::size_t>(window * 20.0)));
    windows.insert(windows.end(), w.begin(), w.end());
  }
  if (windows.size() < 20) return model;
  if (options.fit_odometry_scale) {
    double pxx = 0.0, pxy = 0.0, txx = 0.0, txy = 0.0;
    for (const auto& w : windows) {
      pxx += w.logged_path * w.logged_path;
      pxy += w.logged_path * w.true_path;
      txx += w.logged_turn * w.logged_turn;
      txy += w.logged_turn * w.true_turn;
    }
    model.speed_scale = pxy / pxx;
    model.turn_rate_scale = txy / txx;
  }
  // Error of the corrected odometry over a window: its variance is the integral of
  // the density, q0 T + qv2 int v^2 + qw2 int omega^2 (with the corrected v, omega).
  // Plain squares, not robust: the tails (slip) are what the filter has to cover.
  const auto m = static_cast<Eigen::Index>(windows.size());
  Eigen::MatrixXd A(m, options.motion_dependent_odometry_noise ? 3 : 1);
  Eigen::VectorXd path_error2(m), turn_error2(m);
  const double sv2 = model.speed_scale * model.speed_scale, sw2 = model.turn_rate_scale * model.turn_rate_scale;
  for (Eigen::Index i = 0; i < m; ++i) {
    const OdometryWindow& w = windows[static_cast<std::size_t>(i)];
    A(i, 0) = w.span;
    if (options.motion_dependent_odometry_noise) {
      A(i, 1) = sv2 * w.v2;
      A(i, 2) = sw2 * w.w2;
    }
    path_error2(i) = std::pow(model.speed_scale * w.logged_path - w.true_path, 2);
    turn_error2(i) = std::pow(model.turn_rate_scale * w.logged_turn - w.true_turn, 2);
  }
  const Eigen::VectorXd qv = nonnegative_fit(A, path_error2);
  const Eigen::VectorXd qw = nonnegative_fit(A, turn_error2);
  constexpr double kFloor = 1e-7;  // keeps the covariance positive definite when still
  model.speed_noise_floor = std::max(kFloor, qv(0));
  model.turn_noise_floor = std::max(kFloor, qw(0));
  if (options.motion_dependent_odometry_noise) {
    model.speed_noise_per_v2 = qv(1);
    model.speed_noise_per_w2 = qv(2);
    model.turn_noise_per_v2 = qw(1);
    model.turn_noise_per_w2 = qw(2);
  }
  return model;
}

}  // namespace ekfslam::pipelines
