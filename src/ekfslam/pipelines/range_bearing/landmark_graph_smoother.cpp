#include "ekfslam/pipelines/range_bearing/landmark_graph_smoother.hpp"

#include <fmt/format.h>

#include <Eigen/Cholesky>
#include <Eigen/SparseCholesky>
#include <cmath>
#include <stdexcept>

#include "ekfslam/core/angles.hpp"

namespace ekfslam::pipelines {

Eigen::Vector3d relative_pose_2d(const Eigen::Vector3d& a, const Eigen::Vector3d& b, Eigen::Matrix3d* J_a,
                                 Eigen::Matrix3d* J_b) {
  const double c = std::cos(a.z()), s = std::sin(a.z());
  const Eigen::Vector2d d = b.head<2>() - a.head<2>();
  Eigen::Matrix2d Rt;
  Rt << c, s, -s, c;
  if (J_a != nullptr) {
    J_a->setZero();
    J_a->topLeftCorner<2, 2>() = -Rt;
    (*J_a)(0, 2) = -s * d.x() + c * d.y();
    (*J_a)(1, 2) = -c * d.x() - s * d.y();
    (*J_a)(2, 2) = -1.0;
  }
  if (J_b != nullptr) {
    J_b->setZero();
    J_b->topLeftCorner<2, 2>() = Rt;
    (*J_b)(2, 2) = 1.0;
  }
  Eigen::Vector3d out;
  out.head<2>() = Rt * d;
  out.z() = wrap_angle(b.z() - a.z());
  return out;
}

namespace {

// A factor's residual whitened by its covariance: r = L^-1 e with C = L L^T.
template <int N>
Eigen::Matrix<double, N, N> whitening(const Eigen::Matrix<double, N, N>& covariance, const char* what, std::size_t k) {
  Eigen::LLT<Eigen::Matrix<double, N, N>> llt(covariance);
  if (llt.info() != Eigen::Success || !covariance.allFinite()) {
    throw std::invalid_argument(fmt::format("smooth_landmark_graph: {} {}: covariance not positive definite", what, k));
  }
  return llt.matrixL().solve(Eigen::Matrix<double, N, N>::Identity());
}

double huber_cost(double squared, double k) {
  if (k <= 0.0 || squared <= k * k) return squared;
  return 2.0 * k * std::sqrt(squared) - k * k;
}

double huber_weight(double squared, double k) {
  if (k <= 0.0 || squared <= k * k) return 1.0;
  return k / std::sqrt(squared);
}

// A cost and its odometry and reading terms (the rest: the priors and the offsets').
struct CostTerms {
  double total = 0.0, odometry = 0.0, readings = 0.0;
};

struct Problem {
  const LandmarkGraph& graph;
  const LandmarkGraphOptions& options;
  std::vector<Eigen::Matrix3d> odometry_whitening;
  std::vector<Eigen::Matrix2d> reading_whitening;
  Eigen::Matrix3d prior_whitening;
  std::vector<Eigen::Matrix3d> pose_prior_whitening;
  std::vector<Eigen::Matrix2d> landmark_prior_whitening;
  std::vector<Eigen::Matrix2d> offset_whitening;
  Eigen::Index pose_count = 0, landmark_count = 0, offset_count = 0;

  Eigen::Index size() const { return 3 * pose_count + 2 * landmark_count + 2 * offset_count; }
  Eigen::Index landmark_offset(int l) const { return 3 * pose_count + 2 * static_cast<Eigen::Index>(l); }
  Eigen::Index error_offset(int o) const {
    return 3 * pose_count + 2 * landmark_count + 2 * static_cast<Eigen::Index>(o);
  }

