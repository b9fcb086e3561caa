#pragma once
// Helpers shared by the GoogleTest suites (header only; include from tests only).

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <stdexcept>
#include <string>
#include <system_error>

namespace ekfslam::testing {

/// $EKFSLAM_DATASETS if set, else the build's EKFSLAM_DATASETS_DIR (../shared/datasets).
inline std::filesystem::path datasets_dir() {
  if (const char* from_environment = std::getenv("EKFSLAM_DATASETS")) return from_environment;
  return EKFSLAM_DATASETS_DIR;
}

/// A file or folder of the shared data sets; throws (the test fails, never skips) when
/// it is missing.
inline std::filesystem::path dataset_path(const std::filesystem::path& relative) {
  const std::filesystem::path path = datasets_dir() / relative;
  if (!std::filesystem::exists(path)) {
    throw std::runtime_error(path.string() +
                             " not found (set EKFSLAM_DATASETS to the datasets folder)");
  }
  return path;
}

/// A fresh temporary folder named after the running test, removed with everything in it.
class TempDir {
 public:
  TempDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    const std::string test = info != nullptr ? info->name() : "no_test";
    path_ = std::filesystem::temp_directory_path() /
            ("ekfslam_" + test + "_" + std::to_string(std::random_device{}()));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ignored;
    std::filesystem::remove_all(path_, ignored);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;

  const std::filesystem::path& path() const { return path_; }
  /// Writes `contents` to path()/name (creating sub-folders) and returns the file.
  std::filesystem::path write(const std::string& name, const std::string& contents) const {
    const std::filesystem::path file = path_ / name;
    std::filesystem::create_directories(file.parent_path());
    std::ofstream(file, std::ios::binary) << contents;
    return file;
  }

 private:
  std::filesystem::path path_;
};

}  // namespace ekfslam::testing
