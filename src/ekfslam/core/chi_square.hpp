#pragma once
// Chi-square distribution: the CDF and its quantiles, for innovation gating and
// consistency (NEES/NIS) bands. Written here rather than pulled from Boost so the
// core depends on Eigen alone.

namespace ekfslam {

/// Regularised lower incomplete gamma function P(a, x), a > 0, x >= 0.
double regularized_gamma_p(double a, double x);

/// CDF of the chi-square distribution with `dof` degrees of freedom at x.
double chi_square_cdf(double x, double dof);

/// Quantile: the x with chi_square_cdf(x, dof) == probability, 0 < probability < 1.
/// Throws std::invalid_argument outside that range or for dof <= 0.
double chi_square_quantile(double probability, double dof);

}  // namespace ekfslam
