// ATE / RPE against evo's own published results.
//
// evo's test data (shared/datasets/evo_testdata, from evo's test/data) ships
// res_files/{orb,sptam}_{ape,rpe}.zip: results evo wrote for KITTI 00 ground truth vs
// ORB-SLAM2 and S-PTAM. Each zip holds info.json (the metric's title, which names the
// options: pose relation, alignment, delta, pairing), stats.json (rmse, mean, median,
// std, min, max, sse) and error_array.npz (in these files a bare .npy array of the
// per-pose / per-pair errors). The zips are "stored" (uncompressed, checked with
// `unzip -v`), so the test reads them itself with the small reader below, verifying
// each member's CRC-32; no external program is needed.
//
// Figures matched, all seven statistics plus every element of the error array:
//   orb_ape, sptam_ape: APE translation part, SE(3) Umeyama alignment, 4541 poses;
//   orb_rpe, sptam_rpe: RPE translation part, delta = 10 m of path, consecutive pairs,
//                       not aligned, 353 pairs.
// Measured agreement (GCC 12, Release): largest relative difference 1.1e-12 over the
// 28 statistics and 1.4e-12 over the 9788 per-element errors (printed by the test).
// The asserts use kStatisticsTolerance = 1e-9 relative: room for other compilers'
// summation orders, yet far below what a real difference in method gives (picking
// the RPE pairs on the reference instead of the estimate changes the count from 353
// to 356 and the rmse by 4e-2 relative; see PairingRuleMatters below).

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include <unistd.h>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/eval/trajectory_metrics.hpp"
#include "ekfslam/io/trajectory_io.hpp"
#include "ekfslam/testing/test_support.hpp"

