#pragma once
// Line-by-line reading of whitespace-separated numeric data files (MRCLAM .dat,
// Victoria Park .txt), with the project's error convention: every problem is a
// std::runtime_error whose message is "<file>:<line>: <what is wrong>" (1-based line;
// "<file>: cannot open file" when the file cannot be opened).
//
// Accepted: blank lines and lines whose first non-blank character is '#' (skipped,
// but counted), CRLF line ends, a last line without a newline. Fields are separated
// by spaces and tabs. A number must fill its whole field and be finite ("nan", "inf",
// "1e999" are rejected); an integer field must hold a plain integer ("14", not "14.0").

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>
#include <vector>

namespace ekfslam {

class DataFileReader {
 public:
  /// Opens `file`; throws std::runtime_error "<file>: cannot open file" if it cannot.
  explicit DataFileReader(const std::filesystem::path& file);

  /// Advances to the next data line (skipping blank and comment lines) and splits it
  /// into fields; false at the end of the file.
  bool next_row();

  /// Fields of the current data line.
  const std::vector<std::string_view>& fields() const { return fields_; }
  std::size_t field_count() const { return fields_.size(); }
  /// 1-based number of the current line (0 before the first line).
  std::size_t line_number() const { return line_number_; }
  /// Data lines read so far, including the current one.
  std::size_t rows_read() const { return rows_read_; }
  const std::filesystem::path& file() const { return file_; }

  /// Throws unless the current line has exactly `expected` fields; `layout` names them.
  void require_field_count(std::size_t expected, std::string_view layout) const;

  /// Field `index` (0-based) as a finite double; `name` is used in the error
  /// ("column <index+1> (<name>): ...").
  double number(std::size_t index, std::string_view name) const;
  /// Field `index` as a base-10 integer.
  std::int64_t integer(std::size_t index, std::string_view name) const;

  /// Throws if `time` is before `previous` (equal times are accepted).
  void require_not_before(double time, double previous, std::string_view what = "timestamp") const;

  /// Throws "<file>:<line>: <what>" for the current line.
  [[noreturn]] void fail(std::string_view what) const;

  /// For a file that held no data row: "empty file: no <what>" at line 1, or "no <what>
  /// in N line(s) (only comments and blank lines)" at the last line.
  [[noreturn]] void fail_empty(std::string_view what) const;

 private:
  std::filesystem::path file_;
  std::ifstream stream_;
  std::string buffer_;
  std::vector<std::string_view> fields_;
  std::size_t line_number_ = 0;
  std::size_t rows_read_ = 0;
};

}  // namespace ekfslam
