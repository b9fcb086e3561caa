// The line reader under the MRCLAM and Victoria Park readers.

#include "ekfslam/io/data_file_reader.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <random>
#include <stdexcept>
#include <string>

namespace ekfslam {
namespace {

namespace fs = std::filesystem;

fs::path write_temp(const std::string& name, const std::string& contents) {
  const fs::path dir = fs::temp_directory_path() /
                       ("ekfslam_data_file_reader_" + std::to_string(std::random_device{}()));
  fs::create_directories(dir);
  const fs::path file = dir / name;
  std::ofstream(file, std::ios::binary) << contents;
  return file;
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::runtime_error& error) {
    return error.what();
  }
  return "(no error)";
}

TEST(DataFileReader, SkipsCommentsAndBlanksAndCountsLines) {
  const fs::path file = write_temp("rows.dat", "# header\n\n  \t \r\n1 2\t3\r\n   # indented comment\n-4 +5 6e1");
  DataFileReader reader(file);
  ASSERT_TRUE(reader.next_row());
  EXPECT_EQ(reader.line_number(), 4u);
  EXPECT_EQ(reader.field_count(), 3u);
  EXPECT_EQ(reader.integer(0, "a"), 1);
  EXPECT_EQ(reader.number(2, "c"), 3.0);
  ASSERT_TRUE(reader.next_row());
  EXPECT_EQ(reader.line_number(), 6u);
  EXPECT_EQ(reader.integer(0, "a"), -4);
  EXPECT_EQ(reader.integer(1, "b"), 5);
  EXPECT_EQ(reader.number(2, "c"), 60.0);
  EXPECT_EQ(reader.rows_read(), 2u);
  EXPECT_FALSE(reader.next_row());
  EXPECT_FALSE(reader.next_row());
  fs::remove_all(file.parent_path());
}

TEST(DataFileReader, ErrorsNameFileLineAndColumn) {
  const fs::path file = write_temp("bad.dat", "# header\n1 2.5 99999999999999999999 x\n");
  DataFileReader reader(file);
  ASSERT_TRUE(reader.next_row());
  const std::string at = file.string() + ":2: ";
  EXPECT_EQ(error_of([&] { reader.integer(1, "count"); }), at + "column 2 (count): '2.5' is not an integer");
  EXPECT_EQ(error_of([&] { reader.integer(2, "count"); }),
            at + "column 3 (count): '99999999999999999999' is not an integer");
  EXPECT_EQ(error_of([&] { reader.number(3, "x"); }), at + "column 4 (x): 'x' is not a number");
  EXPECT_EQ(error_of([&] { reader.number(4, "y"); }), at + "column 5 (y) is missing");
  EXPECT_EQ(error_of([&] { reader.require_field_count(3, "a b c"); }),
            at + "expected 3 fields (a b c), found 4");
  EXPECT_EQ(error_of([&] { reader.require_not_before(1.0, 2.0); }),
            at + "timestamp 1.000000 goes backwards (previous 2.000000)");
  EXPECT_NO_THROW(reader.require_not_before(2.0, 2.0));
  EXPECT_FALSE(reader.next_row());
  EXPECT_EQ(error_of([&] { reader.fail_empty("rows"); }),
            file.string() + ":2: no rows in 2 line(s) (only comments and blank lines)");
  // A folder is not a file.
  EXPECT_EQ(error_of([&] { DataFileReader folder(file.parent_path()); }),
            file.parent_path().string() + ": cannot open file");
  fs::remove_all(file.parent_path());
}

}  // namespace
}  // namespace ekfslam
