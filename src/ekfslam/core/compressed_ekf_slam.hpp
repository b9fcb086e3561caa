#pragma once
// Compressed EKF-SLAM (Guivant & Nebot, "Optimization of the simultaneous localization
// and map-building algorithm for real-time implementation", IEEE T-RA 17(3), 2001),
// behind the public interface of EkfSlam so a pipeline can switch by a template
// parameter or a type alias. The result equals the full EKF up to rounding.
//
// The state splits into the active set A (the platform and the active landmarks) and
// the rest B. While updates touch only A they cost O(|A|^2 m) instead of O(n^2 m); B
// is corrected later in one global step (flush). Between flushes the filter keeps x_A
// and P_AA exact, x_B and P_BB as stored at the last flush, and
//   phi   (|A| x nz),  psi (nz x nz, symmetric),  theta (nz),  C (nz x |B|)
// over nz "compressed coordinates" z, with the invariants
//   P_AB(true) = phi C,   P_BB(true) = P_BB(stored) - C^T psi C,
//   x_B(true)  = x_B(stored) + C^T theta.
// Right after a flush z = M^-1 x_A with M M^T = P_AA (a whitened A, so phi = M and
// C = M^-1 P_AB); in the paper's unwhitened form phi = I and C = P_AB.
//
// Equations (K = P_AA H_A^T S^-1; all of them are the full EKF's, reorganised):
//   predict      P_AA <- F_A P_AA F_A^T + Q,   phi <- F_A phi        (F_A = diag(F, I))
//   update in A  S = H_A P_AA H_A^T + R = L L^T,  W = P_AA H_A^T L^-T,  w = L^-1 nu,
//                Y = L^-1 H_A phi (phi before the update):
//                  x_A += W w,  P_AA -= W W^T,  phi -= W Y   (= (I - K H_A) phi),
//                  psi += Y^T Y  (= phi^T H_A^T S^-1 H_A phi),  theta += Y^T w
//                because the full EKF does P_AB -= K H_A P_AB, P_BB -= P_BA H_A^T S^-1
//                H_A P_AB and x_B += P_BA H_A^T S^-1 nu, with P_AB = phi C.
//   flush        x_B += C^T theta,  P_BB -= C^T psi C (one rank-nz update of the lower
//                triangle, O(n^2 nz)),  P_AB <- phi C,  P_AA stored; then z restarts.
//
// Beyond the paper, these are exact without a flush:
//   * a new landmark y = g(x_A, noise) joins A with phi_y = G_A phi (its correlation
//     with B goes through A): no new coordinate, O(|A|^2 d + |A| nz d), independent of n;
//   * a landmark l of B joins A with d new coordinates z_l = N^-1 (x_l - c_l z), where
//     c_l = C_{:,l}^T and N N^T = P_ll(stored) - c_l c_l^T (whitened, independent of z):
//       x_l = x_l(stored) + c_l theta,   P_Al = phi c_l^T,   P_ll = P_ll(stored) - c_l psi c_l^T,
//       phi_l = [c_l (I - psi), N],   C_l = N^-1 (P_lB'(stored) - c_l C_B'),
//       psi, theta gain zero rows;  O(n nz d + nz^2 d);
//   * an active landmark is removed by dropping its rows of P_AA and phi (the
//     coordinates z stay until the flush: B still owes them its correction).
// Why whitened coordinates: psi is the information gained on z, so with the prior
// Cov(z) = I it stays within [0, I] and phi, C stay bounded by the covariances. With
// raw coordinates psi grows like P_AA^-1 and the rounding of C^T psi C with the
// condition number of P_AA, which is large in SLAM (measured: 1e-7 instead of 1e-12
// on a 4000-step simulation).
// Reads of blocks of B or across A/B come from the invariants: A/B blocks cost
// O(nz k^2), B/B blocks O(nz^2 k); none of them flushes.
//
// Active-set policy (CompressedEkfOptions):
//   * kAutomatic (default): a landmark joins A when an update touches it (or when it
//     is added). When A would hold more than `max_active_landmarks` landmarks, or z
//     more than `max_compressed_dim` coordinates, the filter flushes and rebuilds A
//     from the `keep_recent_landmarks` landmarks most recently updated (an LRU), or
//     from `select_active(*this)` if given (e.g. the landmarks within a radius of the
//     vehicle), plus the landmarks the triggering operation needs.
//   * kManual: landmarks join A the same way, but only flush() / set_active_landmarks()
//     ever shrink it.
//   * flush_on_outside_update = true is the paper's behaviour: an update touching B
//     flushes first.
//
// Differences from EkfSlam: PreparedUpdate::PHt is left empty (the n-row P H^T is
// never formed) and apply_update recomputes the gain from P_AA (cheap), so it stays
// right if landmarks joined A in between. covariance() and covariance_columns() are
// const and do not flush: covariance() costs O(n^2 nz) like a flush, so call flush()
// first if the whole matrix is read often. mean() is const but first applies the
// pending theta to the stored x_B (O(n nz), once after each update; logically const):
// in hot loops prefer landmark_mean() / platform_mean(), which never do.

