#include "ekfslam/io/landmark_map_io.hpp"

#include <fmt/format.h>

#include <cerrno>
#include <cstring>
#include <charconv>
#include <cmath>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>

namespace ekfslam {
namespace {

constexpr const char* kAxes[] = {"x", "y", "z", "w"};

Eigen::Index common_dim(const std::vector<LandmarkRecord>& records, bool* with_truth) {
  const Eigen::Index dim = records.empty() ? 2 : records.front().mean.size();
  *with_truth = !records.empty() && records.front().truth.has_value();
  if (dim < 1 || dim > 4) {
    throw std::invalid_argument(fmt::format("landmark map: dimension {} is not 1 to 4", dim));
  }
  for (const auto& r : records) {
    if (r.mean.size() != dim || r.covariance.rows() != dim || r.covariance.cols() != dim ||
        r.truth.has_value() != *with_truth || (r.truth && r.truth->size() != dim)) {
      throw std::invalid_argument(
          fmt::format("landmark map: landmark {} does not match the map's {}-dim layout", r.id, dim));
    }
  }
  return dim;
}

std::ofstream open_for_writing(const std::filesystem::path& file) {
  std::ofstream out(file);
  if (!out) {
    throw std::runtime_error(fmt::format("cannot write '{}': {}", file.string(), std::strerror(errno)));
  }
  return out;
}

}  // namespace

void write_landmarks_csv(const std::filesystem::path& file, const std::vector<LandmarkRecord>& records) {
  bool with_truth = false;
  const Eigen::Index dim = common_dim(records, &with_truth);
  std::ofstream out = open_for_writing(file);
  out << "id";
  for (Eigen::Index i = 0; i < dim; ++i) out << ',' << kAxes[i];
  for (Eigen::Index i = 0; i < dim; ++i) {
    for (Eigen::Index j = i; j < dim; ++j) out << ",cov_" << kAxes[i] << kAxes[j];
  }
  if (with_truth) {
    for (Eigen::Index i = 0; i < dim; ++i) out << ",true_" << kAxes[i];
  }
  out << '\n';
  for (const auto& r : records) {
    out << r.id;
    for (Eigen::Index i = 0; i < dim; ++i) out << fmt::format(",{:.9g}", r.mean(i));
    for (Eigen::Index i = 0; i < dim; ++i) {
      for (Eigen::Index j = i; j < dim; ++j) out << fmt::format(",{:.9g}", r.covariance(i, j));
    }
    if (with_truth) {
      for (Eigen::Index i = 0; i < dim; ++i) out << fmt::format(",{:.9g}", (*r.truth)(i));
    }
    out << '\n';
  }
  if (!out) throw std::runtime_error(fmt::format("error while writing '{}'", file.string()));
}

std::vector<LandmarkRecord> read_landmarks_csv(const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) {
    throw std::runtime_error(fmt::format("cannot open '{}': {}", file.string(), std::strerror(errno)));
  }
  auto fail = [&](std::size_t line, const std::string& what) {
    return std::runtime_error(fmt::format("{}:{}: {}", file.string(), line, what));
  };
  std::string header;
  if (!std::getline(in, header)) throw fail(1, "empty file, expected a header line");
  std::vector<std::string> columns;
  {
    std::stringstream ss(header);
    for (std::string c; std::getline(ss, c, ',');) columns.push_back(c);
  }
  Eigen::Index dim = 0;
  while (dim < 4 && static_cast<std::size_t>(dim + 1) < columns.size() &&
         columns[static_cast<std::size_t>(dim + 1)] == kAxes[dim]) {
    ++dim;
  }
  const std::size_t cov_count = static_cast<std::size_t>(dim * (dim + 1) / 2);
  const std::size_t base = 1 + static_cast<std::size_t>(dim) + cov_count;
  if (columns.empty() || columns[0] != "id" || dim == 0 ||
      (columns.size() != base && columns.size() != base + static_cast<std::size_t>(dim))) {
    throw fail(1, "not a landmark CSV header (expected id,x,y,...,cov_xx,...)");
  }
  const bool with_truth = columns.size() != base;
  std::vector<LandmarkRecord> records;
  std::string line;
  for (std::size_t number = 2; std::getline(in, line); ++number) {
    if (line.empty()) continue;
    std::vector<double> values;
    std::stringstream ss(line);
    for (std::string field; std::getline(ss, field, ',');) {
      double v = 0.0;
      const auto [ptr, ec] = std::from_chars(field.data(), field.data() + field.size(), v);
      if (ec != std::errc() || ptr != field.data() + field.size() || !std::isfinite(v)) {
        throw fail(number, fmt::format("'{}' is not a finite number", field));
      }
      values.push_back(v);
    }
    if (values.size() != columns.size()) {
      throw fail(number, fmt::format("{} fields, the header has {}", values.size(), columns.size()));
    }
    LandmarkRecord r;
    r.id = static_cast<std::int64_t>(values[0]);
    r.mean = Eigen::Map<Eigen::VectorXd>(values.data() + 1, dim);
    r.covariance.resize(dim, dim);
    std::size_t k = 1 + static_cast<std::size_t>(dim);
    for (Eigen::Index i = 0; i < dim; ++i) {
      for (Eigen::Index j = i; j < dim; ++j) r.covariance(i, j) = r.covariance(j, i) = values[k++];
    }
    if (with_truth) r.truth = Eigen::Map<Eigen::VectorXd>(values.data() + base, dim);
    records.push_back(std::move(r));
  }
  return records;
}

void write_landmarks_ply(const std::filesystem::path& file, const std::vector<LandmarkRecord>& records) {
  bool with_truth = false;
  const Eigen::Index dim = common_dim(records, &with_truth);
  std::ofstream out = open_for_writing(file);
  out << "ply\nformat ascii 1.0\ncomment ekfslam landmark map\n"
      << "element vertex " << records.size() << "\nproperty double x\nproperty double y\n"
      << "property double z\nproperty int id\nend_header\n";
  for (const auto& r : records) {
    const double z = dim >= 3 ? r.mean(2) : 0.0;
    out << fmt::format("{:.9g} {:.9g} {:.9g} {}\n", r.mean(0), dim >= 2 ? r.mean(1) : 0.0, z, r.id);
  }
  if (!out) throw std::runtime_error(fmt::format("error while writing '{}'", file.string()));
}

}  // namespace ekfslam
