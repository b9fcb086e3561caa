#pragma once
// A simulator of its own for the KOALA robot's waypoint mapping (KOALA paper,
// section 8.4): the 2 m x 2 m arena with the paper's 20 cm floor grid, textured boxes
// and wall posters at known positions (deterministic from a seed), the differential-
// drive robot driven through waypoints by rotate-then-translate steps (the paper never
// rotates and translates at once) with noisy wheel encoders, and the pan-tilt-vergence
// stereo head rendering grey images by ray casting. Every pixel's 3D surface point is
// known exactly: the ground truth of the landmarks.
//
// World frame: x, y on the floor (the grid spans [-1, 1]^2), z up. Textures are
// procedural and band-limited (two octaves of smooth value noise, 3.5 cm and 1.4 cm
// cells, through a soft contrast curve), rich in corners for the Shi-Tomasi windows and
// coarse enough that one ray per pixel renders them without visible aliasing at the
// arena's distances (1.4 cm is >= 2.8 px at 2.5 m with f = 500 px).

#include <Eigen/Core>
#include <cstdint>
#include <opencv2/core.hpp>
#include <optional>
#include <random>
#include <vector>

#include "ekfslam/models/diff_drive_arc.hpp"
#include "ekfslam/vision/active_head.hpp"

namespace ekfslam::sim {

/// A box standing on the floor: centre of its footprint, yaw, size (x, y, height).
struct ArenaBox {
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  double yaw = 0.0;
  Eigen::Vector3d size = Eigen::Vector3d::Constant(0.2);
  std::uint32_t texture_seed = 0;
};

/// A poster on a wall: wall 0..3 = +x, +y, -x, -y; u the horizontal position along the
/// wall (world y for the x walls, world x for the y walls), z its centre's height.
struct ArenaPoster {
  int wall = 0;
  double u = 0.0;
  double z = 0.4;
  double width = 0.4;
  double height = 0.3;
  std::uint32_t texture_seed = 0;
};

struct KoalaArenaConfig {
  std::uint64_t seed = 1;
  double grid_half_extent = 1.0;  ///< the grid covers [-1, 1]^2 (m)
  double grid_spacing = 0.2;      ///< the paper's 20 cm squares
  double grid_line_width = 0.015;
  double wall_half_extent = 1.5;  ///< walls at x, y = +-1.5 m
  double wall_height = 0.8;
  int box_count = 7;
  int posters_per_wall = 3;
  /// Boxes keep this much free floor (m) on either side of the path between waypoints,
  /// beyond the robot's half width (KOALA is 32 cm square).
  double path_clearance = 0.12;
  double robot_half_width = 0.16;
  /// Start pose (x, y, phi): the paper's (-100 cm, 0, 0 deg).
  Eigen::Vector3d initial_pose = Eigen::Vector3d(-1.0, 0.0, 0.0);
  /// Waypoints after the start; empty: a default loop through the arena.
  std::vector<Eigen::Vector2d> waypoints;
};

/// The waypoints the simulator uses when none are given.
std::vector<Eigen::Vector2d> default_koala_waypoints();

struct RayHit {
  double distance = 0.0;  ///< along the unit direction (m)
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
  float intensity = 0.0F;  ///< grey level 0..255
};

class KoalaArena {
 public:
  /// Boxes placed at random (from the seed) inside the grid, clear of the path.
  /// Throws std::invalid_argument for bad sizes or if the boxes cannot be placed.
  static KoalaArena generate(const KoalaArenaConfig& config);

  const KoalaArenaConfig& config() const { return config_; }
  const std::vector<ArenaBox>& boxes() const { return boxes_; }
  const std::vector<ArenaPoster>& posters() const { return posters_; }
  const std::vector<Eigen::Vector2d>& waypoints() const { return waypoints_; }

  /// First surface along origin + t * direction (direction need not be unit), or nothing
  /// when the ray leaves the room above the walls (the uniform ceiling).
  std::optional<RayHit> cast(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction) const;
  /// Grey level of the ray: its hit's intensity or the ceiling's.
  float radiance(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction) const;