namespace ekfslam {
namespace {

namespace fs = std::filesystem;

constexpr double kStatisticsTolerance = 1e-9;  // relative, see the header comment

using ekfslam::testing::datasets_dir;

/// The evo test data folder; throws (the test fails, never skips) when it is missing.
fs::path evo_testdata_dir() {
  const fs::path dir = datasets_dir() / "evo_testdata";
  if (!fs::is_directory(dir / "res_files")) {
    throw std::runtime_error("evo test data not found at " + dir.string() +
                             " (expected evo_testdata/ with res_files/ inside the datasets "
                             "folder; set EKFSLAM_DATASETS to the datasets folder)");
  }
  return dir;
}

std::string read_binary_file(const fs::path& file) {
  std::ifstream stream(file, std::ios::binary);
  if (!stream) throw std::runtime_error("cannot open " + file.string());
  std::ostringstream contents;
  contents << stream.rdbuf();
  return contents.str();
}

std::uint32_t little_endian(const std::string& bytes, std::size_t offset, std::size_t width) {
  if (offset + width > bytes.size()) throw std::runtime_error("zip: truncated record");
  std::uint32_t value = 0;
  for (std::size_t k = 0; k < width; ++k) {
    value |= static_cast<std::uint32_t>(static_cast<unsigned char>(bytes[offset + k])) << (8 * k);
  }
  return value;
}

std::uint32_t crc32(const std::string& bytes) {
  std::uint32_t crc = 0xFFFFFFFFu;
  for (const char c : bytes) {
    crc ^= static_cast<unsigned char>(c);
    for (int bit = 0; bit < 8; ++bit) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
  }
  return ~crc;
}

/// Members of a zip archive whose members are all stored (method 0), by name, read
/// through the central directory and checked against their CRC-32.
std::map<std::string, std::string> read_stored_zip(const fs::path& file) {
  const std::string zip = read_binary_file(file);
  constexpr std::uint32_t kEndOfCentralDirectory = 0x06054b50;
  constexpr std::uint32_t kCentralEntry = 0x02014b50;
  constexpr std::uint32_t kLocalHeader = 0x04034b50;
  if (zip.size() < 22) throw std::runtime_error(file.string() + ": not a zip file");
  std::size_t end_record = zip.size() - 22;  // the record is last, before an optional comment
  while (little_endian(zip, end_record, 4) != kEndOfCentralDirectory) {
    if (end_record == 0) throw std::runtime_error(file.string() + ": no zip central directory");
    --end_record;
  }
  const std::size_t entry_count = little_endian(zip, end_record + 10, 2);
  std::size_t entry = little_endian(zip, end_record + 16, 4);
  std::map<std::string, std::string> members;
  for (std::size_t k = 0; k < entry_count; ++k) {
    if (little_endian(zip, entry, 4) != kCentralEntry) {
      throw std::runtime_error(file.string() + ": corrupt central directory");
    }
    const std::uint32_t method = little_endian(zip, entry + 10, 2);
    const std::uint32_t crc = little_endian(zip, entry + 16, 4);
    const std::size_t compressed_size = little_endian(zip, entry + 20, 4);
    const std::size_t size = little_endian(zip, entry + 24, 4);
    const std::size_t name_length = little_endian(zip, entry + 28, 2);
    const std::size_t extra_length = little_endian(zip, entry + 30, 2);
    const std::size_t comment_length = little_endian(zip, entry + 32, 2);
    const std::size_t local_header = little_endian(zip, entry + 42, 4);
    const std::string name = zip.substr(entry + 46, name_length);
    if (method != 0 || compressed_size != size) {
      throw std::runtime_error(file.string() + ": member " + name +
                               " is compressed; this reader handles stored members only");
    }
    if (little_endian(zip, local_header, 4) != kLocalHeader) {
      throw std::runtime_error(file.string() + ": bad local header for " + name);
    }
    const std::size_t data = local_header + 30 + little_endian(zip, local_header + 26, 2) +
                             little_endian(zip, local_header + 28, 2);
    if (data + size > zip.size()) throw std::runtime_error(file.string() + ": truncated " + name);
    std::string contents = zip.substr(data, size);
    if (crc32(contents) != crc) throw std::runtime_error(file.string() + ": CRC mismatch in " + name);
    members[name] = std::move(contents);
    entry += 46 + name_length + extra_length + comment_length;
  }
  return members;
}

/// A 1-D little-endian float64 array in NumPy's .npy format (versions 1-3).
std::vector<double> parse_npy_float64_vector(const std::string& npy) {
  if (npy.compare(0, 6, "\x93NUMPY") != 0) throw std::runtime_error("npy: bad magic");
  const int major_version = static_cast<unsigned char>(npy[6]);
  const std::size_t header_length = little_endian(npy, 8, major_version == 1 ? 2 : 4);
  const std::size_t header_start = major_version == 1 ? 10 : 12;
  const std::string header = npy.substr(header_start, header_length);
  if (header.find("'descr': '<f8'") == std::string::npos ||
      header.find("'fortran_order': False") == std::string::npos) {
    throw std::runtime_error("npy: expected little-endian float64 in C order, header " + header);
  }
  std::smatch shape;
  if (!std::regex_search(header, shape, std::regex(R"('shape': \((\d+),\))"))) {
    throw std::runtime_error("npy: expected a 1-D shape, header " + header);
  }
  const std::size_t count = std::stoul(shape[1]);
  const std::size_t data_start = header_start + header_length;
  if (npy.size() != data_start + 8 * count) throw std::runtime_error("npy: size mismatch");
  std::vector<double> values(count);
  for (std::size_t i = 0; i < count; ++i) {
    std::uint64_t bits = 0;
    for (std::size_t k = 0; k < 8; ++k) {
      bits |= static_cast<std::uint64_t>(static_cast<unsigned char>(npy[data_start + 8 * i + k]))
              << (8 * k);
    }
    static_assert(sizeof(double) == sizeof(std::uint64_t));
    std::memcpy(&values[i], &bits, sizeof(double));
  }
  return values;
}

/// One evo result file, and the options its title says produced it.
struct EvoResult {
  std::string metric;  ///< "APE" or "RPE"
  std::string reference_file;
  std::string estimate_file;
  AlignmentMode alignment = AlignmentMode::kNone;
  RpeOptions rpe;
  ErrorStatistics stats;
  std::vector<double> errors;
};

EvoResult load_evo_result(const fs::path& zip_file) {
  const auto members = read_stored_zip(zip_file);
  for (const char* needed : {"info.json", "stats.json", "error_array.npz"}) {
    if (!members.contains(needed)) throw std::runtime_error(zip_file.string() + " lacks " + needed);
  }
  const nlohmann::json info = nlohmann::json::parse(members.at("info.json"));
  const nlohmann::json stats = nlohmann::json::parse(members.at("stats.json"));
  EvoResult result;
  const std::string title = info.at("title");
  result.metric = title.substr(0, 3);
  if (title.find("translation part") == std::string::npos) {
    throw std::runtime_error("only translation-part results are reproduced; title: " + title);
  }
  if (title.find("(with SE(3) Umeyama alignment)") != std::string::npos) {
    result.alignment = AlignmentMode::kSE3;
  } else if (title.find("(with Sim(3) Umeyama alignment)") != std::string::npos) {
    result.alignment = AlignmentMode::kSim3;
  } else if (title.find("(not aligned)") != std::string::npos) {
    result.alignment = AlignmentMode::kNone;
  } else {
    throw std::runtime_error("no alignment named in title: " + title);
  }
  if (result.metric == "RPE") {
    std::smatch delta;
    if (!std::regex_search(title, delta, std::regex(R"(delta = ([0-9.]+) \((\w+)\))"))) {
      throw std::runtime_error("no delta in RPE title: " + title);
    }
    result.rpe.delta = std::stod(delta[1]);
    result.rpe.delta_unit = parse_delta_unit(delta[2].str());
    result.rpe.all_pairs = title.find("using all pairs") != std::string::npos;
    result.rpe.alignment = result.alignment;
  }
  result.reference_file = fs::path(info.at("ref_name").get<std::string>()).filename().string();
  result.estimate_file = fs::path(info.at("est_name").get<std::string>()).filename().string();
  result.stats.rmse = stats.at("rmse");
  result.stats.mean = stats.at("mean");
  result.stats.median = stats.at("median");
  result.stats.std = stats.at("std");
  result.stats.min = stats.at("min");
  result.stats.max = stats.at("max");
  result.stats.sse = stats.at("sse");
  result.errors = parse_npy_float64_vector(members.at("error_array.npz"));
  result.stats.count = result.errors.size();
  return result;
}

double relative_difference(double ours, double theirs) {
  return std::abs(ours - theirs) / std::max(std::abs(theirs), 1e-300);
}

/// Asserts each statistic within kStatisticsTolerance and returns the largest relative
/// difference found.
double expect_statistics_match(const ErrorStatistics& ours, const ErrorStatistics& evo) {
  EXPECT_EQ(ours.count, evo.count);
  const std::array<std::pair<const char*, std::pair<double, double>>, 7> figures = {{
      {"rmse", {ours.rmse, evo.rmse}},
      {"mean", {ours.mean, evo.mean}},
      {"median", {ours.median, evo.median}},
      {"std", {ours.std, evo.std}},
      {"min", {ours.min, evo.min}},
      {"max", {ours.max, evo.max}},
      {"sse", {ours.sse, evo.sse}},
  }};
  double largest = 0.0;
  for (const auto& [name, values] : figures) {
    const double difference = relative_difference(values.first, values.second);
    largest = std::max(largest, difference);
    EXPECT_LE(difference, kStatisticsTolerance)
        << name << ": ours " << values.first << ", evo " << values.second;
  }
  return largest;
}

double expect_errors_match(const std::vector<double>& ours, const std::vector<double>& evo) {
  EXPECT_EQ(ours.size(), evo.size());
  double largest = 0.0;
  for (std::size_t i = 0; i < std::min(ours.size(), evo.size()); ++i) {
    // The smallest errors are a few cm; relative to the error itself is the strict choice.
    const double difference = relative_difference(ours[i], evo[i]);
    largest = std::max(largest, difference);
    EXPECT_LE(difference, kStatisticsTolerance) << "element " << i << ": ours " << ours[i]
                                                << ", evo " << evo[i];
  }
  return largest;
}

class EvoPublishedResult : public ::testing::TestWithParam<const char*> {};

TEST_P(EvoPublishedResult, IsReproduced) {
  const fs::path dir = evo_testdata_dir();
  const EvoResult evo = load_evo_result(dir / "res_files" / GetParam());
  // KITTI poses carry no time: both files have one pose per frame, compared by index
  // (evo does the same for KITTI files).
  const Trajectory reference = read_kitti_trajectory(dir / evo.reference_file);
  const Trajectory estimate = read_kitti_trajectory(dir / evo.estimate_file);
  ASSERT_EQ(reference.size(), estimate.size());

  double largest_statistic_difference = 0.0;
  double largest_element_difference = 0.0;
  if (evo.metric == "APE") {
    EXPECT_EQ(evo.alignment, AlignmentMode::kSE3) << "the shipped APE results are SE(3) aligned";
    const AteResult ate = absolute_trajectory_error(reference, estimate, {evo.alignment, 0});
    largest_statistic_difference = expect_statistics_match(ate.statistics, evo.stats);
    largest_element_difference = expect_errors_match(ate.errors, evo.errors);
  } else {
    ASSERT_EQ(evo.metric, "RPE");
    // What the titles say: 10 m of path, consecutive pairs, no alignment.
    EXPECT_EQ(evo.rpe.delta, 10.0);
    EXPECT_EQ(evo.rpe.delta_unit, DeltaUnit::kMeters);
    EXPECT_FALSE(evo.rpe.all_pairs);
    EXPECT_EQ(evo.rpe.alignment, AlignmentMode::kNone);
    const RpeResult rpe = relative_pose_error(reference, estimate, evo.rpe);
    largest_statistic_difference = expect_statistics_match(rpe.translation, evo.stats);
    largest_element_difference = expect_errors_match(rpe.translation_errors, evo.errors);
  }
  RecordProperty("largest_statistic_relative_difference",
                 std::to_string(largest_statistic_difference));
  RecordProperty("largest_element_relative_difference", std::to_string(largest_element_difference));
  std::printf("%s: largest relative difference %.3g (statistics), %.3g (per-element errors)\n",
              GetParam(), largest_statistic_difference, largest_element_difference);
}

INSTANTIATE_TEST_SUITE_P(EvoResFiles, EvoPublishedResult,
                         ::testing::Values("orb_ape.zip", "sptam_ape.zip", "orb_rpe.zip",
                                           "sptam_rpe.zip"),
                         [](const ::testing::TestParamInfo<const char*>& param_info) {
                           std::string name = param_info.param;
                           return name.substr(0, name.find('.'));
                         });

// The tolerance above discriminates: evo's rule picks RPE pairs on the estimate;
// picking them on the reference gives other pairs and figures far outside it.
TEST(EvoRpePairing, PairingRuleMatters) {
  const fs::path dir = evo_testdata_dir();
  const EvoResult evo = load_evo_result(dir / "res_files" / "orb_rpe.zip");
  const Trajectory reference = read_kitti_trajectory(dir / evo.reference_file);
  const Trajectory estimate = read_kitti_trajectory(dir / evo.estimate_file);
  RpeOptions on_reference = evo.rpe;
  on_reference.pairs_from_reference = true;
  const RpeResult rpe = relative_pose_error(reference, estimate, on_reference);
  EXPECT_EQ(rpe.pairs.size(), 356u);  // measured; evo's 353 come from the estimate
  EXPECT_GT(relative_difference(rpe.translation.rmse, evo.stats.rmse), 1e-2);
}

// ---------------------------------------------------------------------------
// Statistics

TEST(ErrorStatistics, MatchesHandComputedFigures) {
  const ErrorStatistics even = compute_error_statistics({3.0, 1.0, 4.0, 2.0});
  EXPECT_EQ(even.count, 4u);
  EXPECT_DOUBLE_EQ(even.sse, 30.0);
  EXPECT_DOUBLE_EQ(even.rmse, std::sqrt(7.5));
  EXPECT_DOUBLE_EQ(even.mean, 2.5);
  EXPECT_DOUBLE_EQ(even.median, 2.5);         // mean of the two middle values, as np.median
  EXPECT_DOUBLE_EQ(even.std, std::sqrt(1.25));  // population std (np.std), not sqrt(5/3)
  EXPECT_DOUBLE_EQ(even.min, 1.0);
  EXPECT_DOUBLE_EQ(even.max, 4.0);
  const ErrorStatistics odd = compute_error_statistics({5.0, 1.0, 3.0});
  EXPECT_DOUBLE_EQ(odd.median, 3.0);
  EXPECT_THROW(compute_error_statistics({}), std::invalid_argument);
}

// ---------------------------------------------------------------------------
// Association on real TUM / EuRoC files

/// evo's matching_time_indices, written out as evo writes it: for every pose of the
/// shorter trajectory, np.argmin over all of the longer one.
std::vector<std::pair<double, double>> brute_force_matches(const Trajectory& shorter,
                                                           const Trajectory& longer,
                                                           double max_difference) {
  std::vector<std::pair<double, double>> matches;
  for (const StampedPose& stamped : shorter) {
    std::size_t best = 0;
    for (std::size_t i = 1; i < longer.size(); ++i) {
      if (std::abs(longer[i].time - stamped.time) < std::abs(longer[best].time - stamped.time)) {
        best = i;
      }
    }
    if (std::abs(longer[best].time - stamped.time) <= max_difference) {
      matches.emplace_back(stamped.time, longer[best].time);
    }
  }
  return matches;
}

TEST(Association, MatchesEvoRuleOnTumFiles) {
  const fs::path dir = evo_testdata_dir();
  const Trajectory reference = read_tum_trajectory(dir / "fr2_desk_groundtruth.txt");
  const Trajectory estimate = read_tum_trajectory(dir / "fr2_desk_ORB.txt");
  const AssociatedTrajectories associated = associate_trajectories(reference, estimate);
  const auto expected = brute_force_matches(estimate, reference, 0.01);  // estimate is shorter
  ASSERT_EQ(associated.estimate.size(), expected.size());
  ASSERT_EQ(associated.reference.size(), expected.size());
  EXPECT_EQ(expected.size(), 2174u);  // of 2893 ORB poses: the ground truth has gaps
  for (std::size_t i = 0; i < expected.size(); ++i) {
    EXPECT_EQ(associated.estimate[i].time, expected[i].first) << i;
    EXPECT_EQ(associated.reference[i].time, expected[i].second) << i;
  }
}

TEST(Association, ShorterReferenceDrivesTheMatching) {
  const fs::path dir = evo_testdata_dir();
  // The ORB key-frame file (32 poses) as the reference: it is now the shorter one.
  const Trajectory short_one = read_tum_trajectory(dir / "freiburg1_xyz-ORB_kf_mono.txt");
  const Trajectory long_one = read_tum_trajectory(dir / "freiburg1_xyz-groundtruth.txt");
  const AssociatedTrajectories associated = associate_trajectories(short_one, long_one);
  const auto expected = brute_force_matches(short_one, long_one, 0.01);
  ASSERT_EQ(associated.reference.size(), expected.size());
  EXPECT_EQ(expected.size(), 32u);
  for (std::size_t i = 0; i < expected.size(); ++i) {
    EXPECT_EQ(associated.reference[i].time, expected[i].first);
    EXPECT_EQ(associated.estimate[i].time, expected[i].second);
  }
}

TEST(Association, OffsetIsAppliedToTheEstimate) {
  const fs::path dir = evo_testdata_dir();
  const Trajectory reference = read_tum_trajectory(dir / "freiburg1_xyz-groundtruth.txt");
  const Trajectory estimate = read_tum_trajectory(dir / "freiburg1_xyz-rgbdslam.txt");
  const AssociatedTrajectories plain = associate_trajectories(reference, estimate);
  Trajectory delayed = estimate;
  for (StampedPose& stamped : delayed) stamped.time += 0.5;
  // The 100 Hz ground truth still has a pose within 10 ms of every delayed stamp, but
  // it is the pose half a second later than the right one.
  const AssociatedTrajectories wrong = associate_trajectories(reference, delayed);
  ASSERT_FALSE(wrong.estimate.empty());
  EXPECT_NEAR(wrong.reference.front().time - plain.reference.front().time, 0.5, 0.02);
  const AssociatedTrajectories corrected = associate_trajectories(reference, delayed, {0.01, -0.5});
  ASSERT_EQ(corrected.estimate.size(), plain.estimate.size());
  for (std::size_t i = 0; i < plain.estimate.size(); ++i) {
    EXPECT_EQ(corrected.reference[i].time, plain.reference[i].time) << i;
    // Times are kept as given: the offset only steers the matching.
    EXPECT_NEAR(corrected.estimate[i].time, plain.estimate[i].time + 0.5, 1e-6) << i;
  }
  EXPECT_THROW(associate_trajectories(reference, estimate, {0.01, 1000.0}), std::runtime_error);
}

// ---------------------------------------------------------------------------
// ATE

/// A 3D test path: a climbing, turning curve with the body yawing and pitching.
Trajectory synthetic_trajectory(std::size_t count) {
  Trajectory trajectory;
  for (std::size_t i = 0; i < count; ++i) {
    const double s = 0.1 * static_cast<double>(i);
    Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
    pose.translation() = Eigen::Vector3d(3.0 * std::cos(s), 2.0 * std::sin(1.3 * s), 0.2 * s);
    pose.linear() = (Eigen::AngleAxisd(s, Eigen::Vector3d::UnitZ()) *
                     Eigen::AngleAxisd(0.3 * std::sin(s), Eigen::Vector3d::UnitY()))
                        .toRotationMatrix();
    trajectory.push_back({0.05 * static_cast<double>(i), pose});
  }
  return trajectory;
}

Eigen::Isometry3d some_rigid_motion() {
  Eigen::Isometry3d motion = Eigen::Isometry3d::Identity();
  motion.linear() = Eigen::AngleAxisd(0.8, Eigen::Vector3d(1.0, -2.0, 0.5).normalized()).toRotationMatrix();
  motion.translation() = Eigen::Vector3d(4.0, -1.0, 2.5);
  return motion;
}

Trajectory transformed(const Trajectory& trajectory, const Eigen::Isometry3d& motion, double scale = 1.0) {
  Trajectory moved = trajectory;
  for (StampedPose& stamped : moved) {
    stamped.pose.translation() *= scale;
    stamped.pose = motion * stamped.pose;
  }
  return moved;
}

TEST(Ate, IsZeroForARigidlyMovedCopyAndTheAlignmentUndoesTheMotion) {
  const Trajectory reference = synthetic_trajectory(200);
  const Eigen::Isometry3d motion = some_rigid_motion();
  const Trajectory estimate = transformed(reference, motion);
  const AteResult ate = absolute_trajectory_error(reference, estimate, {AlignmentMode::kSE3, 0});
  EXPECT_LT(ate.statistics.max, 1e-12 * 10.0);  // coordinates ~5 m, double rounding
  EXPECT_LT((ate.alignment.rotation - motion.linear().transpose()).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((ate.alignment.translation - motion.inverse().translation()).norm(), 1e-12);
  // Without alignment the error is the motion itself.
  EXPECT_GT(absolute_trajectory_error(reference, estimate, {AlignmentMode::kNone, 0}).statistics.min, 1.0);
}

TEST(Ate, KnownPerPoseErrorsWithoutAlignment) {
  const Trajectory reference = synthetic_trajectory(50);
  Trajectory estimate = reference;
  std::vector<double> expected;
  for (std::size_t i = 0; i < estimate.size(); ++i) {
    const double length = 0.01 * static_cast<double>(i % 7);
    estimate[i].pose.translation() += length * Eigen::Vector3d(2.0, -1.0, 2.0) / 3.0;  // unit direction
    expected.push_back(length);
  }
  const AteResult ate = absolute_trajectory_error(reference, estimate, {AlignmentMode::kNone, 0});
  ASSERT_EQ(ate.errors.size(), expected.size());
  for (std::size_t i = 0; i < expected.size(); ++i) EXPECT_NEAR(ate.errors[i], expected[i], 1e-14);
  EXPECT_NEAR(ate.statistics.rmse, compute_error_statistics(expected).rmse, 1e-15);
}

TEST(Ate, AlignsOnTheFirstNPosesOnly) {
  const Trajectory reference = synthetic_trajectory(100);
  Trajectory estimate = transformed(reference, some_rigid_motion());
  // After pose 40 the estimate drifts away along x, 1 cm per pose.
  for (std::size_t i = 40; i < estimate.size(); ++i) {
    estimate[i].pose.translation().x() += 0.01 * static_cast<double>(i - 39);
  }
  const AteResult first_40 = absolute_trajectory_error(reference, estimate, {AlignmentMode::kSE3, 40});
  for (std::size_t i = 0; i < 40; ++i) EXPECT_LT(first_40.errors[i], 1e-11) << i;
  EXPECT_NEAR(first_40.errors.back(), 0.01 * 60.0, 1e-11);  // drift seen in full
  // Aligning on everything spreads the drift over all poses instead.
  const AteResult all = absolute_trajectory_error(reference, estimate, {AlignmentMode::kSE3, 0});
  EXPECT_GT(all.errors.front(), 1e-3);
  EXPECT_LT(all.statistics.rmse, first_40.statistics.rmse);  // least squares over all poses
}

TEST(Ate, Sim3RecoversTheScaleOfAMonocularRun) {
  const fs::path dir = evo_testdata_dir();
  const Trajectory reference = read_tum_trajectory(dir / "fr2_desk_groundtruth.txt");
  const Trajectory estimate = read_tum_trajectory(dir / "fr2_desk_ORB_kf_mono.txt");
  const AssociatedTrajectories associated = associate_trajectories(reference, estimate);
  const AteResult se3 = absolute_trajectory_error(associated.reference, associated.estimate,
                                                  {AlignmentMode::kSE3, 0});
  const AteResult sim3 = absolute_trajectory_error(associated.reference, associated.estimate,
                                                   {AlignmentMode::kSim3, 0});
  // Monocular ORB-SLAM has an arbitrary scale: measured s = 2.228, ATE 0.94 m (SE3)
  // vs 7.7 mm (Sim3). Bounds: the desk scene is ~2 m across, so a wrong scale leaves
  // decimetres; key-frame accuracy on fr2/desk is ~1 cm.
  EXPECT_NEAR(sim3.alignment.scale, 2.228, 0.01);
  EXPECT_GT(se3.statistics.rmse, 0.5);
  EXPECT_LT(sim3.statistics.rmse, 0.015);
}

TEST(Ate, SE3FigureIsUnchangedByARigidlyMovedEstimateFile) {
  // freiburg1_xyz-rgbdslam_drift.txt is the same run as freiburg1_xyz-rgbdslam.txt in
  // another world frame, written with 6 decimals: aligned, they must agree.
  const fs::path dir = evo_testdata_dir();
  const Trajectory reference = read_tum_trajectory(dir / "freiburg1_xyz-groundtruth.txt");
  const auto ate_of = [&](const char* name, AlignmentMode alignment) {
    const AssociatedTrajectories associated =
        associate_trajectories(reference, read_tum_trajectory(dir / name));
    return absolute_trajectory_error(associated.reference, associated.estimate, {alignment, 0});
  };
  const AteResult original = ate_of("freiburg1_xyz-rgbdslam.txt", AlignmentMode::kSE3);
  const AteResult moved = ate_of("freiburg1_xyz-rgbdslam_drift.txt", AlignmentMode::kSE3);
  ASSERT_EQ(original.statistics.count, moved.statistics.count);
  // 1e-6 m rounding against a 13 mm rmse: 1e-3 relative is ample, a real change is not.
  EXPECT_NEAR(moved.statistics.rmse, original.statistics.rmse, 1e-3 * original.statistics.rmse);
  EXPECT_LT(original.statistics.rmse, 0.02);  // measured 13.5 mm
  // Unaligned, the moved file is off by decimetres (measured 0.134 m).
  EXPECT_GT(ate_of("freiburg1_xyz-rgbdslam_drift.txt", AlignmentMode::kNone).statistics.rmse, 0.1);
}

TEST(Ate, SE2AlignmentOnAPlanarPath) {
  std::vector<PlanarStampedPose> rows;
  for (int i = 0; i < 60; ++i) {
    const double s = 0.1 * i;
    rows.push_back({s, 5.0 * std::cos(s), 3.0 * std::sin(s), s + 1.5});
  }
  const Trajectory reference = planar_trajectory(rows);
  Eigen::Isometry3d planar_motion = Eigen::Isometry3d::Identity();
  planar_motion.linear() = Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  planar_motion.translation() = Eigen::Vector3d(2.0, -3.0, 0.0);
  const Trajectory estimate = transformed(reference, planar_motion);
  const AteResult se2 = absolute_trajectory_error(reference, estimate, {AlignmentMode::kSE2, 0});
  EXPECT_LT(se2.statistics.max, 1e-12 * 10.0);
  EXPECT_NEAR(std::atan2(se2.alignment.rotation(1, 0), se2.alignment.rotation(0, 0)), -0.7, 1e-12);
  // SE(2) does not touch z: a height offset stays in the error in full.
  Trajectory lifted = estimate;
  for (StampedPose& stamped : lifted) stamped.pose.translation().z() += 0.25;
  const AteResult with_height = absolute_trajectory_error(reference, lifted, {AlignmentMode::kSE2, 0});
  EXPECT_NEAR(with_height.statistics.min, 0.25, 1e-12);
  EXPECT_NEAR(with_height.statistics.max, 0.25, 1e-12);
}

TEST(Ate, RejectsUnassociatedTrajectories) {
  const Trajectory reference = synthetic_trajectory(10);
  const Trajectory estimate = synthetic_trajectory(9);
  EXPECT_THROW(absolute_trajectory_error(reference, estimate), std::invalid_argument);
  EXPECT_THROW(relative_pose_error(reference, estimate), std::invalid_argument);
}

// ---------------------------------------------------------------------------
// RPE

/// Poses along +x, `step` metres apart, heading yawed by `yaw_step` per pose.
Trajectory straight_line(std::size_t count, double step, double yaw_step = 0.0) {
  Trajectory trajectory;
  for (std::size_t i = 0; i < count; ++i) {
    Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
    pose.translation().x() = step * static_cast<double>(i);
    pose.linear() = Eigen::AngleAxisd(yaw_step * static_cast<double>(i), Eigen::Vector3d::UnitZ())
                        .toRotationMatrix();
    trajectory.push_back({static_cast<double>(i), pose});
  }
  return trajectory;
}

TEST(Rpe, FramePairs) {
  const Trajectory poses = straight_line(10, 1.0);
  RpeOptions options;
  options.delta = 3;
  EXPECT_EQ(select_pose_pairs(poses, options), (PosePairs{{0, 3}, {3, 6}, {6, 9}}));
  options.all_pairs = true;
  EXPECT_EQ(select_pose_pairs(poses, options),
            (PosePairs{{0, 3}, {1, 4}, {2, 5}, {3, 6}, {4, 7}, {5, 8}, {6, 9}}));
  options.delta = 1.5;
  EXPECT_THROW(select_pose_pairs(poses, options), std::invalid_argument);
  options.delta = 0;
  EXPECT_THROW(select_pose_pairs(poses, options), std::invalid_argument);
  options.delta = 10;  // no pose 10 frames after another
  EXPECT_THROW(select_pose_pairs(poses, options), std::invalid_argument);
}

TEST(Rpe, PathLengthPairs) {
  const Trajectory poses = straight_line(21, 1.0);  // 20 m
  RpeOptions options;
  options.delta = 5;
  options.delta_unit = DeltaUnit::kMeters;
  // As evo: the first boundary is the first pose 5 m along, not pose 0.
  EXPECT_EQ(select_pose_pairs(poses, options), (PosePairs{{5, 10}, {10, 15}, {15, 20}}));
  options.all_pairs = true;
  PosePairs every_five;
  for (std::size_t i = 0; i + 5 <= 20; ++i) every_five.emplace_back(i, i + 5);
  EXPECT_EQ(select_pose_pairs(poses, options), every_five);
  // 5.3 m: nearest path is 5 m, within the 10% tolerance; 5.6 m is 0.6 > 0.56 off.
  options.delta = 5.3;
  EXPECT_EQ(select_pose_pairs(poses, options), every_five);
  options.delta = 5.6;
  PosePairs every_six;
  for (std::size_t i = 0; i + 6 <= 20; ++i) every_six.emplace_back(i, i + 6);
  EXPECT_EQ(select_pose_pairs(poses, options), every_six);  // 6 m is 0.4 off: accepted
}

TEST(Rpe, AnglePairs) {
  const Trajectory poses = straight_line(12, 1.0, deg_to_rad(10.0));  // 110 degrees in all
  RpeOptions options;
  // 25, not 30: three rounded 10-degree steps may sum to a hair under 30.
  options.delta = 25;
  options.delta_unit = DeltaUnit::kDegrees;
  EXPECT_EQ(select_pose_pairs(poses, options), (PosePairs{{0, 3}, {3, 6}, {6, 9}}));
  options.delta = 30;
  options.all_pairs = true;  // 30 +- 3 degrees: only pairs 3 poses apart
  PosePairs three_apart;
  for (std::size_t i = 0; i + 3 < 12; ++i) three_apart.emplace_back(i, i + 3);
  EXPECT_EQ(select_pose_pairs(poses, options), three_apart);
  options.delta = deg_to_rad(30.0);
  options.delta_unit = DeltaUnit::kRadians;
  EXPECT_EQ(select_pose_pairs(poses, options), three_apart);
}

TEST(Rpe, TranslationDriftOfTenPercent) {
  const Trajectory reference = straight_line(30, 1.0);
  const Trajectory estimate = straight_line(30, 1.1);
  for (const std::size_t delta : {1u, 2u, 5u}) {
    RpeOptions options;
    options.delta = static_cast<double>(delta);
    const RpeResult rpe = relative_pose_error(reference, estimate, options);
    EXPECT_NEAR(rpe.translation.min, 0.1 * static_cast<double>(delta), 1e-12);
    EXPECT_NEAR(rpe.translation.max, 0.1 * static_cast<double>(delta), 1e-12);
    EXPECT_LT(rpe.rotation_deg.max, 1e-12);
  }
}

TEST(Rpe, Sim3AlignmentTakesTheScaleOut) {
  const Trajectory reference = synthetic_trajectory(80);
  const Trajectory estimate = transformed(reference, some_rigid_motion(), 1.1);
  const RpeResult unaligned = relative_pose_error(reference, estimate);
  EXPECT_GT(unaligned.translation.max, 0.01);  // 10% of steps of ~0.3 m
  RpeOptions scaled;
  scaled.alignment = AlignmentMode::kSim3;
  const RpeResult corrected = relative_pose_error(reference, estimate, scaled);
  EXPECT_NEAR(corrected.alignment.scale, 1.0 / 1.1, 1e-12);
  EXPECT_LT(corrected.translation.max, 1e-12);
  EXPECT_LT(corrected.rotation_deg.max, 1e-6);  // acos-free angle: ~1e-14 rad noise
}

TEST(Rpe, RotationDriftOfOneDegreePerFrame) {
  const Trajectory reference = straight_line(20, 0.0, 0.0);
  const Trajectory estimate = straight_line(20, 0.0, deg_to_rad(1.0));
  RpeOptions options;
  options.delta = 4;
  const RpeResult rpe = relative_pose_error(reference, estimate, options);
  EXPECT_NEAR(rpe.rotation_deg.min, 4.0, 1e-10);
  EXPECT_NEAR(rpe.rotation_deg.max, 4.0, 1e-10);
  EXPECT_LT(rpe.translation.max, 1e-15);
}

TEST(Rpe, IsInvariantToARigidMotionOfTheEstimate) {
  const Trajectory reference = synthetic_trajectory(120);
  Trajectory estimate = reference;
  for (std::size_t i = 0; i < estimate.size(); ++i) {  // some deterministic wobble
    estimate[i].pose.translation() += 0.01 * Eigen::Vector3d(std::sin(1.7 * static_cast<double>(i)),
                                                             std::cos(2.3 * static_cast<double>(i)), 0.0);
  }
  const RpeResult original = relative_pose_error(reference, estimate);
  const RpeResult moved = relative_pose_error(reference, transformed(estimate, some_rigid_motion()));
  ASSERT_EQ(original.pairs, moved.pairs);
  EXPECT_NEAR(moved.translation.rmse, original.translation.rmse, 1e-12);
  EXPECT_NEAR(moved.rotation_deg.rmse, original.rotation_deg.rmse, 1e-9);
}

// ---------------------------------------------------------------------------
// Landmark maps

Eigen::Matrix3Xd some_landmarks() {
  Eigen::Matrix3Xd points(3, 8);
  points << 0, 4, 1, -3, 6, 2, -1, 5,  //
      1, 0, 5, 2, -2, 7, -4, 3,        //
      0, 1, 0.5, 2, -1, 0.2, 1.5, -0.5;
  return points;
}

TEST(LandmarkMapError, RigidlyMovedMapIsExactAfterSE3) {
  const Eigen::Matrix3Xd truth = some_landmarks();
  const Eigen::Isometry3d motion = some_rigid_motion();
  const Eigen::Matrix3Xd estimated = motion * truth;
  EXPECT_LT(landmark_map_error(estimated, truth, AlignmentMode::kSE3).statistics.rmse, 1e-12 * 10);
  EXPECT_GT(landmark_map_error(estimated, truth, AlignmentMode::kNone).statistics.min, 1.0);
  EXPECT_THROW(landmark_map_error(estimated, Eigen::Matrix3Xd(truth.leftCols(7)), AlignmentMode::kNone),
               std::invalid_argument);
}

TEST(LandmarkMapError, KnownOffsetsWithoutAlignment) {
  const Eigen::Matrix3Xd truth = some_landmarks();
  Eigen::Matrix3Xd estimated = truth;
  estimated.row(2).array() += 0.3;  // every landmark 0.3 m too high
  estimated(0, 0) += 0.4;           // and the first 0.4 m off in x: 0.5 m in all
  const LandmarkMapError error = landmark_map_error(estimated, truth, AlignmentMode::kNone);
  EXPECT_NEAR(error.errors[0], 0.5, 1e-15);
  EXPECT_NEAR(error.statistics.rmse, std::sqrt((0.25 + 7 * 0.09) / 8), 1e-15);
}

TEST(LandmarkMapError, PlanarMapWithSE2AndWithTheTrajectoryAlignment) {
  const Eigen::Matrix2Xd truth = some_landmarks().topRows<2>();
  const Eigen::Rotation2Dd rotation(-1.1);
  const Eigen::Vector2d translation(3.0, 0.5);
  const Eigen::Matrix2Xd estimated = (rotation.toRotationMatrix() * truth).colwise() + translation;
  EXPECT_LT(landmark_map_error(estimated, truth, AlignmentMode::kSE2).statistics.max, 1e-12 * 10);
  EXPECT_THROW(landmark_map_error(estimated, truth, AlignmentMode::kSE3), std::invalid_argument);

  // The robot path went through the same wrong frame: the trajectory's SE(2)
  // alignment fixes the map too.
  std::vector<PlanarStampedPose> true_rows;
  std::vector<PlanarStampedPose> estimated_rows;
  for (int i = 0; i < 30; ++i) {
    const Eigen::Vector2d position(0.3 * i, std::sin(0.2 * i));
    const Eigen::Vector2d seen = rotation * position + translation;
    true_rows.push_back({0.1 * i, position.x(), position.y(), 0.0});
    estimated_rows.push_back({0.1 * i, seen.x(), seen.y(), -1.1});
  }
  const AteResult ate = absolute_trajectory_error(planar_trajectory(true_rows),
                                                  planar_trajectory(estimated_rows),
                                                  {AlignmentMode::kSE2, 0});
  const LandmarkMapError via_trajectory = landmark_map_error(estimated, truth, ate.alignment);
  EXPECT_LT(via_trajectory.statistics.max, 1e-12 * 10);
}

// ---------------------------------------------------------------------------
// The `ekfslam eval` command gives the same figures as evo.

fs::path ekfslam_binary() {
  if (const char* from_environment = std::getenv("EKFSLAM_BINARY")) return from_environment;
  // Run by hand: the program is built beside the test binaries.
  const fs::path beside = fs::read_symlink("/proc/self/exe").parent_path() / "ekfslam";
  if (!fs::is_regular_file(beside)) {
    throw std::runtime_error("ekfslam program not found (set EKFSLAM_BINARY); looked at " + beside.string());
  }
  return beside;
}

/// Single-quoted for the shell (the test paths hold no quote).
std::string quoted(const fs::path& path) {
  std::string text = path.string();
  text.insert(text.begin(), '\'');
  text.push_back('\'');
  return text;
}

TEST(EvalCommand, ReproducesEvoFiguresAndWritesTheSummary) {
  const fs::path dir = evo_testdata_dir();
  const fs::path out_dir = fs::temp_directory_path() / ("ekfslam_eval_cmd_" + std::to_string(::getpid()));
  fs::create_directories(out_dir);
  const fs::path summary_file = out_dir / "summary.json";
  const std::string command = quoted(ekfslam_binary()) + " eval --gt " + quoted(dir / "KITTI_00_gt.txt") +
                              " --est " + quoted(dir / "KITTI_00_ORB.txt") +
                              " --format kitti --align se3 --delta 10 --delta-unit m --out " +
                              quoted(summary_file) + " > " + quoted(out_dir / "stdout.txt");
  ASSERT_EQ(std::system(command.c_str()), 0) << command;
  std::ifstream stream(summary_file);
  ASSERT_TRUE(stream) << "no summary at " << summary_file;
  const nlohmann::json summary = nlohmann::json::parse(stream);
  const auto statistics_of = [](const nlohmann::json& j) {
    ErrorStatistics s;
    s.count = j.at("count");
    s.rmse = j.at("rmse");
    s.mean = j.at("mean");
    s.median = j.at("median");
    s.std = j.at("std");
    s.min = j.at("min");
    s.max = j.at("max");
    s.sse = j.at("sse");
    return s;
  };
  // JSON carries doubles to 17 digits, so evo's tolerance applies unchanged.
  expect_statistics_match(statistics_of(summary.at("ate").at("statistics")),
                          load_evo_result(dir / "res_files" / "orb_ape.zip").stats);
  expect_statistics_match(statistics_of(summary.at("rpe").at("translation_m")),
                          load_evo_result(dir / "res_files" / "orb_rpe.zip").stats);

  // A malformed file: non-zero exit, and the message names file and line.
  const fs::path bad = out_dir / "bad.tum";
  std::ofstream(bad) << "1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 0\n";
  const fs::path error_file = out_dir / "stderr.txt";
  const std::string failing = quoted(ekfslam_binary()) + " eval --gt " + quoted(bad) + " --est " +
                              quoted(bad) + " 2> " + quoted(error_file);
  EXPECT_NE(std::system(failing.c_str()), 0);
  std::ostringstream message;
  message << std::ifstream(error_file).rdbuf();
  EXPECT_NE(message.str().find(bad.string() + ":2:"), std::string::npos) << message.str();
  fs::remove_all(out_dir);
}

}  // namespace
}  // namespace ekfslam
