#pragma once
// Landmark maps as files people use: CSV with the full covariance of each landmark
// (one row per landmark) and PLY point clouds for 3D maps.

#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <vector>

namespace ekfslam {

struct LandmarkRecord {
  std::int64_t id = 0;
  Eigen::VectorXd mean;
  Eigen::MatrixXd covariance;          ///< dim x dim
  std::optional<Eigen::VectorXd> truth;  ///< ground-truth position, when known
};

/// CSV with header `id,x,y[,z[,w]],cov_xx,cov_xy,...(upper triangle, row-major)[,true_x,...]`.
/// All records must share one dimension (1 to 4). Throws std::runtime_error naming the
/// file if it cannot be written, std::invalid_argument for inconsistent records.
void write_landmarks_csv(const std::filesystem::path& file, const std::vector<LandmarkRecord>& records);

/// Reads the CSV written above. Throws std::runtime_error naming file and line on bad input.
std::vector<LandmarkRecord> read_landmarks_csv(const std::filesystem::path& file);

/// ASCII PLY of 3D points (2D maps get z = 0).
void write_landmarks_ply(const std::filesystem::path& file, const std::vector<LandmarkRecord>& records);

}  // namespace ekfslam