  // e = h + offset - z (the Jacobians are those of h; the offset's is the identity).
  Eigen::Vector2d reading_residual(const std::vector<Eigen::Vector3d>& poses, const std::vector<Eigen::Vector2d>& map,
                                   const std::vector<Eigen::Vector2d>& offsets, std::size_t k,
                                   Eigen::Matrix<double, 2, 3>* J_pose, Eigen::Matrix2d* J_landmark) const {
    const GraphRangeBearingFactor& f = graph.readings[k];
    Eigen::Vector2d h = graph.sensor.observe(poses[static_cast<std::size_t>(f.pose)],
                                             map[static_cast<std::size_t>(f.landmark)], J_pose, J_landmark);
    if (f.offset >= 0) h += offsets[static_cast<std::size_t>(f.offset)];
    return -models::RangeBearingSensor::residual(f.z, h);
  }

  Eigen::Vector3d odometry_residual(const std::vector<Eigen::Vector3d>& poses, std::size_t k, Eigen::Matrix3d* J_a,
                                    Eigen::Matrix3d* J_b) const {
    const GraphOdometryFactor& f = graph.odometry[k];
    Eigen::Vector3d e = relative_pose_2d(poses[static_cast<std::size_t>(f.from)], poses[static_cast<std::size_t>(f.to)],
                                         J_a, J_b) -
                        f.delta;
    e.z() = wrap_angle(e.z());
    return e;
  }

  Eigen::Vector3d prior_residual(const std::vector<Eigen::Vector3d>& poses) const {
    Eigen::Vector3d e = poses.front() - graph.prior_pose;
    e.z() = wrap_angle(e.z());
    return e;
  }

  Eigen::Vector3d pose_prior_residual(const std::vector<Eigen::Vector3d>& poses, std::size_t k) const {
    Eigen::Vector3d e = poses[static_cast<std::size_t>(graph.pose_priors[k].pose)] - graph.pose_priors[k].mean;
    e.z() = wrap_angle(e.z());
    return e;
  }

  Eigen::Vector2d landmark_prior_residual(const std::vector<Eigen::Vector2d>& map, std::size_t k) const {
    return map[static_cast<std::size_t>(graph.landmark_priors[k].landmark)] - graph.landmark_priors[k].mean;
  }

  CostTerms cost(const std::vector<Eigen::Vector3d>& poses, const std::vector<Eigen::Vector2d>& map,
              const std::vector<Eigen::Vector2d>& offsets) const {
    double total = (prior_whitening * prior_residual(poses)).squaredNorm();
    for (std::size_t k = 0; k < graph.pose_priors.size(); ++k) {
      total += (pose_prior_whitening[k] * pose_prior_residual(poses, k)).squaredNorm();
    }
    for (std::size_t k = 0; k < graph.landmark_priors.size(); ++k) {
      total += (landmark_prior_whitening[k] * landmark_prior_residual(map, k)).squaredNorm();
    }
    const double odometry = odometry_cost(poses), readings = reading_cost(poses, map, offsets);
    total += odometry + readings;
    for (std::size_t o = 0; o < offsets.size(); ++o) total += (offset_whitening[o] * offsets[o]).squaredNorm();
    return {total, odometry, readings};
  }

  double odometry_cost(const std::vector<Eigen::Vector3d>& poses) const {
    double total = 0.0;
    for (std::size_t k = 0; k < graph.odometry.size(); ++k) {
      const double s = (odometry_whitening[k] * odometry_residual(poses, k, nullptr, nullptr)).squaredNorm();
      total += huber_cost(s, options.odometry_huber_threshold);
    }
    return total;
  }

  double reading_cost(const std::vector<Eigen::Vector3d>& poses, const std::vector<Eigen::Vector2d>& map,
                      const std::vector<Eigen::Vector2d>& offsets) const {
    double total = 0.0;
    for (std::size_t k = 0; k < graph.readings.size(); ++k) {
      const double s = (reading_whitening[k] * reading_residual(poses, map, offsets, k, nullptr, nullptr)).squaredNorm();
      total += huber_cost(s, options.huber_threshold);
    }
    return total;
  }

