#pragma once
// Sources of Algorithm 8.1's steps: the arena simulator (sim/koala_arena.hpp) and
// recorded sequences in the layout below, which the simulator can also write.
//
// Sequence layout (a folder):
//   calibration.json  {"image_width", "image_height", "fx", "fy", "cx", "cy",
//                      "head": {"H", "I", "c"} (m), "wheel_radius", "wheel_base" (m),
//                      "initial_pose": [x, y, phi], "waypoints": [[x, y], ...] (optional)}
//                     Images are undistorted pinhole images of both cameras with these
//                     intrinsics; the head is that of vision/active_head.hpp.
//   odometry.csv      header "step,left_wheel_rad,right_wheel_rad,duration_s", one row per
//                     move (steps 0, 1, ... in order): the encoder increments of the left and
//                     right wheels for that move (eqs. 8.2, 8.3) and its duration.
//   views.csv         header "step,view,pan,tilt,left_vergence,right_vergence,left,right":
//                     the head angles (rad) of every stereo pair grabbed after the move and
//                     the two image files (paths relative to the folder, 8-bit grey PNG).
//   groundtruth.csv   optional, header "step,x,y,phi": the true pose after each move.

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "ekfslam/pipelines/koala/koala_slam.hpp"
#include "ekfslam/sim/koala_arena.hpp"

namespace ekfslam::pipelines {

struct KoalaSimConfig {
  sim::KoalaArenaConfig arena;
  sim::KoalaRobotConfig robot;
  sim::KoalaHeadConfig head;
  std::uint64_t seed = 1;     ///< arena layout, encoder noise and image noise
  std::size_t max_steps = 0;  ///< 0: to the last waypoint
};

/// The simulated arena as a source: renders the views on demand.
class KoalaSimSource : public KoalaSource {
 public:
  explicit KoalaSimSource(const KoalaSimConfig& config);

  std::size_t step_count() const override { return motions_.size(); }
  Eigen::Vector3d initial_pose() const override { return config_.arena.initial_pose; }
  std::vector<Eigen::Vector2d> waypoints() const override { return arena_.waypoints(); }
  KoalaStepInput step(std::size_t k) override;
  std::optional<Eigen::Vector3d> true_pose(std::size_t k) const override;
  std::optional<Eigen::Vector3d> surface_point(std::size_t k, std::size_t view,
                                               const Eigen::Vector2d& left_pixel) const override;

  const sim::KoalaArena& arena() const { return arena_; }
  const vision::ActiveHead& head() const { return head_; }
  const KoalaSimConfig& config() const { return config_; }
  const std::vector<sim::KoalaMotion>& motions() const { return motions_; }
  /// Seconds spent rendering so far.
  double render_seconds() const { return render_seconds_; }

 private:
  KoalaSimConfig config_;
  sim::KoalaArena arena_;
  vision::ActiveHead head_;
  std::vector<vision::HeadAngles> pans_;
  std::vector<sim::KoalaMotion> motions_;
  double render_seconds_ = 0.0;
};

/// A recorded sequence (layout above). Throws std::runtime_error naming the file (and
/// line) for a missing or malformed file.
class KoalaSequenceSource : public KoalaSource {
 public:
  explicit KoalaSequenceSource(const std::filesystem::path& folder);

  std::size_t step_count() const override { return moves_.size(); }
  Eigen::Vector3d initial_pose() const override { return initial_pose_; }
  std::vector<Eigen::Vector2d> waypoints() const override { return waypoints_; }
  KoalaStepInput step(std::size_t k) override;
  std::optional<Eigen::Vector3d> true_pose(std::size_t k) const override;

  const vision::ActiveHead& head() const { return head_; }

 private:
  struct Move {
    Eigen::Vector2d wheel_rotations;
    double duration = 0.0;
    struct View {
      vision::HeadAngles angles;
      std::string left, right;
    };
    std::vector<View> views;
  };
  struct Calibration {
    vision::HeadGeometry geometry;
    vision::PinholeCamera camera;
    Eigen::Vector3d initial_pose = Eigen::Vector3d::Zero();
    std::vector<Eigen::Vector2d> waypoints;
    models::WheelGeometry wheels;
  };
  static Calibration read_calibration(const std::filesystem::path& file);

  std::filesystem::path folder_;
  Calibration calibration_;
  Eigen::Vector3d initial_pose_ = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector2d> waypoints_;
  models::WheelGeometry wheels_;
  vision::ActiveHead head_;
  std::vector<Move> moves_;
  std::vector<Eigen::Vector3d> truth_;
};

/// Writes the simulated run (all its steps) in the sequence layout, with ground truth.
void write_koala_sequence(KoalaSimSource& source, const std::filesystem::path& folder);

}  // namespace ekfslam::pipelines
