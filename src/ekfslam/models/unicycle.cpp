#include "ekfslam/models/unicycle.hpp"

#include <cmath>
#include <stdexcept>

#include "ekfslam/core/angles.hpp"

namespace ekfslam::models {
namespace {

// The arc coefficients A = sin(a)/a, B = (1 - cos(a))/a and their derivatives.
struct ArcCoefficients {
  double A = 1.0;
  double B = 0.0;
  double dA = 0.0;
  double dB = 0.5;
};

ArcCoefficients arc_coefficients(double alpha) {
  ArcCoefficients k;
  if (std::abs(alpha) < 0.5) {
    // A  = sum (-1)^n a^(2n)   / (2n+1)!      B  = sum (-1)^n a^(2n+1) / (2n+2)!
    // A' = sum (-1)^n 2n a^(2n-1) / (2n+1)!   B' = sum (-1)^n (2n+1) a^(2n) / (2n+2)!
    // Ten terms: the first dropped one is below 1e-25 for |a| < 0.5.
    k = ArcCoefficients{0.0, 0.0, 0.0, 0.0};
    double power = 1.0;           // a^(2n)
    double previous_power = 0.0;  // a^(2n-2), for A' (whose n = 0 term is zero)
    double factorial = 1.0;       // (2n+1)!
    double sign = 1.0;
    for (int n = 0; n < 10; ++n) {
      const double two_n = 2.0 * n;
      k.A += sign * power / factorial;
      k.B += sign * power * alpha / (factorial * (two_n + 2.0));
      k.dA += sign * two_n * previous_power * alpha / factorial;
      k.dB += sign * (two_n + 1.0) * power / (factorial * (two_n + 2.0));
      previous_power = power;
      power *= alpha * alpha;
      factorial *= (two_n + 2.0) * (two_n + 3.0);
      sign = -sign;
    }
    return k;
  }
  const double sine = std::sin(alpha);
  const double cosine = std::cos(alpha);
  const double half_sine = std::sin(0.5 * alpha);
  const double one_minus_cos = 2.0 * half_sine * half_sine;  // no cancellation
  k.A = sine / alpha;
  k.B = one_minus_cos / alpha;
  k.dA = (alpha * cosine - sine) / (alpha * alpha);
  k.dB = (alpha * sine - one_minus_cos) / (alpha * alpha);
  return k;
}

}  // namespace

Eigen::Vector3d unicycle_predict(const Eigen::Vector3d& pose, const Eigen::Vector2d& control,
                                 double dt, Eigen::Matrix3d* J_pose,
                                 Eigen::Matrix<double, 3, 2>* J_control) {
  if (!(dt >= 0.0) || !std::isfinite(dt)) {
    throw std::invalid_argument("unicycle_predict: dt must be non-negative and finite");
  }
  if (!pose.allFinite() || !control.allFinite()) {
    throw std::invalid_argument("unicycle_predict: pose and control must be finite");
  }
  const double v = control(0);
  const double omega = control(1);
  const double theta = pose(2);
  const double alpha = omega * dt;
  const double distance = v * dt;
  const ArcCoefficients k = arc_coefficients(alpha);
  const double c = std::cos(theta);
  const double s = std::sin(theta);
  // Displacement per unit distance, and its derivative with respect to alpha.
  const double ux = c * k.A - s * k.B;
  const double uy = s * k.A + c * k.B;
  const double dux = c * k.dA - s * k.dB;
  const double duy = s * k.dA + c * k.dB;
  const double dx = distance * ux;
  const double dy = distance * uy;

  if (J_pose) {
    *J_pose << 1.0, 0.0, -dy,  //
        0.0, 1.0, dx,          //
        0.0, 0.0, 1.0;
  }
  if (J_control) {
    *J_control << dt * ux, distance * dt * dux,  //
        dt * uy, distance * dt * duy,            //
        0.0, dt;
  }
  return Eigen::Vector3d(pose(0) + dx, pose(1) + dy, wrap_angle(theta + alpha));
}

}  // namespace ekfslam::models
