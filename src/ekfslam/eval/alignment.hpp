#pragma once
// Least-squares alignment of two registered point sets (Umeyama 1991, "Least-squares
// estimation of transformation parameters between two point patterns", IEEE PAMI
// 13(4)): the rotation R, translation t and (optionally) scale s minimising
//   sum_i || target_i - (s R source_i + t) ||^2.
// Same equations and sign rule as evo's geometry.umeyama_alignment, so trajectories
// aligned here match evo's aligned trajectories.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string_view>

namespace ekfslam {

enum class AlignmentMode {
  kNone,  ///< identity
  kSE3,   ///< rotation + translation
  kSim3,  ///< rotation + translation + scale
  kSE2,   ///< rotation about z + translation in x-y (planar robots); z untouched
};

/// "none", "se3", "sim3" or "se2"; throws std::invalid_argument otherwise.
AlignmentMode parse_alignment_mode(std::string_view name);
std::string_view to_string(AlignmentMode mode);

/// The similarity x -> s R x + t.
struct Alignment {
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  double scale = 1.0;

  Eigen::Vector3d apply(const Eigen::Vector3d& point) const;
  /// A pose moved by the alignment: position s R p + t, orientation R R_p (as evo's
  /// align, which scales the positions and then left-multiplies [R | t]).
  Eigen::Isometry3d apply(const Eigen::Isometry3d& pose) const;
};

/// The planar similarity x -> s R x + t.
struct Alignment2d {
  Eigen::Matrix2d rotation = Eigen::Matrix2d::Identity();
  Eigen::Vector2d translation = Eigen::Vector2d::Zero();
  double scale = 1.0;

  double angle() const;  ///< rotation angle in (-pi, pi]
  Eigen::Vector2d apply(const Eigen::Vector2d& point) const;
};

/// Umeyama on 3D points (one per column; column i of source pairs with column i of
/// target). Throws std::invalid_argument if the sets differ in size, are empty, or are
/// degenerate (covariance rank below 2: all points on one line or at one spot).
Alignment umeyama_alignment(const Eigen::Matrix3Xd& source, const Eigen::Matrix3Xd& target,
                            bool with_scale);

/// Umeyama in the plane. Degenerate (throws) when all points coincide.
Alignment2d umeyama_alignment_2d(const Eigen::Matrix2Xd& source, const Eigen::Matrix2Xd& target,
                                 bool with_scale);

/// SE(2) alignment of 3D points: Umeyama (no scale) on the x-y coordinates, lifted to a
/// rotation about z and a translation with zero z component.
Alignment se2_alignment(const Eigen::Matrix3Xd& source, const Eigen::Matrix3Xd& target);

/// Dispatches on mode (kNone gives the identity).
Alignment align_points(const Eigen::Matrix3Xd& source, const Eigen::Matrix3Xd& target,
                       AlignmentMode mode);

}  // namespace ekfslam
