#pragma once
// The EKF-SLAM engine shared by every pipeline.
//
// State x = [platform (any size) | landmark_1 | landmark_2 | ...], landmark blocks of
// any small dimension (2-4 in practice), added and removed at run time. The filter
// knows nothing of sensors: a pipeline linearises its own models and hands the
// filter means, Jacobian blocks and noise.
//
// Cost, with n the state size and m the observation size:
//   predict   O(n p^2)   touches only the platform rows and columns;
//   augment   O(n d)     new rows/columns from the inverse observation Jacobians;
//   update    O(n^2 m)   the Jacobian is kept as sparse column blocks (platform and
//                        observed landmarks), so no dense n x n product is formed;
//                        the covariance correction is one rank-m update.
// The covariance lives in a buffer with spare capacity so augmenting does not copy
// the whole matrix each time, and only its lower triangle is kept up to date: the
// O(n^2) correction then touches half the memory (it is bandwidth-bound), and the
// prediction writes only the landmark-platform column block. Readers below assemble
// symmetric blocks from the lower triangle.

#include <Eigen/Core>
#include <Eigen/Cholesky>
#include <cstdint>
#include <optional>
#include <unordered_map>
#include <vector>

namespace ekfslam {

using LandmarkId = std::int64_t;

/// One non-zero block of a sparse Jacobian: rows [row, row + J.rows()) of the
/// observation, columns [col, col + J.cols()) of the state.
struct JacobianBlock {
  Eigen::Index row = 0;
  Eigen::Index col = 0;
  Eigen::MatrixXd J;
};

/// An observation linearised at the current mean, ready for the filter:
/// innovation = z - h(x) (angles already wrapped), H as sparse column blocks, noise R.
struct LinearizedObservation {
  Eigen::VectorXd innovation;
  std::vector<JacobianBlock> H;
  Eigen::MatrixXd R;

  Eigen::Index size() const { return innovation.size(); }
};

/// Stacks several observations into one batch (block-diagonal noise): one
/// covariance correction for all of them.
LinearizedObservation stack_observations(const std::vector<LinearizedObservation>& observations);

/// Where a landmark sits in the state.
struct LandmarkSlot {
  LandmarkId id = 0;
  Eigen::Index offset = 0;
  Eigen::Index dim = 0;
};

enum class CovarianceUpdateForm {
  kStandard,  ///< P - K S K^T as one rank-m update (cheapest).
  kJoseph,    ///< (I-KH) P (I-KH)^T + K R K^T, kept sparse; robust to gain errors.
};

/// An update whose innovation covariance and gain ingredients are computed, so a
/// caller can gate on the Mahalanobis distance before paying for the correction.
struct PreparedUpdate {
  LinearizedObservation observation;
  Eigen::MatrixXd PHt;                  ///< P H^T, n x m
  Eigen::MatrixXd S;                    ///< innovation covariance, m x m
  Eigen::LLT<Eigen::MatrixXd> S_llt;    ///< its Cholesky factor
  double mahalanobis_squared = 0.0;     ///< innovation^T S^-1 innovation
};

class EkfSlam {
 public:
  /// A filter whose platform block has `platform_dim` entries, at zero with zero covariance.
  explicit EkfSlam(Eigen::Index platform_dim);

  /// Sets the platform mean and covariance; cross-covariances with landmarks are zeroed.
  void set_platform(const Eigen::VectorXd& mean, const Eigen::MatrixXd& covariance);

  Eigen::Index platform_dim() const { return platform_dim_; }
  Eigen::Index dim() const { return size_; }
  std::size_t landmark_count() const { return slots_.size(); }

  /// The whole mean (a view: valid until the next augment or removal).
  Eigen::VectorBlock<const Eigen::VectorXd> mean() const { return mean_storage_.head(size_); }
  /// The whole covariance, assembled symmetric (an O(n^2) copy: for output and tests).
  Eigen::MatrixXd covariance() const;
  Eigen::VectorXd platform_mean() const { return mean_storage_.head(platform_dim_); }
  Eigen::MatrixXd platform_covariance() const {
    return covariance_block(0, 0, platform_dim_, platform_dim_);
  }

