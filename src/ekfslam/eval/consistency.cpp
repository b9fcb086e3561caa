#include "ekfslam/eval/consistency.hpp"

#include <fmt/format.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <stdexcept>

#include "ekfslam/core/chi_square.hpp"

namespace ekfslam::eval {

double normalized_error_squared(const Eigen::VectorXd& error, const Eigen::MatrixXd& covariance) {
  if (covariance.rows() != error.size() || covariance.cols() != error.size()) {
    throw std::invalid_argument(fmt::format("NEES: a {}-vector error against a {}x{} covariance",
                                            error.size(), covariance.rows(), covariance.cols()));
  }
  const Eigen::LLT<Eigen::MatrixXd> llt(covariance);
  if (llt.info() != Eigen::Success) {
    throw std::runtime_error("NEES: covariance is not positive definite");
  }
  return error.dot(llt.solve(error));
}

ChiSquareBand average_nees_band(int dim, int runs, double probability) {
  if (dim <= 0 || runs <= 0) throw std::invalid_argument("NEES band: dim and runs must be > 0");
  const double dof = static_cast<double>(dim) * runs;
  const double tail = 0.5 * (1.0 - probability);
  return {chi_square_quantile(tail, dof) / runs, chi_square_quantile(1.0 - tail, dof) / runs};
}

BandReport band_report(const std::vector<double>& averaged_nees, const ChiSquareBand& band) {
  BandReport report;
  report.steps = averaged_nees.size();
  for (std::size_t k = 0; k < averaged_nees.size(); ++k) {
    const double v = averaged_nees[k];
    if (v > band.upper) {
      ++report.above;
      if (report.first_step_above < 0) report.first_step_above = static_cast<long>(k);
    } else if (v < band.lower) {
      ++report.below;
    } else {
      ++report.inside;
    }
    report.max_ratio_to_upper = std::max(report.max_ratio_to_upper, v / band.upper);
  }
  if (report.steps > 0) {
    report.fraction_inside = static_cast<double>(report.inside) / static_cast<double>(report.steps);
    report.final_value = averaged_nees.back();
  }
  const std::size_t n = averaged_nees.size();
  if (n >= 10) {
    for (std::size_t d = 0; d < 10; ++d) {
      const std::size_t begin = d * n / 10, end = (d + 1) * n / 10;
      std::size_t in = 0;
      for (std::size_t k = begin; k < end; ++k) in += band.contains(averaged_nees[k]) ? 1 : 0;
      report.decile_fraction_inside.push_back(static_cast<double>(in) /
                                              static_cast<double>(end - begin));
    }
  }
  // Scan from the end: count of steps above the band in the suffix starting at k.
  std::size_t above_in_suffix = 0;
  for (std::size_t k = n; k-- > 0;) {
    above_in_suffix += averaged_nees[k] > band.upper ? 1 : 0;
    const std::size_t suffix = n - k;
    if (suffix >= 10 && static_cast<double>(above_in_suffix) >= 0.9 * static_cast<double>(suffix)) {
      report.lasting_exit_step = static_cast<long>(k);
    }
  }
  return report;
}

}  // namespace ekfslam::eval
