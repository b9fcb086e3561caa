#pragma once
// Central-difference Jacobians, the reference every analytic Jacobian is tested
// against (as in GTSAM's numericalDerivative).
//
// Column i is (f(x + h_i e_i) - f(x - h_i e_i)) / (2 h_i) with h_i = step * max(1, |x_i|):
// a relative step for large coordinates, an absolute one near zero. With the default
// step 1e-6 the truncation error is ~1e-12 |f'''| and the rounding error ~1e-10 |f|,
// so analytic and numerical Jacobians of well-scaled models agree to ~1e-9.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <functional>
#include <stdexcept>

namespace ekfslam {

using VectorFunction = std::function<Eigen::VectorXd(const Eigen::VectorXd&)>;
/// difference(a, b) = "a - b" in the output space, e.g. with wrapped angles.
using VectorDifference =
    std::function<Eigen::VectorXd(const Eigen::VectorXd&, const Eigen::VectorXd&)>;

/// Numerical Jacobian of f at x, outputs differenced by `difference` (so an angle
/// output that wraps between x - h and x + h still differences correctly).
inline Eigen::MatrixXd numerical_jacobian(const VectorFunction& f, const Eigen::VectorXd& x,
                                          const VectorDifference& difference, double step = 1e-6) {
  if (!(step > 0.0) || !std::isfinite(step)) {
    throw std::invalid_argument("numerical_jacobian: step must be positive and finite");
  }
  const Eigen::Index input_dim = x.size();
  Eigen::MatrixXd jacobian;
  Eigen::VectorXd x_plus = x;
  Eigen::VectorXd x_minus = x;
  for (Eigen::Index i = 0; i < input_dim; ++i) {
    const double h = step * std::max(1.0, std::abs(x(i)));
    x_plus(i) = x(i) + h;
    x_minus(i) = x(i) - h;
    const Eigen::VectorXd column = difference(f(x_plus), f(x_minus)) / (2.0 * h);
    if (i == 0) jacobian.resize(column.size(), input_dim);
    if (column.size() != jacobian.rows()) {
      throw std::invalid_argument("numerical_jacobian: f changed its output size");
    }
    jacobian.col(i) = column;
    x_plus(i) = x(i);
    x_minus(i) = x(i);
  }
  return jacobian;
}

/// Numerical Jacobian of f at x with plain subtraction of outputs.
inline Eigen::MatrixXd numerical_jacobian(const VectorFunction& f, const Eigen::VectorXd& x,
                                          double step = 1e-6) {
  return numerical_jacobian(
      f, x,
      [](const Eigen::VectorXd& a, const Eigen::VectorXd& b) -> Eigen::VectorXd { return a - b; },
      step);
}

/// Largest entrywise |analytic - numerical| / max(1, |numerical|): a relative error
/// for large entries, an absolute one for small ones. Throws on a size mismatch.
inline double jacobian_error(const Eigen::MatrixXd& analytic, const Eigen::MatrixXd& numerical) {
  if (analytic.rows() != numerical.rows() || analytic.cols() != numerical.cols()) {
    throw std::invalid_argument("jacobian_error: matrices differ in size");
  }
  if (analytic.size() == 0) return 0.0;
  const Eigen::ArrayXXd scale = numerical.array().abs().max(1.0);
  return ((analytic - numerical).array().abs() / scale).maxCoeff();
}

}  // namespace ekfslam
