#include "ekfslam/pipelines/mrclam/mrclam_calibration.hpp"

#include <fmt/format.h>

#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/models/unicycle.hpp"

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

}  // namespace

MrclamNoiseModel calibrate_mrclam_noise(const MrclamDataset& dataset, const std::vector<int>& robots) {
  constexpr double kBinWidth = 1.0;  // m
  constexpr int kBins = 8;
  std::vector<std::vector<double>> range_residuals(kBins);
  std::vector<double> bearing_residuals;
  std::vector<double> speed_errors, turn_errors;
  constexpr double kWindow = 5.0;  // s over which odometry is compared with Vicon motion
  for (int robot : robots) {
    const MrclamRobotData& data = dataset.robot(robot);
    const PlanarPoseInterpolator truth(data.groundtruth, 0.25);
    for (const auto& m : data.measurements) {
      int subject = 0;
      if (dataset.classify_barcode(m.barcode, &subject) != MrclamSubjectKind::kLandmark) continue;
      const auto pose = truth.at(m.time);
      const MrclamLandmark* landmark = dataset.landmark(subject);
      if (!pose || landmark == nullptr) continue;
      const Eigen::Vector2d d = landmark->position - pose->head<2>();
      const double range = d.norm();
      const auto bin = static_cast<std::size_t>(std::min<double>(kBins - 1, range / kBinWidth));
      range_residuals[bin].push_back(m.range_bearing.x() - range);
      bearing_residuals.push_back(wrap_angle(m.range_bearing.y() - (std::atan2(d.y(), d.x()) - pose->z())));
    }
    // Odometry against Vicon: dead-reckon from the Vicon pose over windows of
    // kWindow seconds and compare the end pose. Odometry errors are correlated in time
    // (slip, scale), so a short-window comparison would understate the drift the
    // filter must allow for; over a few seconds the accumulated error is what counts.
    const auto& odo = data.odometry;
    std::size_t begin = 0;
    while (begin + 1 < odo.size()) {
      const auto p0 = truth.at(odo[begin].time);
      std::size_t end = begin;
      Eigen::Vector3d pose = p0 ? *p0 : Eigen::Vector3d::Zero();
      while (end + 1 < odo.size() && odo[end + 1].time - odo[begin].time <= kWindow) {
        pose = models::unicycle_predict(pose, odo[end].velocity, odo[end + 1].time - odo[end].time);
        ++end;
      }
      const double span = odo[end].time - odo[begin].time;
      const auto p1 = truth.at(odo[end].time);
      if (span > 0.8 * kWindow && p0 && p1) {
        const Eigen::Vector2d error = pose.head<2>() - p1->head<2>();
        const Eigen::Vector2d along(std::cos(p1->z()), std::sin(p1->z()));
        speed_errors.push_back(error.dot(along) / span);  // mean speed error over the window
        turn_errors.push_back(wrap_angle(pose.z() - p1->z()) / span);
      }
      begin = std::max(end, begin + 1);
    }
  }
  MrclamNoiseModel model;
  std::vector<Eigen::Vector3d> bias_points, sigma_points;
  std::size_t used = 0, outliers = 0;
  for (int b = 0; b < kBins; ++b) {
    const auto& residuals = range_residuals[static_cast<std::size_t>(b)];
    if (residuals.size() < 30) continue;
    const double center = median(residuals);
    const double sigma = robust_sigma(residuals, center);
    const double range = (b + 0.5) * kBinWidth;
    bias_points.emplace_back(range, center, static_cast<double>(residuals.size()));
    sigma_points.emplace_back(range, sigma, static_cast<double>(residuals.size()));
    used += residuals.size();
    for (double r : residuals) outliers += std::abs(r - center) > 5.0 * sigma ? 1 : 0;
  }
  if (bias_points.size() < 2 || bearing_residuals.size() < 100) {
    throw std::invalid_argument(fmt::format(
        "MRCLAM calibration: only {} sightings in {} range bins on the given robots", used,
        bias_points.size()));
  }
  const Eigen::Vector2d bias = fit_line(bias_points);
  const Eigen::Vector2d sigma = fit_line(sigma_points);
  model.range_bias0 = bias(0);
  model.range_bias_slope = bias(1);
  // A sigma line must stay positive over the sensor's range: clamp the intercept.
  model.range_sigma_slope = std::max(0.0, sigma(1));
  model.range_sigma0 = std::max(0.01, sigma(0));
  const double bearing_center = median(bearing_residuals);
  model.bearing_sigma = robust_sigma(bearing_residuals, bearing_center);
  model.outlier_fraction = static_cast<double>(outliers) / static_cast<double>(used);
  model.sightings_used = used;
  if (speed_errors.size() > 20) {
    // Mean error over a window of T s has variance density / T. Plain RMS, not a
    // robust sigma: the tails (slip) are exactly what the filter has to cover.
    auto mean_square = [](const std::vector<double>& v) {
      double sum = 0.0;
      for (double x : v) sum += x * x;
      return sum / static_cast<double>(v.size());
    };
    model.speed_noise_density = mean_square(speed_errors) * kWindow;
    model.turn_rate_noise_density = mean_square(turn_errors) * kWindow;
  }
  return model;
}

}  // namespace ekfslam::pipelines
