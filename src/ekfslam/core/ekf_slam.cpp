#include "ekfslam/core/ekf_slam.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <stdexcept>

#include "ekfslam/core/chi_square.hpp"

namespace ekfslam {

using Eigen::Index;
using Eigen::MatrixXd;
using Eigen::VectorXd;


LinearizedObservation stack_observations(const std::vector<LinearizedObservation>& observations) {
  Index total = 0;
  std::size_t blocks = 0;
  for (const auto& obs : observations) {
    total += obs.size();
    blocks += obs.H.size();
  }
  LinearizedObservation batch;
  batch.innovation.resize(total);
  batch.R = MatrixXd::Zero(total, total);
  batch.H.reserve(blocks);
  Index row = 0;
  for (const auto& obs : observations) {
    const Index m = obs.size();
    batch.innovation.segment(row, m) = obs.innovation;
    batch.R.block(row, row, m, m) = obs.R;
    for (const auto& block : obs.H) batch.H.push_back({block.row + row, block.col, block.J});
    row += m;
  }
  return batch;
}

EkfSlam::EkfSlam(Index platform_dim) : platform_dim_(platform_dim), size_(platform_dim) {
  if (platform_dim <= 0) throw std::invalid_argument("EkfSlam: platform_dim must be positive");
  reserve(std::max<Index>(platform_dim + 64, 2 * platform_dim));
}

void EkfSlam::reserve(Index capacity) {
  if (capacity <= mean_storage_.size()) return;
  VectorXd mean = VectorXd::Zero(capacity);
  MatrixXd cov = MatrixXd::Zero(capacity, capacity);
  if (size_ > 0 && mean_storage_.size() > 0) {
    mean.head(size_) = mean_storage_.head(size_);
    cov.topLeftCorner(size_, size_) = cov_storage_.topLeftCorner(size_, size_);
  }
  mean_storage_.swap(mean);
  cov_storage_.swap(cov);
}

MatrixXd EkfSlam::covariance() const {
  return cov_storage_.topLeftCorner(size_, size_).selfadjointView<Eigen::Lower>();
}

MatrixXd EkfSlam::covariance_block(Index r, Index c, Index rows, Index cols) const {
  if (r < 0 || c < 0 || rows < 0 || cols < 0 || r + rows > size_ || c + cols > size_) {
    throw std::out_of_range(fmt::format(
        "EkfSlam::covariance_block: {}x{} block at ({}, {}) outside the {}-dim state", rows, cols,
        r, c, size_));
  }
  if (r >= c + cols) return cov_storage_.block(r, c, rows, cols);              // below the diagonal
  if (c >= r + rows) return cov_storage_.block(c, r, cols, rows).transpose();  // above it
  MatrixXd block(rows, cols);  // straddles the diagonal: entry by entry
  for (Index j = 0; j < cols; ++j) {
    for (Index i = 0; i < rows; ++i) {
      const Index gi = r + i, gj = c + j;
      block(i, j) = gi >= gj ? cov_storage_(gi, gj) : cov_storage_(gj, gi);
    }
  }
  return block;
}

MatrixXd EkfSlam::covariance_columns(Index c, Index cols) const {
  if (c < 0 || cols < 0 || c + cols > size_) {
    throw std::out_of_range(fmt::format(
        "EkfSlam::covariance_columns: columns [{}, {}) outside the {}-dim state", c, c + cols, size_));
  }
  MatrixXd columns(size_, cols);
  // Rows above the block live in the lower triangle as a row block (strided, but only
  // cols x c entries); rows from c down are contiguous columns.
  columns.topRows(c) = cov_storage_.block(c, 0, cols, c).transpose();
  columns.middleRows(c, cols) = covariance_block(c, c, cols, cols);
  const Index below = size_ - c - cols;
  columns.bottomRows(below) = cov_storage_.block(c + cols, c, below, cols);
  return columns;
}

namespace {

// Lower triangle of P += sign * A A^T for A with K columns, column by column: each
// column of P is streamed once. Same sums in the same order as Eigen's rankUpdate
// (bit-identical results); for a state up to ~1200 (lower triangle in cache) it is
// 10-25 % faster than Eigen's packed kernel in Release and 3-4x faster under the
// sanitizers; beyond, Eigen's blocked kernel streams memory better.
template <int K>
void lower_rank_update(double* P, Index ld, Index n, const double* A, Index lda, double sign) {
  const double* a[K];
  for (int p = 0; p < K; ++p) a[p] = A + p * lda;
  for (Index j = 0; j < n; ++j) {
    double b[K];
    for (int p = 0; p < K; ++p) b[p] = sign * a[p][j];
    double* column = P + j * ld;
    for (Index i = j; i < n; ++i) {
      double sum = a[0][i] * b[0];
      for (int p = 1; p < K; ++p) sum += a[p][i] * b[p];
      column[i] += sum;
    }
  }
}

}  // namespace

void EkfSlam::rank_update(const MatrixXd& A, double sign) {
  // The sequential updates of 1-2 dim observations dominate; wider ones (batches)
  // and large states keep Eigen's blocked kernel.
  eigen_assert(A.rows() == size_);
  constexpr Index kColumnLoopMaxState = 1200;
  const Index ld = cov_storage_.outerStride();
  const bool column_loop = size_ <= kColumnLoopMaxState;
  if (column_loop && A.cols() == 1) {
    lower_rank_update<1>(cov_storage_.data(), ld, size_, A.data(), A.outerStride(), sign);
  } else if (column_loop && A.cols() == 2) {
    lower_rank_update<2>(cov_storage_.data(), ld, size_, A.data(), A.outerStride(), sign);
  } else {
    cov_storage_.topLeftCorner(size_, size_).selfadjointView<Eigen::Lower>().rankUpdate(A, sign);
  }
}

void EkfSlam::symmetric_rank_update(const MatrixXd& A, const MatrixXd& B, double sign) {
  auto P = cov_storage_.topLeftCorner(size_, size_).selfadjointView<Eigen::Lower>();
  for (Index k = 0; k < A.cols(); ++k) P.rankUpdate(A.col(k), B.col(k), sign);
}

void EkfSlam::set_platform(const VectorXd& mean, const MatrixXd& covariance) {
  const Index p = platform_dim_;
  if (mean.size() != p || covariance.rows() != p || covariance.cols() != p) {
    throw std::invalid_argument(fmt::format(
        "EkfSlam::set_platform: expected a {0}-vector and a {0}x{0} covariance, got {1} and {2}x{3}",
        p, mean.size(), covariance.rows(), covariance.cols()));
  }
  mean_storage_.head(p) = mean;
  cov_storage_.topLeftCorner(p, p) = 0.5 * (covariance + covariance.transpose());
  cov_storage_.block(p, 0, size_ - p, p).setZero();
}

const LandmarkSlot& EkfSlam::landmark(LandmarkId id) const {
  const auto it = index_of_id_.find(id);
  if (it == index_of_id_.end()) {
    throw std::out_of_range(fmt::format("EkfSlam: no landmark with id {}", id));
  }
  return slots_[it->second];
}

VectorXd EkfSlam::landmark_mean(LandmarkId id) const {
  const auto& slot = landmark(id);
  return mean_storage_.segment(slot.offset, slot.dim);
}

MatrixXd EkfSlam::landmark_covariance(LandmarkId id) const {
  const auto& slot = landmark(id);
  // Only the lower triangle is kept current: mirror it.
  return covariance_block(slot.offset, slot.offset, slot.dim, slot.dim);
}

void EkfSlam::predict(const VectorXd& new_platform_mean, const MatrixXd& F, const MatrixXd& Q) {
  const Index p = platform_dim_;
  if (new_platform_mean.size() != p || F.rows() != p || F.cols() != p || Q.rows() != p ||
      Q.cols() != p) {
    throw std::invalid_argument(
        fmt::format("EkfSlam::predict: platform has {0} entries; got mean {1}, F {2}x{3}, Q {4}x{5}",
                    p, new_platform_mean.size(), F.rows(), F.cols(), Q.rows(), Q.cols()));
  }
  mean_storage_.head(p) = new_platform_mean;
  const MatrixXd P_pp = covariance_block(0, 0, p, p);
  const MatrixXd P_pp_new = F * P_pp * F.transpose() + Q;
  cov_storage_.topLeftCorner(p, p) = 0.5 * (P_pp_new + P_pp_new.transpose());
  const Index rest = size_ - p;
  if (rest > 0) {
    // The landmark-platform cross-covariance is a contiguous column block of the
    // lower triangle: the only O(n) work of a prediction.
    auto P_lp = cov_storage_.block(p, 0, rest, p);
    const MatrixXd P_lp_new = P_lp * F.transpose();
    P_lp = P_lp_new;
  }
}

void EkfSlam::check_blocks(const std::vector<JacobianBlock>& blocks, Index rows,
                           const char* what) const {
  for (const auto& b : blocks) {
    if (b.col < 0 || b.col + b.J.cols() > size_ || b.row < 0 || b.row + b.J.rows() > rows) {
      throw std::invalid_argument(fmt::format(
          "EkfSlam::{}: Jacobian block {}x{} at (row {}, col {}) falls outside the {}x{} Jacobian",
          what, b.J.rows(), b.J.cols(), b.row, b.col, rows, size_));
    }
  }
}

const LandmarkSlot& EkfSlam::add_landmark(LandmarkId id, const VectorXd& mean,
                                          const std::vector<JacobianBlock>& G_x,
                                          const MatrixXd& G_z, const MatrixXd& R) {
  if (has_landmark(id)) {
    throw std::invalid_argument(fmt::format("EkfSlam::add_landmark: id {} already exists", id));
  }
  const Index d = mean.size();
  if (d <= 0 || G_z.rows() != d || G_z.cols() != R.rows() || R.rows() != R.cols()) {
    throw std::invalid_argument(fmt::format(
        "EkfSlam::add_landmark: sizes disagree (mean {}, G_z {}x{}, R {}x{})", d, G_z.rows(),
        G_z.cols(), R.rows(), R.cols()));
  }
  check_blocks(G_x, d, "add_landmark");
  const Index n = size_;
  // Cross-covariance of the new landmark with the state, as a column block (n x d):
  // P_xy = P G_x^T, read from contiguous columns of the symmetric P.
  MatrixXd P_xy = MatrixXd::Zero(n, d);
  for (const auto& b : G_x) {
    P_xy.middleCols(b.row, b.J.rows()).noalias() +=
        covariance_columns(b.col, b.J.cols()) * b.J.transpose();
  }
  MatrixXd P_yy = G_z * R * G_z.transpose();
  for (const auto& b : G_x) {
    P_yy.middleRows(b.row, b.J.rows()).noalias() += b.J * P_xy.middleRows(b.col, b.J.cols());
  }
  if (n + d > mean_storage_.size()) reserve(std::max<Index>(2 * mean_storage_.size(), n + d));
  mean_storage_.segment(n, d) = mean;
  cov_storage_.block(n, 0, d, n) = P_xy.transpose();  // the new rows of the lower triangle
  cov_storage_.block(n, n, d, d) = 0.5 * (P_yy + P_yy.transpose());
  size_ = n + d;
  index_of_id_.emplace(id, slots_.size());
  slots_.push_back({id, n, d});
  return slots_.back();
}

const LandmarkSlot& EkfSlam::add_landmark(LandmarkId id, const VectorXd& mean,
                                          const MatrixXd& G_platform, const MatrixXd& G_z,
                                          const MatrixXd& R) {
  return add_landmark(id, mean, std::vector<JacobianBlock>{{0, 0, G_platform}}, G_z, R);
}

void EkfSlam::remove_landmark(LandmarkId id) {
  const auto it = index_of_id_.find(id);
  if (it == index_of_id_.end()) {
    throw std::out_of_range(fmt::format("EkfSlam::remove_landmark: no landmark with id {}", id));
  }
  const std::size_t slot_index = it->second;
  const Index off = slots_[slot_index].offset;
  const Index d = slots_[slot_index].dim;
  const Index tail = size_ - off - d;
  if (tail > 0) {
    // Move the lower triangle's tail up and left; column by column, rows in increasing
    // order, so the overlapping copies never read an entry already overwritten.
    for (Index c = 0; c < off; ++c) {
      double* column = cov_storage_.col(c).data();
      std::copy(column + off + d, column + size_, column + off);
    }
    for (Index c = off; c < off + tail; ++c) {
      const double* source = cov_storage_.col(c + d).data();
      std::copy(source + c + d, source + size_, cov_storage_.col(c).data() + c);
    }
    for (Index i = off; i < off + tail; ++i) mean_storage_(i) = mean_storage_(i + d);
  }
  size_ -= d;
  slots_.erase(slots_.begin() + static_cast<std::ptrdiff_t>(slot_index));
  index_of_id_.erase(it);
  for (std::size_t k = slot_index; k < slots_.size(); ++k) {
    slots_[k].offset -= d;
    index_of_id_[slots_[k].id] = k;
  }
}

MatrixXd EkfSlam::innovation_covariance(const LinearizedObservation& observation) const {
  const Index m = observation.size();
  check_blocks(observation.H, m, "innovation_covariance");
  if (observation.R.rows() != m || observation.R.cols() != m) {
    throw std::invalid_argument(fmt::format(
        "EkfSlam: noise R is {}x{} for a {}-dim observation", observation.R.rows(),
        observation.R.cols(), m));
  }
  MatrixXd S = observation.R;
  for (const auto& a : observation.H) {
    for (const auto& b : observation.H) {
      S.block(a.row, b.row, a.J.rows(), b.J.rows()).noalias() +=
          a.J * covariance_block(a.col, b.col, a.J.cols(), b.J.cols()) * b.J.transpose();
    }
  }
  return 0.5 * (S + S.transpose());
}

double EkfSlam::mahalanobis_squared(const LinearizedObservation& observation) const {
  const Eigen::LLT<MatrixXd> llt(innovation_covariance(observation));
  if (llt.info() != Eigen::Success) {
    throw std::runtime_error("EkfSlam: innovation covariance is not positive definite");
  }
  return observation.innovation.dot(llt.solve(observation.innovation));
}

PreparedUpdate EkfSlam::prepare_update(LinearizedObservation observation) const {
  const Index m = observation.size();
  check_blocks(observation.H, m, "prepare_update");
  if (observation.R.rows() != m || observation.R.cols() != m) {
    throw std::invalid_argument(fmt::format("EkfSlam: noise R is {}x{} for a {}-dim observation",
                                            observation.R.rows(), observation.R.cols(), m));
  }
  const Index n = size_;
  PreparedUpdate prepared;
  // P H^T from the columns of P that H touches: O(n m k).
  prepared.PHt = MatrixXd::Zero(n, m);
  for (const auto& b : observation.H) {
    prepared.PHt.middleCols(b.row, b.J.rows()).noalias() +=
        covariance_columns(b.col, b.J.cols()) * b.J.transpose();
  }
  prepared.S = observation.R;
  for (const auto& b : observation.H) {
    prepared.S.middleRows(b.row, b.J.rows()).noalias() +=
        b.J * prepared.PHt.middleRows(b.col, b.J.cols());
  }
  prepared.S = 0.5 * (prepared.S + prepared.S.transpose());
  prepared.S_llt.compute(prepared.S);
  if (prepared.S_llt.info() != Eigen::Success) {
    throw std::runtime_error("EkfSlam: innovation covariance is not positive definite");
  }
  prepared.mahalanobis_squared =
      observation.innovation.dot(prepared.S_llt.solve(observation.innovation));
  prepared.observation = std::move(observation);
  return prepared;
}

void EkfSlam::apply_update(const PreparedUpdate& prepared, CovarianceUpdateForm form) {
  const Index n = size_;
  if (prepared.PHt.rows() != n) {
    throw std::invalid_argument("EkfSlam::apply_update: the state changed since prepare_update");
  }
  // W = P H^T L^-T, so K = W L^-1 and K S K^T = W W^T.
  const MatrixXd W =
      prepared.S_llt.matrixL().solve(prepared.PHt.transpose()).transpose();
  const VectorXd whitened = prepared.S_llt.matrixL().solve(prepared.observation.innovation);
  mean_storage_.head(n).noalias() += W * whitened;
  if (form == CovarianceUpdateForm::kStandard) {
    rank_update(W, -1.0);
  } else {
    // Joseph form, expanded so it stays sparse: with K = P H^T S^-1,
    // (I-KH) P (I-KH)^T + K R K^T = P - K (PH^T)^T - (PH^T) K^T + K S K^T.
    const MatrixXd K =
        prepared.S_llt.matrixU().solve(W.transpose()).transpose();  // W L^-1 = PH^T S^-1
    symmetric_rank_update(K, prepared.PHt, -1.0);
    rank_update(K * prepared.S_llt.matrixL(), 1.0);  // K S K^T = (K L)(K L)^T
  }
}

double EkfSlam::update(LinearizedObservation observation, CovarianceUpdateForm form) {
  const PreparedUpdate prepared = prepare_update(std::move(observation));
  apply_update(prepared, form);
  return prepared.mahalanobis_squared;
}

std::optional<double> EkfSlam::update_gated(LinearizedObservation observation,
                                            double gate_probability, CovarianceUpdateForm form) {
  const double gate =
      chi_square_quantile(gate_probability, static_cast<double>(observation.size()));
  const PreparedUpdate prepared = prepare_update(std::move(observation));
  if (prepared.mahalanobis_squared > gate) return std::nullopt;
  apply_update(prepared, form);
  return prepared.mahalanobis_squared;
}


}  // namespace ekfslam
