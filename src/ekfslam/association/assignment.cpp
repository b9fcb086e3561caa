#include "ekfslam/association/assignment.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>

namespace ekfslam::association {

using Eigen::Index;

namespace {

// rows <= cols. The shortest-augmenting-path form with row and column potentials
// (u, v): one Dijkstra-like pass per row, O(rows^2 cols) in all. Index 0 of the
// column arrays is a virtual column holding the row being inserted.
std::vector<int> solve_wide(const Eigen::MatrixXd& a) {
  const Index n = a.rows();
  const Index m = a.cols();
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> u(static_cast<std::size_t>(n + 1), 0.0);
  std::vector<double> v(static_cast<std::size_t>(m + 1), 0.0);
  std::vector<Index> row_of_col(static_cast<std::size_t>(m + 1), 0);  // 1-based row, 0 = free
  std::vector<Index> way(static_cast<std::size_t>(m + 1), 0);
  for (Index i = 1; i <= n; ++i) {
    row_of_col[0] = i;
    Index j0 = 0;
    std::vector<double> minv(static_cast<std::size_t>(m + 1), inf);
    std::vector<char> used(static_cast<std::size_t>(m + 1), 0);
    do {
      used[static_cast<std::size_t>(j0)] = 1;
      const Index i0 = row_of_col[static_cast<std::size_t>(j0)];
      double delta = inf;
      Index j1 = 0;
      for (Index j = 1; j <= m; ++j) {
        const auto ju = static_cast<std::size_t>(j);
        if (used[ju]) continue;
        const double cur = a(i0 - 1, j - 1) - u[static_cast<std::size_t>(i0)] - v[ju];
        if (cur < minv[ju]) {
          minv[ju] = cur;
          way[ju] = j0;
        }
        if (minv[ju] < delta) {
          delta = minv[ju];
          j1 = j;
        }
      }
      for (Index j = 0; j <= m; ++j) {
        const auto ju = static_cast<std::size_t>(j);
        if (used[ju]) {
          u[static_cast<std::size_t>(row_of_col[ju])] += delta;
          v[ju] -= delta;
        } else {
          minv[ju] -= delta;
        }
      }
      j0 = j1;
    } while (row_of_col[static_cast<std::size_t>(j0)] != 0);
    do {  // augment along the path
      const Index j1 = way[static_cast<std::size_t>(j0)];
      row_of_col[static_cast<std::size_t>(j0)] = row_of_col[static_cast<std::size_t>(j1)];
      j0 = j1;
    } while (j0 != 0);
  }
  std::vector<int> col_of_row(static_cast<std::size_t>(n), -1);
  for (Index j = 1; j <= m; ++j) {
    const Index r = row_of_col[static_cast<std::size_t>(j)];
    if (r > 0) col_of_row[static_cast<std::size_t>(r - 1)] = static_cast<int>(j - 1);
  }
  return col_of_row;
}

}  // namespace

std::vector<int> solve_assignment(const Eigen::MatrixXd& cost) {
  if (!cost.allFinite()) throw std::invalid_argument("solve_assignment: costs must be finite");
  if (cost.rows() == 0) return {};
  if (cost.cols() == 0) return std::vector<int>(static_cast<std::size_t>(cost.rows()), -1);
  if (cost.rows() <= cost.cols()) return solve_wide(cost);
  const std::vector<int> row_of_col = solve_wide(cost.transpose());
  std::vector<int> col_of_row(static_cast<std::size_t>(cost.rows()), -1);
  for (std::size_t c = 0; c < row_of_col.size(); ++c) {
    col_of_row[static_cast<std::size_t>(row_of_col[c])] = static_cast<int>(c);
  }
  return col_of_row;
}

}  // namespace ekfslam::association