#include <Eigen/Core>
#include <cstddef>
#include <functional>
#include <list>
#include <optional>
#include <unordered_map>
#include <vector>

#include "ekfslam/core/ekf_slam.hpp"

namespace ekfslam {

class CompressedEkfSlam;

enum class ActiveSetPolicy {
  kAutomatic,  ///< flush and rebuild A when it grows past the limits
  kManual,     ///< A only shrinks at flush() / set_active_landmarks()
};

struct CompressedEkfOptions {
  ActiveSetPolicy policy = ActiveSetPolicy::kAutomatic;
  /// Automatic mode: flush when A would hold more landmarks than this.
  std::size_t max_active_landmarks = 40;
  /// Automatic mode: flush when z would have more coordinates than this (joins add
  /// some, a flush resets it to |A|); 0 means 2 (p + 2 max_active_landmarks).
  std::size_t max_compressed_dim = 0;
  /// Automatic mode: landmarks (most recently updated first) that stay in A after a flush.
  std::size_t keep_recent_landmarks = 20;
  /// The paper's behaviour: an update touching a landmark of B flushes first.
  bool flush_on_outside_update = false;
  /// Optional: the landmarks that form A after an automatic flush (called on the
  /// flushed filter, e.g. "within 40 m of the vehicle"); replaces the LRU choice.
  std::function<std::vector<LandmarkId>(const CompressedEkfSlam&)> select_active;
};

struct CompressedEkfStatistics {
  std::size_t flushes = 0;          ///< global steps
  std::size_t local_updates = 0;    ///< updates applied in O(|A|^2 m)
  std::size_t joins = 0;            ///< landmarks of B that joined A without a flush
  std::size_t active_removals = 0;  ///< active landmarks removed without a flush
};

class CompressedEkfSlam {
 public:
  explicit CompressedEkfSlam(Eigen::Index platform_dim, CompressedEkfOptions options = {});

  // ---- The EkfSlam interface -------------------------------------------------------
  void set_platform(const Eigen::VectorXd& mean, const Eigen::MatrixXd& covariance);

  Eigen::Index platform_dim() const { return platform_dim_; }
  Eigen::Index dim() const { return size_; }
  std::size_t landmark_count() const { return slots_.size(); }

  /// The whole mean (a view: valid until the next augment, removal or update).
  /// Applies the pending B correction first (O(n nz) after an update).
  Eigen::VectorBlock<const Eigen::VectorXd> mean() const;
  /// The whole covariance, from the invariants (O(n^2 nz); no flush).
  Eigen::MatrixXd covariance() const;
  Eigen::VectorXd platform_mean() const { return mean_storage_.head(platform_dim_); }
  Eigen::MatrixXd platform_covariance() const {
    return P_AA_.topLeftCorner(platform_dim_, platform_dim_);
  }

  bool has_landmark(LandmarkId id) const { return index_of_id_.contains(id); }
  /// Throws std::out_of_range for an unknown id.
  const LandmarkSlot& landmark(LandmarkId id) const;
  const std::vector<LandmarkSlot>& landmarks() const { return slots_; }
  Eigen::VectorXd landmark_mean(LandmarkId id) const;
  Eigen::MatrixXd landmark_covariance(LandmarkId id) const;
  Eigen::MatrixXd covariance_block(Eigen::Index r, Eigen::Index c, Eigen::Index rows,
                                   Eigen::Index cols) const;
  /// Full columns [c, c+cols) (n x cols) from the invariants: O(n nz cols), no flush.
  Eigen::MatrixXd covariance_columns(Eigen::Index c, Eigen::Index cols) const;
  /// The covariance of any state entries, in the given order (k x k, symmetric), from
  /// the invariants in one go: O(k_B nz^2 + k_B^2 nz + k_A k_B nz) for k_A entries in A
  /// and k_B in B, no flush. E.g. the joint marginal of the pose and the landmarks an
  /// association considers.
  Eigen::MatrixXd covariance_of(const std::vector<Eigen::Index>& indices) const;

  void predict(const Eigen::VectorXd& new_platform_mean, const Eigen::MatrixXd& F,
               const Eigen::MatrixXd& Q);

  /// The new landmark joins A without a flush (automatic mode may flush first if A is
  /// full); blocks of G_x on landmarks of B make those join A first.
  const LandmarkSlot& add_landmark(LandmarkId id, const Eigen::VectorXd& mean,
                                   const std::vector<JacobianBlock>& G_x,
                                   const Eigen::MatrixXd& G_z, const Eigen::MatrixXd& R);
  const LandmarkSlot& add_landmark(LandmarkId id, const Eigen::VectorXd& mean,
                                   const Eigen::MatrixXd& G_platform,
                                   const Eigen::MatrixXd& G_z, const Eigen::MatrixXd& R);

  /// Exact without a flush; O(n^2) move of the stored tail, as in EkfSlam.
  void remove_landmark(LandmarkId id);

  Eigen::MatrixXd innovation_covariance(const LinearizedObservation& observation) const;
  double mahalanobis_squared(const LinearizedObservation& observation) const;

