#include "ekfslam/io/data_file_reader.hpp"

#include <fmt/format.h>

#include <charconv>
#include <cmath>
#include <stdexcept>
#include <system_error>

namespace ekfslam {
namespace {

bool is_blank(char c) { return c == ' ' || c == '\t' || c == '\v' || c == '\f'; }

void split_on_whitespace(std::string_view line, std::vector<std::string_view>& fields) {
  fields.clear();
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && is_blank(line[i])) ++i;
    const std::size_t start = i;
    while (i < line.size() && !is_blank(line[i])) ++i;
    if (i > start) fields.push_back(line.substr(start, i - start));
  }
}

}  // namespace

DataFileReader::DataFileReader(const std::filesystem::path& file) : file_(file), stream_(file) {
  std::error_code error;
  if (!stream_ || std::filesystem::is_directory(file, error)) {
    throw std::runtime_error(fmt::format("{}: cannot open file", file.string()));
  }
}

bool DataFileReader::next_row() {
  while (std::getline(stream_, buffer_)) {
    ++line_number_;
    if (!buffer_.empty() && buffer_.back() == '\r') buffer_.pop_back();
    split_on_whitespace(buffer_, fields_);
    if (fields_.empty() || fields_.front().front() == '#') continue;
    ++rows_read_;
    return true;
  }
  if (stream_.bad()) {
    throw std::runtime_error(fmt::format("{}:{}: read error", file_.string(), line_number_ + 1));
  }
  fields_.clear();
  return false;
}

void DataFileReader::require_field_count(std::size_t expected, std::string_view layout) const {
  if (fields_.size() != expected) {
    fail(fmt::format("expected {} fields ({}), found {}", expected, layout, fields_.size()));
  }
}

double DataFileReader::number(std::size_t index, std::string_view name) const {
  if (index >= fields_.size()) fail(fmt::format("column {} ({}) is missing", index + 1, name));
  const std::string_view field = fields_[index];
  std::string_view digits = field;
  if (!digits.empty() && digits.front() == '+') digits.remove_prefix(1);  // from_chars refuses '+'
  double value = 0.0;
  const auto [end, error] = std::from_chars(digits.data(), digits.data() + digits.size(), value);
  if (error == std::errc::result_out_of_range) {
    fail(fmt::format("column {} ({}): '{}' is out of the range of a double", index + 1, name, field));
  }
  if (error != std::errc{} || end != digits.data() + digits.size() || digits.empty()) {
    fail(fmt::format("column {} ({}): '{}' is not a number", index + 1, name, field));
  }
  if (!std::isfinite(value)) {
    fail(fmt::format("column {} ({}): non-finite value '{}'", index + 1, name, field));
  }
  return value;
}

std::int64_t DataFileReader::integer(std::size_t index, std::string_view name) const {
  if (index >= fields_.size()) fail(fmt::format("column {} ({}) is missing", index + 1, name));
  const std::string_view field = fields_[index];
  std::string_view digits = field;
  if (!digits.empty() && digits.front() == '+') digits.remove_prefix(1);
  std::int64_t value = 0;
  const auto [end, error] = std::from_chars(digits.data(), digits.data() + digits.size(), value);
  if (error != std::errc{} || end != digits.data() + digits.size() || digits.empty()) {
    fail(fmt::format("column {} ({}): '{}' is not an integer", index + 1, name, field));
  }
  return value;
}

void DataFileReader::require_not_before(double time, double previous, std::string_view what) const {
  if (time < previous) {
    fail(fmt::format("{} {:.6f} goes backwards (previous {:.6f})", what, time, previous));
  }
}

void DataFileReader::fail(std::string_view what) const {
  throw std::runtime_error(
      fmt::format("{}:{}: {}", file_.string(), line_number_ == 0 ? 1 : line_number_, what));
}

void DataFileReader::fail_empty(std::string_view what) const {
  if (line_number_ == 0) {
    throw std::runtime_error(fmt::format("{}:1: empty file: no {}", file_.string(), what));
  }
  throw std::runtime_error(fmt::format("{}:{}: no {} in {} line(s) (only comments and blank lines)",
                                       file_.string(), line_number_, what, line_number_));
}

}  // namespace ekfslam