  // Gauss-Newton normal equations H dx = -g at the current estimate (IRLS weights).
  void normal_equations(const std::vector<Eigen::Vector3d>& poses, const std::vector<Eigen::Vector2d>& map,
                        const std::vector<Eigen::Vector2d>& offsets, Eigen::SparseMatrix<double>& H,
                        Eigen::VectorXd& g) const {
    std::vector<Eigen::Triplet<double>> triplets;
    triplets.reserve(9 * (1 + 4 * graph.odometry.size()) + 25 * graph.readings.size());
    g = Eigen::VectorXd::Zero(size());
    const auto add_block = [&](Eigen::Index row, Eigen::Index col, const Eigen::MatrixXd& block) {
      for (Eigen::Index i = 0; i < block.rows(); ++i) {
        for (Eigen::Index j = 0; j < block.cols(); ++j) triplets.emplace_back(row + i, col + j, block(i, j));
      }
    };
    {
      const Eigen::Vector3d r = prior_whitening * prior_residual(poses);
      add_block(0, 0, prior_whitening.transpose() * prior_whitening);
      g.head<3>() += prior_whitening.transpose() * r;
    }
    for (std::size_t k = 0; k < graph.pose_priors.size(); ++k) {
      const Eigen::Matrix3d& W = pose_prior_whitening[k];
      const Eigen::Index p = 3 * graph.pose_priors[k].pose;
      add_block(p, p, W.transpose() * W);
      g.segment<3>(p) += W.transpose() * (W * pose_prior_residual(poses, k));
    }
    for (std::size_t k = 0; k < graph.landmark_priors.size(); ++k) {
      const Eigen::Matrix2d& W = landmark_prior_whitening[k];
      const Eigen::Index l = landmark_offset(graph.landmark_priors[k].landmark);
      add_block(l, l, W.transpose() * W);
      g.segment<2>(l) += W.transpose() * (W * landmark_prior_residual(map, k));
    }
    for (std::size_t k = 0; k < graph.odometry.size(); ++k) {
      Eigen::Matrix3d J_a, J_b;
      const Eigen::Vector3d r = odometry_whitening[k] * odometry_residual(poses, k, &J_a, &J_b);
      const double w = huber_weight(r.squaredNorm(), options.odometry_huber_threshold);
      const Eigen::Matrix3d A = odometry_whitening[k] * J_a, B = odometry_whitening[k] * J_b;
      const Eigen::Index a = 3 * graph.odometry[k].from, b = 3 * graph.odometry[k].to;
      add_block(a, a, w * A.transpose() * A);
      add_block(a, b, w * A.transpose() * B);
      add_block(b, a, w * B.transpose() * A);
      add_block(b, b, w * B.transpose() * B);
      g.segment<3>(a) += w * A.transpose() * r;
      g.segment<3>(b) += w * B.transpose() * r;
    }
    for (std::size_t k = 0; k < graph.readings.size(); ++k) {
      Eigen::Matrix<double, 2, 3> J_pose;
      Eigen::Matrix2d J_landmark;
      const Eigen::Vector2d r = reading_whitening[k] * reading_residual(poses, map, offsets, k, &J_pose, &J_landmark);
      const double w = huber_weight(r.squaredNorm(), options.huber_threshold);
      const Eigen::Matrix<double, 2, 3> P = reading_whitening[k] * J_pose;
      const Eigen::Matrix2d L = reading_whitening[k] * J_landmark;
      const Eigen::Index p = 3 * graph.readings[k].pose, l = landmark_offset(graph.readings[k].landmark);
      add_block(p, p, w * P.transpose() * P);
      add_block(p, l, w * P.transpose() * L);
      add_block(l, p, w * L.transpose() * P);
      add_block(l, l, w * L.transpose() * L);
      g.segment<3>(p) += w * P.transpose() * r;
      g.segment<2>(l) += w * L.transpose() * r;
      if (graph.readings[k].offset >= 0) {
        const Eigen::Matrix2d& O = reading_whitening[k];  // d r / d offset
        const Eigen::Index o = error_offset(graph.readings[k].offset);
        add_block(o, o, w * O.transpose() * O);
        add_block(o, p, w * O.transpose() * P);
        add_block(p, o, w * P.transpose() * O);
        add_block(o, l, w * O.transpose() * L);
        add_block(l, o, w * L.transpose() * O);
        g.segment<2>(o) += w * O.transpose() * r;
      }
    }
    for (std::size_t o = 0; o < offsets.size(); ++o) {
      const Eigen::Matrix2d& W = offset_whitening[o];
      const Eigen::Index i = error_offset(static_cast<int>(o));
      add_block(i, i, W.transpose() * W);
      g.segment<2>(i) += W.transpose() * (W * offsets[o]);
    }
    H.resize(size(), size());
    H.setFromTriplets(triplets.begin(), triplets.end());
  }
};

void validate(const LandmarkGraph& graph) {
  if (graph.poses.empty()) throw std::invalid_argument("smooth_landmark_graph: the graph has no pose");
  const auto pose_ok = [&](int i) { return i >= 0 && static_cast<std::size_t>(i) < graph.poses.size(); };
  for (std::size_t k = 0; k < graph.odometry.size(); ++k) {
    const GraphOdometryFactor& f = graph.odometry[k];
    if (!pose_ok(f.from) || !pose_ok(f.to) || f.from == f.to || !f.delta.allFinite()) {
      throw std::invalid_argument(fmt::format("smooth_landmark_graph: odometry factor {} ({} -> {}) is invalid", k,
                                              f.from, f.to));
    }
  }
  for (std::size_t k = 0; k < graph.readings.size(); ++k) {
    const GraphRangeBearingFactor& f = graph.readings[k];
    if (!pose_ok(f.pose) || f.landmark < 0 || static_cast<std::size_t>(f.landmark) >= graph.landmarks.size() ||
        !f.z.allFinite() || f.offset < -1 || (f.offset >= 0 && static_cast<std::size_t>(f.offset) >= graph.offsets.size())) {
      throw std::invalid_argument(fmt::format("smooth_landmark_graph: reading {} (pose {}, landmark {}) is invalid", k,
                                              f.pose, f.landmark));
    }
  }
  for (const auto& prior : graph.pose_priors) {
    if (!pose_ok(prior.pose) || !prior.mean.allFinite()) {
      throw std::invalid_argument(fmt::format("smooth_landmark_graph: a prior on pose {} is invalid", prior.pose));
    }
  }
  for (const auto& prior : graph.landmark_priors) {
    if (prior.landmark < 0 || static_cast<std::size_t>(prior.landmark) >= graph.landmarks.size() ||
        !prior.mean.allFinite()) {
      throw std::invalid_argument(fmt::format("smooth_landmark_graph: a prior on landmark {} is invalid", prior.landmark));
    }
  }
  for (const auto& p : graph.poses) {
    if (!p.allFinite()) throw std::invalid_argument("smooth_landmark_graph: a pose is not finite");
  }
  for (const auto& l : graph.landmarks) {
    if (!l.allFinite()) throw std::invalid_argument("smooth_landmark_graph: a landmark is not finite");
  }
}

}  // namespace

LandmarkGraphSolution smooth_landmark_graph(const LandmarkGraph& graph, const LandmarkGraphOptions& options) {
  validate(graph);
  Problem problem{graph, options, {}, {}, whitening<3>(graph.prior_covariance, "prior", 0), {}, {}, {},
                  static_cast<Eigen::Index>(graph.poses.size()), static_cast<Eigen::Index>(graph.landmarks.size()),
                  static_cast<Eigen::Index>(graph.offsets.size())};
  for (std::size_t o = 0; o < graph.offsets.size(); ++o) {
    problem.offset_whitening.push_back(whitening<2>(graph.offsets[o], "offset", o));
  }
  for (std::size_t k = 0; k < graph.odometry.size(); ++k) {
    problem.odometry_whitening.push_back(whitening<3>(graph.odometry[k].covariance, "odometry factor", k));
  }
  for (std::size_t k = 0; k < graph.readings.size(); ++k) {
    problem.reading_whitening.push_back(whitening<2>(graph.readings[k].covariance, "reading", k));
  }
  for (std::size_t k = 0; k < graph.pose_priors.size(); ++k) {
    problem.pose_prior_whitening.push_back(whitening<3>(graph.pose_priors[k].covariance, "pose prior", k));
  }
  for (std::size_t k = 0; k < graph.landmark_priors.size(); ++k) {
    problem.landmark_prior_whitening.push_back(whitening<2>(graph.landmark_priors[k].covariance, "landmark prior", k));
  }

  LandmarkGraphSolution out;
  out.poses = graph.poses;
  out.landmarks = graph.landmarks;
  out.offsets.assign(graph.offsets.size(), Eigen::Vector2d::Zero());
  const auto finish = [&](const CostTerms& terms) {
    out.final_cost = terms.total;
    out.odometry_cost = terms.odometry;
    out.reading_cost = terms.readings;
    return out;
  };
  CostTerms terms = problem.cost(out.poses, out.landmarks, out.offsets);
  double cost = terms.total;
  out.initial_cost = cost;
  double lambda = 1e-4;
  Eigen::SparseMatrix<double> H;
  Eigen::VectorXd g;
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver;
  bool pattern_known = false;
  for (int iteration = 0; iteration < options.max_iterations; ++iteration) {
    problem.normal_equations(out.poses, out.landmarks, out.offsets, H, g);
    // A landmark or pose nothing constrains has a zero diagonal: the small absolute
    // damping keeps the system solvable (and leaves that variable where it is).
    const Eigen::VectorXd diagonal = H.diagonal();
    bool accepted = false;
    for (int attempt = 0; attempt < 10 && !accepted; ++attempt) {
      Eigen::SparseMatrix<double> damped = H;
      for (Eigen::Index i = 0; i < damped.rows(); ++i) damped.coeffRef(i, i) += lambda * diagonal(i) + 1e-9;
      if (!pattern_known) {
        solver.analyzePattern(damped);
        pattern_known = true;
      }
      solver.factorize(damped);
      if (solver.info() != Eigen::Success) {
        lambda *= 10.0;
        continue;
      }
      const Eigen::VectorXd dx = solver.solve(-g);
      std::vector<Eigen::Vector3d> poses = out.poses;
      std::vector<Eigen::Vector2d> map = out.landmarks;
      for (std::size_t i = 0; i < poses.size(); ++i) {
        poses[i] += dx.segment<3>(3 * static_cast<Eigen::Index>(i));
        poses[i].z() = wrap_angle(poses[i].z());
      }
      for (std::size_t l = 0; l < map.size(); ++l) map[l] += dx.segment<2>(problem.landmark_offset(static_cast<int>(l)));
      std::vector<Eigen::Vector2d> offsets = out.offsets;
      for (std::size_t o = 0; o < offsets.size(); ++o) offsets[o] += dx.segment<2>(problem.error_offset(static_cast<int>(o)));
      const CostTerms next_terms = problem.cost(poses, map, offsets);
      const double next = next_terms.total;
      if (std::isfinite(next) && next <= cost) {
        accepted = true;
        out.poses = std::move(poses);
        out.landmarks = std::move(map);
        out.offsets = std::move(offsets);
        const double decrease = cost - next;
        cost = next;
        terms = next_terms;
        lambda = std::max(lambda / 3.0, 1e-9);
        out.iterations = iteration + 1;
        if (decrease <= options.relative_tolerance * std::max(cost, 1.0)) {
          return finish(terms);
        }
      } else {
        lambda *= 5.0;
      }
    }
    if (!accepted) break;
  }
  return finish(terms);
}

}  // namespace ekfslam::pipelines
