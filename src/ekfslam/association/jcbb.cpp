#include "ekfslam/association/jcbb.hpp"

#include <algorithm>
#include <cmath>
#include <unordered_map>

namespace ekfslam::association {

using Eigen::Index;
using Eigen::MatrixXd;
using Eigen::VectorXd;

namespace {

class JcbbSearch {
 public:
  JcbbSearch(const EkfSlam& filter, const CompatibilityTable& table, const JcbbOptions& options)
      : filter_(filter), table_(table), options_(options) {
    Index total_dim = 0;
    std::unordered_map<LandmarkId, int> dense;
    for (std::size_t i = 0; i < table.reading_count(); ++i) {
      const auto& list = table.candidates[i];
      if (list.empty()) continue;
      order_.push_back(i);
      Index max_dim = 0;
      for (const Candidate& c : list) {
        max_dim = std::max(max_dim, c.observation.size());
        max_m_ = std::max(max_m_, c.observation.size());
        dense.emplace(c.landmark, static_cast<int>(dense.size()));
      }
      total_dim += max_dim;
    }
    // Fewest candidates first: the least ambiguous readings pin the hypothesis down
    // before the ambiguous ones are tried against it.
    std::stable_sort(order_.begin(), order_.end(), [&](std::size_t a, std::size_t b) {
      return table.candidates[a].size() < table.candidates[b].size();
    });
    first_flat_.assign(table.reading_count(), 0);
    for (std::size_t i = 0; i < table.reading_count(); ++i) {
      first_flat_[i] = flat_count_;
      for (const Candidate& c : table.candidates[i]) {
        landmark_of_flat_.push_back(dense.at(c.landmark));
        ++flat_count_;
      }
    }
    if (flat_count_ <= kMaxCachedCandidates) cache_.resize(flat_count_ * flat_count_);
    used_.assign(dense.size(), 0);
    L_ = MatrixXd::Zero(total_dim, total_dim);
    w_ = VectorXd::Zero(total_dim);
    Y_ = MatrixXd::Zero(total_dim, max_m_);
    D_ = MatrixXd::Zero(max_m_, max_m_);
    u_ = VectorXd::Zero(max_m_);
    gate_of_dof_.assign(static_cast<std::size_t>(total_dim + 1), 0.0);
    for (Index dof = 1; dof <= total_dim; ++dof) {
      gate_of_dof_[static_cast<std::size_t>(dof)] = chi_square_gate(options.joint_probability, dof);
    }
    choice_.assign(table.reading_count(), -1);
    alive_.assign(order_.size() + 1, std::vector<char>(flat_count_, 1));
  }

  Association run() {
    recurse(0);
    Association a = empty_association(table_);
    a.nodes = nodes_;
    a.complete = !aborted_;
    for (std::size_t i = 0; i < best_choice_.size(); ++i) {
      const int c = best_choice_[i];
      if (c < 0) continue;
      a.candidate_of_reading[i] = c;
      a.landmark_of_reading[i] = table_.candidates[i][static_cast<std::size_t>(c)].landmark;
      ++a.pairings;
    }
    a.distance_squared = best_pairings_ > 0 ? best_d2_ : 0.0;
    return a;
  }

 private:
  static constexpr std::size_t kMaxCachedCandidates = 512;

  struct Paired {
    std::size_t reading;
    std::size_t flat;
    Index offset;
    double previous_d2;
  };

  const Candidate& candidate(std::size_t reading, std::size_t c) const {
    return table_.candidates[reading][c];
  }

  bool can_improve(int max_pairings, double d2_lower_bound) const {
    return max_pairings > best_pairings_ ||
           (max_pairings == best_pairings_ && d2_lower_bound < best_d2_);
  }

  bool should_stop() {
    if (!aborted_ && options_.max_nodes > 0 && nodes_ >= options_.max_nodes &&
        best_pairings_ >= 0) {
      aborted_ = true;
    }
    return aborted_;
  }