  /// S and the Mahalanobis distance from the invariants (no flush; PHt left empty).
  PreparedUpdate prepare_update(LinearizedObservation observation) const;
  /// Landmarks outside A join it (or, per the options, a flush happens first), then
  /// the update costs O(|A|^2 m + |A| nz m + nz^2 m).
  void apply_update(const PreparedUpdate& prepared,
                    CovarianceUpdateForm form = CovarianceUpdateForm::kStandard);
  double update(LinearizedObservation observation,
                CovarianceUpdateForm form = CovarianceUpdateForm::kStandard);
  std::optional<double> update_gated(LinearizedObservation observation, double gate_probability,
                                     CovarianceUpdateForm form = CovarianceUpdateForm::kStandard);

  /// Overwrites part of the mean; no covariance change.
  void set_mean_entry(Eigen::Index i, double value);

  // ---- Compressed-filter control -------------------------------------------------
  /// The global step, O(n^2 nz). Then in automatic mode A is rebuilt (select_active
  /// or the LRU); in manual mode A keeps its landmarks.
  void flush();
  /// Flushes, then A = the platform and `ids` (unknown ids throw std::out_of_range).
  void set_active_landmarks(const std::vector<LandmarkId>& ids);
  /// A landmark of B joins A without a flush (no-op if already active).
  void activate(LandmarkId id);

  bool is_active(LandmarkId id) const { return member_of_id_.contains(id); }
  std::vector<LandmarkId> active_landmarks() const;
  /// State entries in A (platform and active landmarks).
  Eigen::Index active_dim() const { return na_; }
  /// Number of compressed coordinates z.
  Eigen::Index compressed_dim() const { return nz_; }
  const CompressedEkfStatistics& statistics() const { return stats_; }
  const CompressedEkfOptions& options() const { return options_; }
  void set_options(CompressedEkfOptions options) { options_ = std::move(options); }

 private:
  struct Member {
    LandmarkId id = 0;
    Eigen::Index row = 0;  // first row in P_AA and phi
    Eigen::Index dim = 0;
  };
  struct ActiveEntry {
    Eigen::Index state = 0;  // index in the state
    Eigen::Index row = 0;    // index in P_AA and the rows of phi
  };

  void reserve(Eigen::Index capacity);
  void reserve_compressed(Eigen::Index capacity);
  void check_blocks(const std::vector<JacobianBlock>& blocks, Eigen::Index rows,
                    const char* what) const;
  void check_noise(const LinearizedObservation& observation, const char* what) const;
  double stored(Eigen::Index i, Eigen::Index j) const {
    return i >= j ? cov_storage_(i, j) : cov_storage_(j, i);
  }
  auto Ct() { return Ct_storage_.topLeftCorner(size_, nz_); }
  auto Ct() const { return Ct_storage_.topLeftCorner(size_, nz_); }
  std::vector<ActiveEntry> live_entries() const;
  const LandmarkSlot& slot_at(Eigen::Index state_index) const;
  std::size_t compressed_limit() const;
  void sync_mean() const;
  void join(LandmarkId id);
  void global_step();
  void rebuild(const std::vector<LandmarkId>& must_join);
  bool make_room(std::size_t extra_landmarks, Eigen::Index extra_coordinates,
                 const std::vector<LandmarkId>& must_join);
  void touch(LandmarkId id);

  CompressedEkfOptions options_;
  CompressedEkfStatistics stats_;
  Eigen::Index platform_dim_;
  Eigen::Index size_;
  // State storage laid out as EkfSlam's (same offsets). Entries of A hold the exact
  // mean; entries of B the stored x_B. The covariance keeps its lower triangle; its
  // B x B part is P_BB(stored), its rows and columns of A are stale until a flush.
  mutable Eigen::VectorXd mean_storage_;
  Eigen::MatrixXd cov_storage_;
  std::vector<LandmarkSlot> slots_;
  std::unordered_map<LandmarkId, std::size_t> index_of_id_;

  // Active rows: the platform [0, p), then members_ (each a contiguous row block).
  Eigen::Index na_;
  std::vector<Member> members_;
  std::unordered_map<LandmarkId, std::size_t> member_of_id_;
  std::vector<Eigen::Index> row_of_state_;  // -1 for B
  Eigen::MatrixXd P_AA_;  // na x na, exact
  // Compressed coordinates.
  Eigen::Index nz_;
  Eigen::MatrixXd phi_;   // na x nz
  Eigen::MatrixXd psi_;   // nz x nz, symmetric
  mutable Eigen::VectorXd theta_;
  mutable bool theta_pending_ = false;
  // Ct = C^T (n x nz) in a buffer with spare capacity; its rows of A are zero, so
  // products with it only ever touch B.
  Eigen::MatrixXd Ct_storage_;

  // Landmarks by recency of update, most recent first (automatic rebuild).
  std::list<LandmarkId> recent_;
  std::unordered_map<LandmarkId, std::list<LandmarkId>::iterator> recent_pos_;
};

}  // namespace ekfslam