  bool has_landmark(LandmarkId id) const { return index_of_id_.contains(id); }
  /// Throws std::out_of_range for an unknown id.
  const LandmarkSlot& landmark(LandmarkId id) const;
  const std::vector<LandmarkSlot>& landmarks() const { return slots_; }
  Eigen::VectorXd landmark_mean(LandmarkId id) const;
  Eigen::MatrixXd landmark_covariance(LandmarkId id) const;
  /// Any covariance block between state ranges [r, r+rows) and [c, c+cols).
  Eigen::MatrixXd covariance_block(Eigen::Index r, Eigen::Index c, Eigen::Index rows,
                                   Eigen::Index cols) const;
  /// Full columns [c, c+cols) of the covariance (n x cols), O(n cols).
  Eigen::MatrixXd covariance_columns(Eigen::Index c, Eigen::Index cols) const;

  /// Prediction of the platform: new mean f(x_p, u), F = df/dx_p and the process
  /// noise Q already mapped into platform coordinates (G Q_u G^T + Q_x).
  /// Landmarks are static, so only platform rows and columns change.
  void predict(const Eigen::VectorXd& new_platform_mean, const Eigen::MatrixXd& F,
               const Eigen::MatrixXd& Q);

  /// Adds a landmark y = g(x, z) from an inverse observation model. G_x are the
  /// Jacobian blocks of g with respect to the state (usually just the platform;
  /// row = 0 always), G_z = dg/dz, R the noise of z. Cross-covariances follow from
  /// the Jacobians exactly. Throws std::invalid_argument if the id exists.
  const LandmarkSlot& add_landmark(LandmarkId id, const Eigen::VectorXd& mean,
                                   const std::vector<JacobianBlock>& G_x,
                                   const Eigen::MatrixXd& G_z, const Eigen::MatrixXd& R);
  /// Shorthand: the landmark depends on the platform block only.
  const LandmarkSlot& add_landmark(LandmarkId id, const Eigen::VectorXd& mean,
                                   const Eigen::MatrixXd& G_platform,
                                   const Eigen::MatrixXd& G_z, const Eigen::MatrixXd& R);

  /// Removes a landmark and its rows and columns (O(n^2) move of the tail).
  void remove_landmark(LandmarkId id);

  /// S = H P H^T + R from the covariance blocks the Jacobian touches only
  /// (O(m^2 k^2), independent of n): cheap enough to score association candidates.
  Eigen::MatrixXd innovation_covariance(const LinearizedObservation& observation) const;
  /// innovation^T S^-1 innovation, computed the cheap way above.
  double mahalanobis_squared(const LinearizedObservation& observation) const;

  /// Computes P H^T, S and the Mahalanobis distance (O(n m k)).
  /// Throws std::invalid_argument if blocks fall outside the state or sizes disagree,
  /// std::runtime_error if S is not positive definite.
  PreparedUpdate prepare_update(LinearizedObservation observation) const;
  /// Applies a prepared update: x += K v, P corrected in O(n^2 m).
  void apply_update(const PreparedUpdate& prepared,
                    CovarianceUpdateForm form = CovarianceUpdateForm::kStandard);
  /// Prepare and apply in one; returns the squared Mahalanobis distance.
  double update(LinearizedObservation observation,
                CovarianceUpdateForm form = CovarianceUpdateForm::kStandard);
  /// Gated update: applied only if the squared Mahalanobis distance is below the
  /// chi-square quantile `gate_probability` for m degrees of freedom.
  /// Returns the distance when applied, nothing when rejected.
  std::optional<double> update_gated(LinearizedObservation observation, double gate_probability,
                                     CovarianceUpdateForm form = CovarianceUpdateForm::kStandard);

  /// Overwrites part of the mean (e.g. to wrap a heading); no covariance change.
  void set_mean_entry(Eigen::Index i, double value) { mean_storage_(i) = value; }

 private:
  void reserve(Eigen::Index capacity);
  void check_blocks(const std::vector<JacobianBlock>& blocks, Eigen::Index rows,
                    const char* what) const;
  // P += sign * A A^T, or P += sign * (A B^T + B A^T), on the lower triangle.
  void rank_update(const Eigen::MatrixXd& A, double sign);
  void symmetric_rank_update(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, double sign);

  Eigen::Index platform_dim_;
  Eigen::Index size_;
  Eigen::VectorXd mean_storage_;  // capacity >= size_
  Eigen::MatrixXd cov_storage_;   // capacity x capacity, top-left size_ x size_ in use
  std::vector<LandmarkSlot> slots_;
  std::unordered_map<LandmarkId, std::size_t> index_of_id_;
};

}  // namespace ekfslam