  // H_old P H_new^T, cached per pair of candidates.
  const MatrixXd& cross(std::size_t old_flat, const Candidate& old_c, std::size_t flat,
                        const Candidate& c) {
    if (cache_.empty()) {
      scratch_ = cross_covariance(filter_, old_c.observation, c.observation);
      return scratch_;
    }
    MatrixXd& slot = cache_[old_flat * flat_count_ + flat];
    if (slot.size() == 0) slot = cross_covariance(filter_, old_c.observation, c.observation);
    return slot;
  }

  // The joint test of the current hypothesis plus candidate c of `reading`, O(M^2 m).
  // Leaves Y_, D_ (the new pairing's Cholesky block, lower) and u_ (its whitened
  // innovation) for commit(). Returns the joint distance, or a negative value if the
  // test fails.
  double evaluate(std::size_t reading, std::size_t c) {
    const Candidate& cand = candidate(reading, c);
    const std::size_t flat = first_flat_[reading] + c;
    const Index m = cand.observation.size();
    auto Y = Y_.topLeftCorner(M_, m);
    for (const Paired& p : stack_) {
      const Candidate& old_c = candidate(p.reading, static_cast<std::size_t>(choice_[p.reading]));
      const MatrixXd& C = cross(p.flat, old_c, flat, cand);
      Y.middleRows(p.offset, C.rows()) = C;
    }
    auto D = D_.topLeftCorner(m, m);
    auto u = u_.head(m);
    D = cand.S;
    u = cand.observation.innovation;
    if (M_ > 0) {
      L_.topLeftCorner(M_, M_).triangularView<Eigen::Lower>().solveInPlace(Y);
      D.noalias() -= Y.transpose() * Y;
      u.noalias() -= Y.transpose() * w_.head(M_);
    }
    // In-place Cholesky of the m x m Schur complement (m is tiny), then L_n^-1 u.
    for (Index j = 0; j < m; ++j) {
      double diagonal = D(j, j);
      for (Index k = 0; k < j; ++k) diagonal -= D(j, k) * D(j, k);
      if (!(diagonal > 0.0)) return -1.0;
      D(j, j) = std::sqrt(diagonal);
      for (Index i = j + 1; i < m; ++i) {
        double value = D(i, j);
        for (Index k = 0; k < j; ++k) value -= D(i, k) * D(j, k);
        D(i, j) = value / D(j, j);
      }
    }
    double d2 = d2_;
    for (Index i = 0; i < m; ++i) {
      double value = u(i);
      for (Index k = 0; k < i; ++k) value -= D(i, k) * u(k);
      u(i) = value / D(i, i);
      d2 += u(i) * u(i);
    }
    if (!(d2 <= gate_of_dof_[static_cast<std::size_t>(M_ + m)])) return -1.0;
    return d2;
  }

  // Grows the hypothesis by the candidate evaluate() just passed.
  void commit(std::size_t reading, std::size_t c, double d2) {
    const std::size_t flat = first_flat_[reading] + c;
    const Index m = candidate(reading, c).observation.size();
    L_.block(M_, 0, m, M_) = Y_.topLeftCorner(M_, m).transpose();
    L_.block(M_, M_, m, m) = D_.topLeftCorner(m, m).triangularView<Eigen::Lower>();
    w_.segment(M_, m) = u_.head(m);
    stack_.push_back({reading, flat, M_, d2_});
    choice_[reading] = static_cast<int>(c);
    used_[static_cast<std::size_t>(landmark_of_flat_[flat])] = 1;
    M_ += m;
    d2_ = d2;
    ++pairings_;
  }

  void pop() {
    const Paired p = stack_.back();
    stack_.pop_back();
    used_[static_cast<std::size_t>(landmark_of_flat_[p.flat])] = 0;
    choice_[p.reading] = -1;
    M_ = p.offset;
    d2_ = p.previous_d2;
    --pairings_;
  }

  bool free(std::size_t flat) const {
    return !used_[static_cast<std::size_t>(landmark_of_flat_[flat])];
  }

