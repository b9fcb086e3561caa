#include "ekfslam/core/compressed_ekf_slam.hpp"

#include <fmt/format.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <numeric>
#include <stdexcept>
#include <unordered_set>
#include <utility>

#include "ekfslam/core/chi_square.hpp"

namespace ekfslam {

using Eigen::Index;
using Eigen::MatrixXd;
using Eigen::VectorXd;

namespace {

void erase_rows(MatrixXd& M, Index r, Index d) {
  const Index tail = M.rows() - r - d;
  if (tail > 0) M.middleRows(r, tail) = M.bottomRows(tail).eval();
  M.conservativeResize(M.rows() - d, Eigen::NoChange);
}

void erase_cols(MatrixXd& M, Index c, Index d) {
  const Index tail = M.cols() - c - d;
  if (tail > 0) M.middleCols(c, tail) = M.rightCols(tail).eval();
  M.conservativeResize(Eigen::NoChange, M.cols() - d);
}

}  // namespace

CompressedEkfSlam::CompressedEkfSlam(Index platform_dim, CompressedEkfOptions options)
    : options_(std::move(options)),
      platform_dim_(platform_dim),
      size_(platform_dim),
      na_(platform_dim),
      nz_(platform_dim) {
  if (platform_dim <= 0) {
    throw std::invalid_argument("CompressedEkfSlam: platform_dim must be positive");
  }
  const Index capacity = std::max<Index>(platform_dim + 64, 2 * platform_dim);
  mean_storage_ = VectorXd::Zero(capacity);
  cov_storage_ = MatrixXd::Zero(capacity, capacity);
  Ct_storage_ = MatrixXd::Zero(capacity, platform_dim + 32);
  row_of_state_.resize(static_cast<std::size_t>(platform_dim));
  std::iota(row_of_state_.begin(), row_of_state_.end(), Index{0});
  P_AA_ = MatrixXd::Zero(platform_dim, platform_dim);
  phi_ = MatrixXd::Identity(platform_dim, platform_dim);
  psi_ = MatrixXd::Zero(platform_dim, platform_dim);
  theta_ = VectorXd::Zero(platform_dim);
}

// ---------------------------------------------------------------------------
// Storage and bookkeeping.

void CompressedEkfSlam::reserve(Index capacity) {
  if (capacity <= mean_storage_.size()) return;
  VectorXd mean = VectorXd::Zero(capacity);
  MatrixXd cov = MatrixXd::Zero(capacity, capacity);
  MatrixXd ct = MatrixXd::Zero(capacity, Ct_storage_.cols());
  mean.head(size_) = mean_storage_.head(size_);
  cov.topLeftCorner(size_, size_) = cov_storage_.topLeftCorner(size_, size_);
  ct.topLeftCorner(size_, nz_) = Ct_storage_.topLeftCorner(size_, nz_);
  mean_storage_.swap(mean);
  cov_storage_.swap(cov);
  Ct_storage_.swap(ct);
}

void CompressedEkfSlam::reserve_compressed(Index capacity) {
  if (capacity <= Ct_storage_.cols()) return;
  MatrixXd ct =
      MatrixXd::Zero(Ct_storage_.rows(), std::max<Index>(capacity, 2 * Ct_storage_.cols()));
  ct.topLeftCorner(size_, nz_) = Ct_storage_.topLeftCorner(size_, nz_);
  Ct_storage_.swap(ct);
}

std::vector<CompressedEkfSlam::ActiveEntry> CompressedEkfSlam::live_entries() const {
  std::vector<ActiveEntry> entries;
  entries.reserve(static_cast<std::size_t>(na_));
  for (Index i = 0; i < platform_dim_; ++i) entries.push_back({i, i});
  for (const Member& member : members_) {
    const Index offset = slots_[index_of_id_.at(member.id)].offset;
    for (Index r = 0; r < member.dim; ++r) entries.push_back({offset + r, member.row + r});
  }
  return entries;
}

const LandmarkSlot& CompressedEkfSlam::slot_at(Index state_index) const {
  // Slots are sorted by offset; the last one starting at or before the index holds it.
  const auto it = std::upper_bound(
      slots_.begin(), slots_.end(), state_index,
      [](Index value, const LandmarkSlot& s) { return value < s.offset; });
  return *(it - 1);
}

std::size_t CompressedEkfSlam::compressed_limit() const {
  if (options_.max_compressed_dim > 0) return options_.max_compressed_dim;
  return 2 * (static_cast<std::size_t>(platform_dim_) + 2 * options_.max_active_landmarks);
}

std::vector<LandmarkId> CompressedEkfSlam::active_landmarks() const {
  std::vector<LandmarkId> ids;
  ids.reserve(members_.size());
  for (const Member& member : members_) ids.push_back(member.id);
  return ids;
}

void CompressedEkfSlam::sync_mean() const {
  if (!theta_pending_) return;
  // x_B += C^T theta; the rows of A in Ct are zero, so x_A is untouched.
  mean_storage_.head(size_).noalias() += Ct() * theta_;
  theta_.setZero();
  theta_pending_ = false;
}

void CompressedEkfSlam::touch(LandmarkId id) {
  const auto it = recent_pos_.find(id);
  if (it != recent_pos_.end()) {
    recent_.splice(recent_.begin(), recent_, it->second);
    return;
  }
  recent_.push_front(id);
  recent_pos_.emplace(id, recent_.begin());
}

// ---------------------------------------------------------------------------
// Active set: joins, the global step, rebuilds.

void CompressedEkfSlam::join(LandmarkId id) {
  const LandmarkSlot slot = landmark(id);
  const Index o = slot.offset, d = slot.dim, n = size_, a0 = na_, z0 = nz_;
  // c = C_{:,l}^T (d x nz): the prior covariance of x_l with z.
  const MatrixXd c = Ct().middleRows(o, d);
  if (theta_pending_) mean_storage_.segment(o, d).noalias() += c * theta_;  // x_l exact
  const MatrixXd c_psi = c * psi_;
  const MatrixXd P_Al = phi_ * c.transpose();  // true P_{A,l}
  MatrixXd P_ll_stored(d, d);
  for (Index j = 0; j < d; ++j) {
    for (Index i = 0; i < d; ++i) P_ll_stored(i, j) = stored(o + i, o + j);
  }
  MatrixXd P_ll = P_ll_stored - c_psi * c.transpose();
  // New coordinates z_l = N^-1 (x_l - c z), with N N^T = P_ll(stored) - c c^T: whitened
  // and independent of z a priori. Any invertible N is exact; the fallbacks only
  // lose the boundedness.
  MatrixXd Sigma = P_ll_stored - c * c.transpose();
  Sigma = (0.5 * (Sigma + Sigma.transpose())).eval();
  MatrixXd N = MatrixXd::Identity(d, d);
  if (const Eigen::LLT<MatrixXd> llt(Sigma); llt.info() == Eigen::Success) {
    N = llt.matrixL();
  } else if (const Eigen::LLT<MatrixXd> llt_l(P_ll_stored); llt_l.info() == Eigen::Success) {
    N = llt_l.matrixL();
  }
  // Their prior covariance with the rest of B: (P_{B',l}(stored) - Ct_{B'} c^T) N^-T.
  MatrixXd column = MatrixXd::Zero(n, d);
  column.topRows(o) = cov_storage_.block(o, 0, d, o).transpose();
  column.bottomRows(n - o - d) = cov_storage_.block(o + d, o, n - o - d, d);
  column.noalias() -= Ct() * c.transpose();
  column.middleRows(o, d).setZero();
  for (const ActiveEntry& e : live_entries()) column.row(e.state).setZero();
  N.transpose().triangularView<Eigen::Upper>().solveInPlace<Eigen::OnTheRight>(column);
  Ct().middleRows(o, d).setZero();

  reserve_compressed(z0 + d);
  P_AA_.conservativeResize(a0 + d, a0 + d);
  P_AA_.block(0, a0, a0, d) = P_Al;
  P_AA_.block(a0, 0, d, a0) = P_Al.transpose();
  P_AA_.block(a0, a0, d, d) = 0.5 * (P_ll + P_ll.transpose());
  phi_.conservativeResize(a0 + d, z0 + d);
  phi_.block(0, z0, a0, d).setZero();
  phi_.block(a0, 0, d, z0) = c - c_psi;  // true Cov(x_l, z) = c (I - psi)
  phi_.block(a0, z0, d, d) = N;
  psi_.conservativeResize(z0 + d, z0 + d);
  psi_.bottomRows(d).setZero();
  psi_.rightCols(d).setZero();
  theta_.conservativeResize(z0 + d);
  theta_.tail(d).setZero();
  Ct_storage_.block(0, z0, n, d) = column;
  na_ = a0 + d;
  nz_ = z0 + d;
  for (Index r = 0; r < d; ++r) row_of_state_[static_cast<std::size_t>(o + r)] = a0 + r;
  member_of_id_.emplace(id, members_.size());
  members_.push_back({id, a0, d});
}

void CompressedEkfSlam::global_step() {
  sync_mean();
  const Index n = size_, p = platform_dim_;
  {
    auto P = cov_storage_.topLeftCorner(n, n);
    const auto C = Ct();  // n x nz, zero rows at A
    // P_BB -= C^T psi C on the lower triangle: one rank-nz triangular product.
    const MatrixXd E = C * psi_;
    P.triangularView<Eigen::Lower>() -= C * E.transpose();
    // P_BA = (phi C)^T: column r holds the true covariance of A row r with B.
    const MatrixXd T = C * phi_.transpose();
    const std::vector<ActiveEntry> entries = live_entries();
    for (const ActiveEntry& e : entries) {
      const Index a = e.state;
      cov_storage_.block(a, 0, 1, a) = T.col(e.row).head(a).transpose();
      cov_storage_.col(a).segment(a, n - a) = T.col(e.row).segment(a, n - a);
    }
    for (const ActiveEntry& e1 : entries) {
      for (const ActiveEntry& e2 : entries) {
        if (e1.state >= e2.state) cov_storage_(e1.state, e2.state) = P_AA_(e1.row, e2.row);
      }
    }
  }
  // Restart: A = the platform alone, z = its whitened state (phi = M, C = M^-1 P_pB,
  // M M^T = P_pp), psi = 0, theta = 0; unwhitened (phi = I) if P_pp is singular.
  members_.clear();
  member_of_id_.clear();
  na_ = p;
  nz_ = p;
  std::fill(row_of_state_.begin() + p, row_of_state_.end(), Index{-1});
  P_AA_ = cov_storage_.topLeftCorner(p, p).selfadjointView<Eigen::Lower>();
  psi_ = MatrixXd::Zero(p, p);
  theta_ = VectorXd::Zero(p);
  theta_pending_ = false;
  Ct_storage_.topLeftCorner(p, p).setZero();
  auto C_p = Ct_storage_.block(p, 0, n - p, p);
  C_p = cov_storage_.block(p, 0, n - p, p);
  const Eigen::LLT<MatrixXd> llt(P_AA_);
  if (llt.info() == Eigen::Success) {
    phi_ = llt.matrixL();
    llt.matrixU().solveInPlace<Eigen::OnTheRight>(C_p);
  } else {
    phi_ = MatrixXd::Identity(p, p);
  }
  ++stats_.flushes;
}

void CompressedEkfSlam::rebuild(const std::vector<LandmarkId>& must_join) {
  std::unordered_set<LandmarkId> chosen;
  auto add = [&](LandmarkId id) {
    if (has_landmark(id) && chosen.insert(id).second) join(id);
  };
  for (const LandmarkId id : must_join) add(id);
  if (options_.policy == ActiveSetPolicy::kManual) return;
  if (options_.select_active) {
    for (const LandmarkId id : options_.select_active(*this)) add(id);
    return;
  }
  const std::size_t room = options_.max_active_landmarks > chosen.size()
                               ? options_.max_active_landmarks - chosen.size()
                               : 0;
  const std::size_t keep = std::min(options_.keep_recent_landmarks, room);
  std::size_t kept = 0;
  for (const LandmarkId id : recent_) {
    if (kept >= keep) break;
    if (chosen.contains(id)) continue;
    add(id);
    ++kept;
  }
}

bool CompressedEkfSlam::make_room(std::size_t extra_landmarks, Index extra_coordinates,
                                  const std::vector<LandmarkId>& must_join) {
  if (options_.policy != ActiveSetPolicy::kAutomatic) return false;
  if (members_.size() + extra_landmarks <= options_.max_active_landmarks &&
      static_cast<std::size_t>(nz_ + extra_coordinates) <= compressed_limit()) {
    return false;
  }
  global_step();
  rebuild(must_join);
  return true;
}

void CompressedEkfSlam::flush() {
  const std::vector<LandmarkId> previous = active_landmarks();
  global_step();
  rebuild(options_.policy == ActiveSetPolicy::kAutomatic ? std::vector<LandmarkId>{} : previous);
}

void CompressedEkfSlam::set_active_landmarks(const std::vector<LandmarkId>& ids) {
  for (const LandmarkId id : ids) landmark(id);  // throws before anything changes
  global_step();
  for (const LandmarkId id : ids) {
    if (!is_active(id)) join(id);
  }
}

void CompressedEkfSlam::activate(LandmarkId id) {
  landmark(id);
  if (is_active(id)) return;
  join(id);
  ++stats_.joins;
}

// ---------------------------------------------------------------------------
// Reads.

const LandmarkSlot& CompressedEkfSlam::landmark(LandmarkId id) const {
  const auto it = index_of_id_.find(id);
  if (it == index_of_id_.end()) {
    throw std::out_of_range(fmt::format("CompressedEkfSlam: no landmark with id {}", id));
  }
  return slots_[it->second];
}

Eigen::VectorBlock<const VectorXd> CompressedEkfSlam::mean() const {
  sync_mean();
  return std::as_const(mean_storage_).head(size_);
}

VectorXd CompressedEkfSlam::landmark_mean(LandmarkId id) const {
  const auto& slot = landmark(id);
  VectorXd mean = mean_storage_.segment(slot.offset, slot.dim);
  if (theta_pending_) mean.noalias() += Ct().middleRows(slot.offset, slot.dim) * theta_;
  return mean;
}

MatrixXd CompressedEkfSlam::landmark_covariance(LandmarkId id) const {
  const auto& slot = landmark(id);
  return covariance_block(slot.offset, slot.offset, slot.dim, slot.dim);
}

MatrixXd CompressedEkfSlam::covariance_block(Index r, Index c, Index rows, Index cols) const {
  if (r < 0 || c < 0 || rows < 0 || cols < 0 || r + rows > size_ || c + cols > size_) {
    throw std::out_of_range(fmt::format(
        "CompressedEkfSlam::covariance_block: {}x{} block at ({}, {}) outside the {}-dim state",
        rows, cols, r, c, size_));
  }
  // Split rows and columns into A (with their row in P_AA) and B (state index).
  std::vector<Index> ra, rq, rb, rs, ca, cq, cb, cs;
  for (Index i = 0; i < rows; ++i) {
    const Index q = row_of_state_[static_cast<std::size_t>(r + i)];
    if (q >= 0) {
      ra.push_back(i);
      rq.push_back(q);
    } else {
      rb.push_back(i);
      rs.push_back(r + i);
    }
  }
  for (Index j = 0; j < cols; ++j) {
    const Index q = row_of_state_[static_cast<std::size_t>(c + j)];
    if (q >= 0) {
      ca.push_back(j);
      cq.push_back(q);
    } else {
      cb.push_back(j);
      cs.push_back(c + j);
    }
  }
  MatrixXd block(rows, cols);
  const auto C = Ct();
  const MatrixXd Xr = C(rs, Eigen::all);  // C^T rows of the B rows, |rb| x nz
  const MatrixXd Xc = C(cs, Eigen::all);
  if (!rb.empty() && !cb.empty()) {
    // B x B: P_BB(stored) - C_r^T psi C_c.
    for (std::size_t j = 0; j < cb.size(); ++j) {
      for (std::size_t i = 0; i < rb.size(); ++i) block(rb[i], cb[j]) = stored(rs[i], cs[j]);
    }
    if (rb.size() >= cb.size()) {
      const MatrixXd psi_c = psi_ * Xc.transpose();
      block(rb, cb) -= Xr * psi_c;
    } else {
      const MatrixXd r_psi = Xr * psi_;
      block(rb, cb) -= r_psi * Xc.transpose();
    }
  }
  if (!ra.empty() && !ca.empty()) block(ra, ca) = P_AA_(rq, cq);
  if (!ra.empty() && !cb.empty()) block(ra, cb) = phi_(rq, Eigen::all) * Xc.transpose();
  if (!rb.empty() && !ca.empty()) block(rb, ca) = Xr * phi_(cq, Eigen::all).transpose();
  return block;
}

MatrixXd CompressedEkfSlam::covariance_columns(Index c, Index cols) const {
  if (c < 0 || cols < 0 || c + cols > size_) {
    throw std::out_of_range(fmt::format(
        "CompressedEkfSlam::covariance_columns: columns [{}, {}) outside the {}-dim state", c,
        c + cols, size_));
  }
  return covariance_block(0, c, size_, cols);
}

MatrixXd CompressedEkfSlam::covariance_of(const std::vector<Index>& indices) const {
  const auto k = static_cast<Index>(indices.size());
  std::vector<Index> at_a, row_a, at_b, state_b;  // positions in `indices`, rows / states
  for (Index i = 0; i < k; ++i) {
    const Index s = indices[static_cast<std::size_t>(i)];
    if (s < 0 || s >= size_) {
      throw std::out_of_range(fmt::format(
          "CompressedEkfSlam::covariance_of: index {} outside the {}-dim state", s, size_));
    }
    const Index q = row_of_state_[static_cast<std::size_t>(s)];
    if (q >= 0) {
      at_a.push_back(i);
      row_a.push_back(q);
    } else {
      at_b.push_back(i);
      state_b.push_back(s);
    }
  }
  MatrixXd gathered(k, k);
  gathered(at_a, at_a) = P_AA_(row_a, row_a);
  if (!at_b.empty()) {
    const MatrixXd X = Ct()(state_b, Eigen::all);  // C^T rows of the B entries
    const auto kb = static_cast<Index>(at_b.size());
    MatrixXd BB(kb, kb);
    for (Index j = 0; j < kb; ++j) {
      for (Index i = 0; i < kb; ++i) {
        BB(i, j) = stored(state_b[static_cast<std::size_t>(i)], state_b[static_cast<std::size_t>(j)]);
      }
    }
    const MatrixXd X_psi = X * psi_;
    BB.noalias() -= X_psi * X.transpose();
    gathered(at_b, at_b) = 0.5 * (BB + BB.transpose());
    if (!at_a.empty()) {
      const MatrixXd AB = phi_(row_a, Eigen::all) * X.transpose();
      gathered(at_a, at_b) = AB;
      gathered(at_b, at_a) = AB.transpose();
    }
  }
  return gathered;
}

MatrixXd CompressedEkfSlam::covariance() const {
  const Index n = size_;
  MatrixXd P = cov_storage_.topLeftCorner(n, n).selfadjointView<Eigen::Lower>();
  const auto C = Ct();
  const MatrixXd E = C * psi_;
  P.noalias() -= E * C.transpose();
  const MatrixXd T = C * phi_.transpose();
  const std::vector<ActiveEntry> entries = live_entries();
  for (const ActiveEntry& e : entries) {
    P.col(e.state) = T.col(e.row);
    P.row(e.state) = T.col(e.row).transpose();
  }
  for (const ActiveEntry& e1 : entries) {
    for (const ActiveEntry& e2 : entries) P(e1.state, e2.state) = P_AA_(e1.row, e2.row);
  }
  return P;
}

void CompressedEkfSlam::check_blocks(const std::vector<JacobianBlock>& blocks, Index rows,
                                     const char* what) const {
  for (const auto& b : blocks) {
    if (b.col < 0 || b.col + b.J.cols() > size_ || b.row < 0 || b.row + b.J.rows() > rows) {
      throw std::invalid_argument(fmt::format(
          "CompressedEkfSlam::{}: Jacobian block {}x{} at (row {}, col {}) falls outside the "
          "{}x{} Jacobian",
          what, b.J.rows(), b.J.cols(), b.row, b.col, rows, size_));
    }
  }
}

void CompressedEkfSlam::check_noise(const LinearizedObservation& observation,
                                    const char* what) const {
  const Index m = observation.size();
  if (observation.R.rows() != m || observation.R.cols() != m) {
    throw std::invalid_argument(
        fmt::format("CompressedEkfSlam::{}: noise R is {}x{} for a {}-dim observation", what,
                    observation.R.rows(), observation.R.cols(), m));
  }
}

MatrixXd CompressedEkfSlam::innovation_covariance(const LinearizedObservation& observation) const {
  check_blocks(observation.H, observation.size(), "innovation_covariance");
  check_noise(observation, "innovation_covariance");
  MatrixXd S = observation.R;
  for (const auto& a : observation.H) {
    for (const auto& b : observation.H) {
      S.block(a.row, b.row, a.J.rows(), b.J.rows()).noalias() +=
          a.J * covariance_block(a.col, b.col, a.J.cols(), b.J.cols()) * b.J.transpose();
    }
  }
  return 0.5 * (S + S.transpose());
}

double CompressedEkfSlam::mahalanobis_squared(const LinearizedObservation& observation) const {
  const Eigen::LLT<MatrixXd> llt(innovation_covariance(observation));
  if (llt.info() != Eigen::Success) {
    throw std::runtime_error("CompressedEkfSlam: innovation covariance is not positive definite");
  }
  return observation.innovation.dot(llt.solve(observation.innovation));
}

// ---------------------------------------------------------------------------
// Filter steps.

void CompressedEkfSlam::set_platform(const VectorXd& mean, const MatrixXd& covariance) {
  const Index p = platform_dim_;
  if (mean.size() != p || covariance.rows() != p || covariance.cols() != p) {
    throw std::invalid_argument(fmt::format(
        "CompressedEkfSlam::set_platform: expected a {0}-vector and a {0}x{0} covariance, got {1} "
        "and {2}x{3}",
        p, mean.size(), covariance.rows(), covariance.cols()));
  }
  mean_storage_.head(p) = mean;
  P_AA_.topRows(p).setZero();
  P_AA_.leftCols(p).setZero();
  P_AA_.topLeftCorner(p, p) = 0.5 * (covariance + covariance.transpose());
  phi_.topRows(p).setZero();  // true P_{platform,B} = phi_p C = 0
}

void CompressedEkfSlam::predict(const VectorXd& new_platform_mean, const MatrixXd& F,
                                const MatrixXd& Q) {
  const Index p = platform_dim_;
  if (new_platform_mean.size() != p || F.rows() != p || F.cols() != p || Q.rows() != p ||
      Q.cols() != p) {
    throw std::invalid_argument(fmt::format(
        "CompressedEkfSlam::predict: platform has {0} entries; got mean {1}, F {2}x{3}, Q {4}x{5}",
        p, new_platform_mean.size(), F.rows(), F.cols(), Q.rows(), Q.cols()));
  }
  mean_storage_.head(p) = new_platform_mean;
  // F_A = diag(F, I): P_AA <- F_A P_AA F_A^T + Q, phi <- F_A phi; B untouched.
  const MatrixXd P_pp = F * P_AA_.topLeftCorner(p, p) * F.transpose() + Q;
  P_AA_.topLeftCorner(p, p) = 0.5 * (P_pp + P_pp.transpose());
  const Index rest = na_ - p;
  if (rest > 0) {
    const MatrixXd P_pr = F * P_AA_.topRightCorner(p, rest);
    P_AA_.topRightCorner(p, rest) = P_pr;
    P_AA_.bottomLeftCorner(rest, p) = P_pr.transpose();
  }
  const MatrixXd phi_p = F * phi_.topRows(p);
  phi_.topRows(p) = phi_p;
}

const LandmarkSlot& CompressedEkfSlam::add_landmark(LandmarkId id, const VectorXd& mean,
                                                    const std::vector<JacobianBlock>& G_x,
                                                    const MatrixXd& G_z, const MatrixXd& R) {
  if (has_landmark(id)) {
    throw std::invalid_argument(
        fmt::format("CompressedEkfSlam::add_landmark: id {} already exists", id));
  }
  const Index d = mean.size();
  if (d <= 0 || G_z.rows() != d || G_z.cols() != R.rows() || R.rows() != R.cols()) {
    throw std::invalid_argument(fmt::format(
        "CompressedEkfSlam::add_landmark: sizes disagree (mean {}, G_z {}x{}, R {}x{})", d,
        G_z.rows(), G_z.cols(), R.rows(), R.cols()));
  }
  check_blocks(G_x, d, "add_landmark");
  // Landmarks the inverse model depends on join A first (usually none: the platform only).
  std::vector<LandmarkId> needed, outside;
  Index outside_dims = 0;
  for (const auto& b : G_x) {
    Index j = std::max(b.col, platform_dim_);
    while (j < b.col + b.J.cols()) {
      const LandmarkSlot& slot = slot_at(j);
      if (std::find(needed.begin(), needed.end(), slot.id) == needed.end()) {
        needed.push_back(slot.id);
        if (!is_active(slot.id)) {
          outside.push_back(slot.id);
          outside_dims += slot.dim;
        }
      }
      j = slot.offset + slot.dim;
    }
  }
  make_room(1 + outside.size(), outside_dims, needed);
  for (const LandmarkId other : outside) {
    if (is_active(other)) continue;
    join(other);
    ++stats_.joins;
  }
  // y = g(x_A, z): P_Ay = P_AA G_A^T, and its correlation with B goes through A, so its
  // row of phi is G_A phi: no new compressed coordinate, no O(n) work.
  const Index n = size_, a0 = na_;
  MatrixXd G_A = MatrixXd::Zero(d, a0);
  for (const auto& b : G_x) {
    for (Index j = 0; j < b.J.cols(); ++j) {
      const Index r = row_of_state_[static_cast<std::size_t>(b.col + j)];
      G_A.block(b.row, r, b.J.rows(), 1) += b.J.col(j);
    }
  }
  const MatrixXd P_Ay = P_AA_ * G_A.transpose();
  MatrixXd P_yy = G_z * R * G_z.transpose();
  P_yy.noalias() += G_A * P_Ay;
  const MatrixXd phi_y = G_A * phi_;
  if (n + d > mean_storage_.size()) reserve(std::max<Index>(2 * mean_storage_.size(), n + d));
  mean_storage_.segment(n, d) = mean;
  cov_storage_.block(n, 0, d, n + d).setZero();  // stale until the next flush (y is in A)
  Ct_storage_.block(n, 0, d, nz_).setZero();     // rows of A in Ct are zero
  size_ = n + d;
  row_of_state_.resize(static_cast<std::size_t>(n + d));
  for (Index r = 0; r < d; ++r) row_of_state_[static_cast<std::size_t>(n + r)] = a0 + r;
  P_AA_.conservativeResize(a0 + d, a0 + d);
  P_AA_.block(0, a0, a0, d) = P_Ay;
  P_AA_.block(a0, 0, d, a0) = P_Ay.transpose();
  P_AA_.block(a0, a0, d, d) = 0.5 * (P_yy + P_yy.transpose());
  phi_.conservativeResize(a0 + d, Eigen::NoChange);
  phi_.bottomRows(d) = phi_y;
  na_ = a0 + d;
  member_of_id_.emplace(id, members_.size());
  members_.push_back({id, a0, d});
  index_of_id_.emplace(id, slots_.size());
  slots_.push_back({id, n, d});
  touch(id);
  return slots_.back();
}

const LandmarkSlot& CompressedEkfSlam::add_landmark(LandmarkId id, const VectorXd& mean,
                                                    const MatrixXd& G_platform,
                                                    const MatrixXd& G_z, const MatrixXd& R) {
  return add_landmark(id, mean, std::vector<JacobianBlock>{{0, 0, G_platform}}, G_z, R);
}

void CompressedEkfSlam::remove_landmark(LandmarkId id) {
  const auto it = index_of_id_.find(id);
  if (it == index_of_id_.end()) {
    throw std::out_of_range(
        fmt::format("CompressedEkfSlam::remove_landmark: no landmark with id {}", id));
  }
  const std::size_t slot_index = it->second;
  const Index off = slots_[slot_index].offset;
  const Index d = slots_[slot_index].dim;
  if (const auto member = member_of_id_.find(id); member != member_of_id_.end()) {
    // An active landmark: drop its rows of P_AA and phi. The compressed coordinates
    // stay (B still owes them its correction) until the next flush.
    const std::size_t k = member->second;
    const Index r = members_[k].row;
    erase_rows(P_AA_, r, d);
    erase_cols(P_AA_, r, d);
    erase_rows(phi_, r, d);
    na_ -= d;
    members_.erase(members_.begin() + static_cast<std::ptrdiff_t>(k));
    member_of_id_.erase(member);
    for (std::size_t j = k; j < members_.size(); ++j) {
      members_[j].row -= d;
      member_of_id_[members_[j].id] = j;
    }
    for (Index& row : row_of_state_) {
      if (row >= r + d) row -= d;
    }
    ++stats_.active_removals;
  }
  const Index tail = size_ - off - d;
  if (tail > 0) {
    // As in EkfSlam: move the lower triangle's tail up and left, column by column.
    for (Index c = 0; c < off; ++c) {
      double* column = cov_storage_.col(c).data();
      std::copy(column + off + d, column + size_, column + off);
    }
    for (Index c = off; c < off + tail; ++c) {
      const double* source = cov_storage_.col(c + d).data();
      std::copy(source + c + d, source + size_, cov_storage_.col(c).data() + c);
    }
    for (Index i = off; i < off + tail; ++i) mean_storage_(i) = mean_storage_(i + d);
    for (Index q = 0; q < nz_; ++q) {
      double* column = Ct_storage_.col(q).data();
      std::copy(column + off + d, column + size_, column + off);
    }
  }
  row_of_state_.erase(row_of_state_.begin() + off, row_of_state_.begin() + off + d);
  size_ -= d;
  slots_.erase(slots_.begin() + static_cast<std::ptrdiff_t>(slot_index));
  index_of_id_.erase(it);
  for (std::size_t k = slot_index; k < slots_.size(); ++k) {
    slots_[k].offset -= d;
    index_of_id_[slots_[k].id] = k;
  }
  if (const auto recent = recent_pos_.find(id); recent != recent_pos_.end()) {
    recent_.erase(recent->second);
    recent_pos_.erase(recent);
  }
}

PreparedUpdate CompressedEkfSlam::prepare_update(LinearizedObservation observation) const {
  PreparedUpdate prepared;
  prepared.S = innovation_covariance(observation);  // checks the blocks and R
  prepared.S_llt.compute(prepared.S);
  if (prepared.S_llt.info() != Eigen::Success) {
    throw std::runtime_error("CompressedEkfSlam: innovation covariance is not positive definite");
  }
  prepared.mahalanobis_squared =
      observation.innovation.dot(prepared.S_llt.solve(observation.innovation));
  prepared.PHt.resize(0, observation.size());
  prepared.observation = std::move(observation);
  return prepared;
}

void CompressedEkfSlam::apply_update(const PreparedUpdate& prepared, CovarianceUpdateForm form) {
  const LinearizedObservation& obs = prepared.observation;
  const Index m = obs.size();
  check_blocks(obs.H, m, "apply_update");
  check_noise(obs, "apply_update");

  // Landmarks the Jacobian touches, and those of them outside A.
  std::vector<LandmarkId> touched, outside;
  Index outside_dims = 0;
  for (const auto& b : obs.H) {
    Index j = std::max(b.col, platform_dim_);
    while (j < b.col + b.J.cols()) {
      const LandmarkSlot& slot = slot_at(j);
      if (std::find(touched.begin(), touched.end(), slot.id) == touched.end()) {
        touched.push_back(slot.id);
        if (!is_active(slot.id)) {
          outside.push_back(slot.id);
          outside_dims += slot.dim;
        }
      }
      j = slot.offset + slot.dim;
    }
  }
  if (!outside.empty()) {
    // After a flush every landmark the update touches must be in A, not only the
    // outside ones.
    if (options_.flush_on_outside_update) {
      std::vector<LandmarkId> must_join = touched;
      if (options_.policy == ActiveSetPolicy::kManual) {
        for (const LandmarkId id : active_landmarks()) must_join.push_back(id);
      }
      global_step();
      rebuild(must_join);
    } else {
      make_room(outside.size(), outside_dims, touched);
    }
    for (const LandmarkId id : outside) {
      if (is_active(id)) continue;
      join(id);
      ++stats_.joins;
    }
  }

  // The update of A and of the compressed coordinates.
  MatrixXd PHt = MatrixXd::Zero(na_, m);   // P_AA H_A^T
  MatrixXd HPhi = MatrixXd::Zero(m, nz_);  // H_A phi, with phi before the update
  for (const auto& b : obs.H) {
    for (Index j = 0; j < b.J.cols(); ++j) {
      const Index r = row_of_state_[static_cast<std::size_t>(b.col + j)];
      PHt.middleCols(b.row, b.J.rows()).noalias() += P_AA_.col(r) * b.J.col(j).transpose();
      HPhi.middleRows(b.row, b.J.rows()).noalias() += b.J.col(j) * phi_.row(r);
    }
  }
  MatrixXd S = obs.R;
  for (const auto& b : obs.H) {
    for (Index j = 0; j < b.J.cols(); ++j) {
      const Index r = row_of_state_[static_cast<std::size_t>(b.col + j)];
      S.middleRows(b.row, b.J.rows()).noalias() += b.J.col(j) * PHt.row(r);
    }
  }
  const Eigen::LLT<MatrixXd> llt(0.5 * (S + S.transpose()));
  if (llt.info() != Eigen::Success) {
    throw std::runtime_error("CompressedEkfSlam: innovation covariance is not positive definite");
  }
  // S = L L^T, W = P_AA H^T L^-T (K = W L^-1), Y = L^-1 H phi, w = L^-1 nu.
  const MatrixXd W = llt.matrixL().solve(PHt.transpose()).transpose();
  const MatrixXd Y = llt.matrixL().solve(HPhi);
  const VectorXd w = llt.matrixL().solve(obs.innovation);
  const VectorXd dx = W * w;  // K nu
  for (const ActiveEntry& e : live_entries()) mean_storage_(e.state) += dx(e.row);
  if (form == CovarianceUpdateForm::kStandard) {
    P_AA_.noalias() -= W * W.transpose();
  } else {
    // Joseph form on A (equal to the standard one for the optimal gain, which is what
    // the bookkeeping of B below assumes).
    const MatrixXd K = llt.matrixU().solve(W.transpose()).transpose();
    P_AA_.noalias() -= K * PHt.transpose();
    P_AA_.noalias() -= PHt * K.transpose();
    const MatrixXd KL = K * llt.matrixL();
    P_AA_.noalias() += KL * KL.transpose();
  }
  P_AA_ = (0.5 * (P_AA_ + P_AA_.transpose())).eval();
  phi_.noalias() -= W * Y;                // (I - K H_A) phi
  psi_.noalias() += Y.transpose() * Y;    // + phi^T H^T S^-1 H phi
  theta_.noalias() += Y.transpose() * w;  // + phi^T H^T S^-1 nu
  theta_pending_ = true;
  for (const LandmarkId id : touched) touch(id);
  ++stats_.local_updates;
}

double CompressedEkfSlam::update(LinearizedObservation observation, CovarianceUpdateForm form) {
  const PreparedUpdate prepared = prepare_update(std::move(observation));
  apply_update(prepared, form);
  return prepared.mahalanobis_squared;
}

std::optional<double> CompressedEkfSlam::update_gated(LinearizedObservation observation,
                                                      double gate_probability,
                                                      CovarianceUpdateForm form) {
  const double gate =
      chi_square_quantile(gate_probability, static_cast<double>(observation.size()));
  const PreparedUpdate prepared = prepare_update(std::move(observation));
  if (prepared.mahalanobis_squared > gate) return std::nullopt;
  apply_update(prepared, form);
  return prepared.mahalanobis_squared;
}

void CompressedEkfSlam::set_mean_entry(Index i, double value) {
  if (row_of_state_[static_cast<std::size_t>(i)] < 0) sync_mean();
  mean_storage_(i) = value;
}

}  // namespace ekfslam
