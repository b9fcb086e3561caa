#include "ekfslam/association/nearest_neighbour.hpp"

#include <algorithm>
#include <unordered_map>
#include <unordered_set>

#include "ekfslam/association/assignment.hpp"

namespace ekfslam::association {

namespace {

void pair(Association& a, const CompatibilityTable& table, std::size_t reading, int candidate) {
  const Candidate& c = table.candidates[reading][static_cast<std::size_t>(candidate)];
  a.landmark_of_reading[reading] = c.landmark;
  a.candidate_of_reading[reading] = candidate;
  a.distance_squared += c.distance_squared;
  ++a.pairings;
}

}  // namespace

Association nearest_neighbour(const CompatibilityTable& table, bool one_to_one) {
  Association a = empty_association(table);
  if (!one_to_one) {
    for (std::size_t i = 0; i < table.reading_count(); ++i) {
      if (table.has_candidate(i)) pair(a, table, i, 0);
    }
    return a;
  }
  struct Pair {
    double d2;
    std::size_t reading;
    int candidate;
  };
  std::vector<Pair> pairs;
  for (std::size_t i = 0; i < table.reading_count(); ++i) {
    for (std::size_t c = 0; c < table.candidates[i].size(); ++c) {
      pairs.push_back({table.candidates[i][c].distance_squared, i, static_cast<int>(c)});
    }
  }
  std::stable_sort(pairs.begin(), pairs.end(),
                   [](const Pair& x, const Pair& y) { return x.d2 < y.d2; });
  std::unordered_set<LandmarkId> taken;
  for (const Pair& p : pairs) {
    if (a.candidate_of_reading[p.reading] >= 0) continue;
    const LandmarkId id =
        table.candidates[p.reading][static_cast<std::size_t>(p.candidate)].landmark;
    if (!taken.insert(id).second) continue;
    pair(a, table, p.reading, p.candidate);
  }
  return a;
}

Association global_nearest_neighbour(const CompatibilityTable& table) {
  Association a = empty_association(table);
  std::vector<std::size_t> rows;
  std::unordered_map<LandmarkId, Eigen::Index> column_of;
  std::vector<LandmarkId> landmark_of_column;
  double max_gate = 0.0;
  std::vector<double> gate_of_row;
  for (std::size_t i = 0; i < table.reading_count(); ++i) {
    if (!table.has_candidate(i)) continue;
    rows.push_back(i);
    const double gate =
        chi_square_gate(table.gate_probability, table.candidates[i].front().observation.size());
    gate_of_row.push_back(gate);
    max_gate = std::max(max_gate, gate);
    for (const Candidate& c : table.candidates[i]) {
      if (column_of.emplace(c.landmark, static_cast<Eigen::Index>(landmark_of_column.size()))
              .second) {
        landmark_of_column.push_back(c.landmark);
      }
    }
  }
  if (rows.empty()) return a;
  const auto r = static_cast<Eigen::Index>(rows.size());
  const auto l = static_cast<Eigen::Index>(landmark_of_column.size());
  // Columns: the landmarks, then one "unpaired" column per row. A forbidden cell
  // costs more than leaving every row unpaired, so it is never chosen.
  const double forbidden = 2.0 * (static_cast<double>(r) + 1.0) * (max_gate + 1.0);
  Eigen::MatrixXd cost = Eigen::MatrixXd::Constant(r, l + r, forbidden);
  for (Eigen::Index k = 0; k < r; ++k) {
    const auto ku = static_cast<std::size_t>(k);
    for (const Candidate& c : table.candidates[rows[ku]]) {
      cost(k, column_of.at(c.landmark)) = c.distance_squared;
    }
    cost(k, l + k) = gate_of_row[ku];
  }
  const std::vector<int> column = solve_assignment(cost);
  for (Eigen::Index k = 0; k < r; ++k) {
    const auto ku = static_cast<std::size_t>(k);
    const int col = column[ku];
    if (col < 0 || col >= l) continue;
    const LandmarkId id = landmark_of_column[static_cast<std::size_t>(col)];
    const auto& list = table.candidates[rows[ku]];
    const auto it = std::find_if(list.begin(), list.end(),
                                 [id](const Candidate& c) { return c.landmark == id; });
    if (it == list.end()) continue;  // a forbidden cell; cannot be optimal, but be safe
    pair(a, table, rows[ku], static_cast<int>(it - list.begin()));
  }
  return a;
}

}  // namespace ekfslam::association
