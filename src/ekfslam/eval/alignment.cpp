#include "ekfslam/eval/alignment.hpp"

#include <fmt/format.h>

#include <Eigen/SVD>
#include <cmath>
#include <stdexcept>

namespace ekfslam {
namespace {

template <int Dim>
struct SimilarityEstimate {
  Eigen::Matrix<double, Dim, Dim> rotation;
  Eigen::Matrix<double, Dim, 1> translation;
  double scale;
};

/// Umeyama's equations (34)-(43), numbered as in the paper.
template <int Dim>
SimilarityEstimate<Dim> umeyama(const Eigen::Matrix<double, Dim, Eigen::Dynamic>& x,
                                const Eigen::Matrix<double, Dim, Eigen::Dynamic>& y,
                                bool with_scale) {
  using Vector = Eigen::Matrix<double, Dim, 1>;
  using Matrix = Eigen::Matrix<double, Dim, Dim>;
  if (x.cols() != y.cols()) {
    throw std::invalid_argument(fmt::format(
        "Umeyama alignment: point sets differ in size ({} vs {})", x.cols(), y.cols()));
  }
  if (x.cols() == 0) throw std::invalid_argument("Umeyama alignment: no points");
  const double n = static_cast<double>(x.cols());

  const Vector mean_x = x.rowwise().mean();  // (34)
  const Vector mean_y = y.rowwise().mean();  // (35)
  const Eigen::Matrix<double, Dim, Eigen::Dynamic> x_centred = x.colwise() - mean_x;
  const Eigen::Matrix<double, Dim, Eigen::Dynamic> y_centred = y.colwise() - mean_y;
  const double variance_x = x_centred.squaredNorm() / n;                 // (36)
  const Matrix covariance = y_centred * x_centred.transpose() / n;       // (38)

  const Eigen::JacobiSVD<Matrix> svd(covariance, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Vector singular_values = svd.singularValues();
  // Rank >= Dim - 1 makes the rotation unique (the paper's condition after (39)).
  // Relative threshold: absolute figures scale with the square of the coordinates.
  const double rank_threshold = 1e-12 * singular_values(0);
  Eigen::Index rank = 0;
  for (Eigen::Index i = 0; i < Dim; ++i) {
    if (singular_values(i) > rank_threshold && singular_values(i) > 0.0) ++rank;
  }
  if (rank < Dim - 1) {
    throw std::invalid_argument(fmt::format(
        "Umeyama alignment: degenerate point configuration (covariance rank {} < {}; {} points)",
        rank, Dim - 1, x.cols()));
  }

  Matrix sign = Matrix::Identity();  // (43): keep a proper rotation, det = +1
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0.0) sign(Dim - 1, Dim - 1) = -1.0;

  SimilarityEstimate<Dim> estimate;
  estimate.rotation = svd.matrixU() * sign * svd.matrixV().transpose();  // (40)
  estimate.scale =
      with_scale ? (singular_values.asDiagonal() * sign).trace() / variance_x : 1.0;  // (42)
  estimate.translation = mean_y - estimate.scale * estimate.rotation * mean_x;       // (41)
  return estimate;
}

}  // namespace

AlignmentMode parse_alignment_mode(std::string_view name) {
  if (name == "none") return AlignmentMode::kNone;
  if (name == "se3") return AlignmentMode::kSE3;
  if (name == "sim3") return AlignmentMode::kSim3;
  if (name == "se2") return AlignmentMode::kSE2;
  throw std::invalid_argument(
      fmt::format("unknown alignment '{}' (expected none, se3, sim3 or se2)", name));
}

std::string_view to_string(AlignmentMode mode) {
  switch (mode) {
    case AlignmentMode::kNone:
      return "none";
    case AlignmentMode::kSE3:
      return "se3";
    case AlignmentMode::kSim3:
      return "sim3";
    case AlignmentMode::kSE2:
      return "se2";
  }
  return "unknown";
}

Eigen::Vector3d Alignment::apply(const Eigen::Vector3d& point) const {
  return scale * (rotation * point) + translation;
}

Eigen::Isometry3d Alignment::apply(const Eigen::Isometry3d& pose) const {
  Eigen::Isometry3d moved = Eigen::Isometry3d::Identity();
  moved.linear() = rotation * pose.linear();
  moved.translation() = apply(Eigen::Vector3d(pose.translation()));
  return moved;
}

double Alignment2d::angle() const { return std::atan2(rotation(1, 0), rotation(0, 0)); }

Eigen::Vector2d Alignment2d::apply(const Eigen::Vector2d& point) const {
  return scale * (rotation * point) + translation;
}

Alignment umeyama_alignment(const Eigen::Matrix3Xd& source, const Eigen::Matrix3Xd& target,
                            bool with_scale) {
  const SimilarityEstimate<3> estimate = umeyama<3>(source, target, with_scale);
  return Alignment{estimate.rotation, estimate.translation, estimate.scale};
}

Alignment2d umeyama_alignment_2d(const Eigen::Matrix2Xd& source, const Eigen::Matrix2Xd& target,
                                 bool with_scale) {
  const SimilarityEstimate<2> estimate = umeyama<2>(source, target, with_scale);
  return Alignment2d{estimate.rotation, estimate.translation, estimate.scale};
}

Alignment se2_alignment(const Eigen::Matrix3Xd& source, const Eigen::Matrix3Xd& target) {
  const Alignment2d planar =
      umeyama_alignment_2d(source.topRows<2>(), target.topRows<2>(), /*with_scale=*/false);
  Alignment alignment;
  alignment.rotation.topLeftCorner<2, 2>() = planar.rotation;
  alignment.translation.head<2>() = planar.translation;
  return alignment;
}

Alignment align_points(const Eigen::Matrix3Xd& source, const Eigen::Matrix3Xd& target,
                       AlignmentMode mode) {
  switch (mode) {
    case AlignmentMode::kNone:
      return Alignment{};
    case AlignmentMode::kSE3:
      return umeyama_alignment(source, target, /*with_scale=*/false);
    case AlignmentMode::kSim3:
      return umeyama_alignment(source, target, /*with_scale=*/true);
    case AlignmentMode::kSE2:
      return se2_alignment(source, target);
  }
  throw std::invalid_argument("align_points: unknown alignment mode");
}

}  // namespace ekfslam