  // Readings at positions [from, end) with a candidate still alive and free.
  int pairable_from(std::size_t from, const std::vector<char>& alive) const {
    int count = 0;
    for (std::size_t q = from; q < order_.size(); ++q) {
      const std::size_t r = order_[q];
      const std::size_t begin = first_flat_[r];
      const std::size_t end = begin + table_.candidates[r].size();
      for (std::size_t f = begin; f < end; ++f) {
        if (alive[f] && free(f)) {
          ++count;
          break;
        }
      }
    }
    return count;
  }

  void recurse(std::size_t k) {
    ++nodes_;
    if (k == order_.size()) {
      if (can_improve(pairings_, d2_)) {
        best_pairings_ = pairings_;
        best_d2_ = d2_;
        best_choice_ = choice_;
      }
      return;
    }
    // alive_[k] starts as the parent's set; the look-ahead strikes the pairings of
    // the remaining readings that fail the joint test against this hypothesis.
    std::vector<char>& alive = alive_[k];
    if (k > 0) alive = alive_[k - 1];
    const bool look_ahead = options_.look_ahead && best_pairings_ >= 0 &&
                            best_pairings_ < static_cast<int>(order_.size());
    if (look_ahead) {
      for (std::size_t q = k; q < order_.size(); ++q) {
        const std::size_t r = order_[q];
        for (std::size_t c = 0; c < table_.candidates[r].size(); ++c) {
          const std::size_t f = first_flat_[r] + c;
          if (alive[f] && free(f) && evaluate(r, c) < 0.0) alive[f] = 0;
        }
      }
      if (!can_improve(pairings_ + pairable_from(k, alive), d2_)) return;
    }
    const std::size_t reading = order_[k];
    const int left_after =
        look_ahead ? pairable_from(k + 1, alive) : static_cast<int>(order_.size() - k - 1);
    const auto& list = table_.candidates[reading];
    for (std::size_t c = 0; c < list.size(); ++c) {
      if (should_stop()) return;
      if (!can_improve(pairings_ + 1 + left_after, d2_)) break;
      const std::size_t flat = first_flat_[reading] + c;
      if (!alive[flat] || !free(flat)) continue;
      const double d2 = evaluate(reading, c);
      if (d2 < 0.0) continue;
      commit(reading, c, d2);
      // Bound with the child's own count: committing may have used up a landmark
      // another reading needed.
      if (can_improve(pairings_ + pairable_from(k + 1, alive), d2_)) recurse(k + 1);
      pop();
    }
    if (should_stop()) return;
    // The reading left unpaired: as in the paper, only if that could still add
    // pairings, unless ties are to be searched for a lower distance too.
    const bool worth_it = options_.exhaustive_ties ? can_improve(pairings_ + left_after, d2_)
                                                   : pairings_ + left_after > best_pairings_;
    if (worth_it) recurse(k + 1);
  }

  const EkfSlam& filter_;
  const CompatibilityTable& table_;
  JcbbOptions options_;
  std::vector<std::size_t> order_;
  std::vector<std::size_t> first_flat_;
  std::vector<int> landmark_of_flat_;
  std::size_t flat_count_ = 0;
  Index max_m_ = 0;
  std::vector<MatrixXd> cache_;
  MatrixXd scratch_;
  std::vector<char> used_;
  std::vector<double> gate_of_dof_;
  std::vector<std::vector<char>> alive_;  // per depth
  // The hypothesis being explored: L_ and w_ rows [0, M_).
  std::vector<int> choice_;
  std::vector<Paired> stack_;
  MatrixXd L_;
  VectorXd w_;
  MatrixXd Y_, D_;
  VectorXd u_;
  Index M_ = 0;
  double d2_ = 0.0;
  int pairings_ = 0;
  // The best leaf so far.
  std::vector<int> best_choice_;
  int best_pairings_ = -1;
  double best_d2_ = 0.0;
  std::size_t nodes_ = 0;
  bool aborted_ = false;
};

}  // namespace

Association joint_compatibility_branch_and_bound(const EkfSlam& filter,
                                                 const CompatibilityTable& table,
                                                 const JcbbOptions& options) {
  JcbbSearch search(filter, table, options);
  return search.run();
}

}  // namespace ekfslam::association
