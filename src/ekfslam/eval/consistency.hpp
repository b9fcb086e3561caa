#pragma once
// Filter consistency: NEES and NIS, and the chi-square bands they must lie in
// (Bar-Shalom, Li & Kirubarajan 2001, ch. 5.4). Averaged over N Monte-Carlo runs,
// N * mean NEES is chi-square with N * dim degrees of freedom.

#include <Eigen/Core>
#include <vector>

namespace ekfslam::eval {

/// Normalised estimation error squared e^T P^-1 e. Throws std::invalid_argument if
/// sizes disagree, std::runtime_error if P is not positive definite.
double normalized_error_squared(const Eigen::VectorXd& error, const Eigen::MatrixXd& covariance);

/// The two-sided band [lower, upper] that the average of `runs` NEES (or NIS) values
/// of a `dim`-dimensional quantity lies in with `probability` (e.g. 0.95).
struct ChiSquareBand {
  double lower = 0.0;
  double upper = 0.0;
  bool contains(double value) const { return value >= lower && value <= upper; }
};
ChiSquareBand average_nees_band(int dim, int runs, double probability = 0.95);

/// Where an averaged NEES series leaves its band.
struct BandReport {
  std::size_t steps = 0;
  std::size_t inside = 0;
  std::size_t above = 0;  ///< over-confident steps
  std::size_t below = 0;  ///< under-confident steps
  double fraction_inside = 0.0;
  long first_step_above = -1;      ///< first step over the upper bound, -1 if none
  double max_ratio_to_upper = 0.0; ///< largest value / upper bound
  double final_value = 0.0;
  /// Fraction inside the band in each tenth of the run: where it leaves, and how fast.
  std::vector<double> decile_fraction_inside;
  /// First step from which at least 90 % of all later steps lie above the band
  /// (a lasting exit, not a blip); -1 if there is none.
  long lasting_exit_step = -1;
};
BandReport band_report(const std::vector<double>& averaged_nees, const ChiSquareBand& band);

}  // namespace ekfslam::eval