 private:
  KoalaArenaConfig config_;
  std::vector<ArenaBox> boxes_;
  std::vector<double> box_cos_, box_sin_;  // of each box's yaw
  std::vector<ArenaPoster> posters_;
  std::vector<Eigen::Vector2d> waypoints_;
};

/// Procedural texture (grey level) at face coordinates (u, v) in metres.
float rich_texture(double u, double v, std::uint32_t seed);

struct KoalaRobotConfig {
  /// KOALA's wheels (radius, track width) for eqs. 8.2, 8.3.
  models::WheelGeometry wheels{0.04, 0.30};
  double translation_step = 0.10;                 ///< m per move (Step 2)
  double max_rotation_step = 0.7853981633974483;  ///< rad per move (45 deg)
  /// Encoder error per unit displacement and rotation (section 8.2).
  models::DiffDriveNoise encoder_noise{0.02, 0.02};
  /// Heading error while driving straight (rad per m), which the paper's Q lacks.
  double heading_std_per_metre = 0.005;
  /// Motion speeds that define real time: KOALA's rated top speed is 0.6 m/s; a lab
  /// robot mapping with a camera drives slower.
  double translation_speed = 0.2;              ///< m/s
  double rotation_speed = 0.7853981633974483;  ///< rad/s (45 deg/s)
};

struct KoalaHeadConfig {
  vision::HeadGeometry geometry{0.30, 0.12, 0.03};
  double focal_length = 500.0;  ///< px (a 65 deg horizontal field of view at 640 px)
  int width = 640;
  int height = 480;
  double tilt = -0.15;                    ///< rad, looking slightly down at the grid
  double fixation_distance = 1.0;         ///< m, the vergence of both cameras
  double pan_angle = 0.7853981633974483;  ///< theta of Algorithm 8.1 (45 deg)
  double image_noise_sigma = 1.0;         ///< grey levels of sensor noise (0: none)
  int supersample = 1;                    ///< rays per pixel side (1: one ray per pixel)

  vision::PinholeCamera camera() const;
  vision::ActiveHead head() const;
  /// The three head poses of Steps 3-5: pan 0, +theta, -theta.
  std::vector<vision::HeadAngles> pan_positions() const;
};

/// One motion of the robot: what it was told, what it did, what its encoders said.
struct KoalaMotion {
  Eigen::Vector2d true_arc = Eigen::Vector2d::Zero();         ///< (s, theta)
  Eigen::Vector2d wheel_rotations = Eigen::Vector2d::Zero();  ///< encoder (left, right), rad
  Eigen::Vector2d odometry_arc = Eigen::Vector2d::Zero();     ///< from the encoders (8.2, 8.3)
  Eigen::Vector3d true_pose = Eigen::Vector3d::Zero();        ///< after the motion
  double duration = 0.0;                                      ///< s at the configured speeds
  int waypoint = 0;  ///< index of the waypoint being driven to
};

/// Rotate-then-translate through the waypoints in steps of at most translation_step and
/// max_rotation_step; encoder readings with the configured noise, drawn from `seed`.
std::vector<KoalaMotion> plan_koala_motion(const Eigen::Vector3d& initial_pose,
                                           const std::vector<Eigen::Vector2d>& waypoints,
                                           const KoalaRobotConfig& config, std::uint64_t seed);

/// A camera of the head in the world frame for the robot at `pose`.
vision::CameraPose world_camera_pose(const Eigen::Vector3d& robot_pose,
                                     const vision::CameraPose& camera_in_robot);

/// Renders the camera's 8-bit grey image by ray casting (pinhole, `supersample`^2 rays
/// per pixel, Gaussian sensor noise of `noise_sigma` grey levels from `rng`).
cv::Mat render_koala_image(const KoalaArena& arena, const vision::PinholeCamera& camera,
                           const vision::CameraPose& world_pose, double noise_sigma,
                           int supersample, std::mt19937_64& rng);

/// The surface point seen at a pixel (ground truth), or nothing (ceiling).
std::optional<Eigen::Vector3d> koala_surface_point(const KoalaArena& arena,
                                                   const vision::PinholeCamera& camera,
                                                   const vision::CameraPose& world_pose,
                                                   const Eigen::Vector2d& pixel);

}  // namespace ekfslam::sim
