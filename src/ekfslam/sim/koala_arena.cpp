#include "ekfslam/sim/koala_arena.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>

#include "ekfslam/core/angles.hpp"

namespace ekfslam::sim {
namespace {

constexpr double kInfinity = std::numeric_limits<double>::infinity();
constexpr float kCeiling = 205.0F;

std::uint32_t hash32(std::uint32_t x) {
  // lowbias32 (Wellons): a well-mixed integer hash for value noise.
  x ^= x >> 16;
  x *= 0x7feb352dU;
  x ^= x >> 15;
  x *= 0x846ca68bU;
  x ^= x >> 16;
  return x;
}

double lattice_value(std::int64_t ix, std::int64_t iy, std::uint32_t seed) {
  const auto ux = static_cast<std::uint32_t>(ix & 0xffffffff);
  const auto uy = static_cast<std::uint32_t>(iy & 0xffffffff);
  const std::uint32_t h = hash32(ux * 0x9E3779B1U ^ hash32(uy + 0x632BE5ABU * (seed + 1U)));
  return static_cast<double>(h) * (1.0 / 4294967296.0);
}

// Smooth (C1) value noise in [0, 1] with unit cells.
double value_noise(double x, double y, std::uint32_t seed) {
  const double fx = std::floor(x);
  const double fy = std::floor(y);
  const auto ix = static_cast<std::int64_t>(fx);
  const auto iy = static_cast<std::int64_t>(fy);
  const double tx = x - fx;
  const double ty = y - fy;
  const double sx = tx * tx * (3.0 - 2.0 * tx);
  const double sy = ty * ty * (3.0 - 2.0 * ty);
  const double a = lattice_value(ix, iy, seed);
  const double b = lattice_value(ix + 1, iy, seed);
  const double c = lattice_value(ix, iy + 1, seed);
  const double d = lattice_value(ix + 1, iy + 1, seed);
  return (a + (b - a) * sx) + ((c + (d - c) * sx) - (a + (b - a) * sx)) * sy;
}

double smoothstep(double edge0, double edge1, double x) {
  const double t = std::clamp((x - edge0) / (edge1 - edge0), 0.0, 1.0);
  return t * t * (3.0 - 2.0 * t);
}

float plain_wall_texture(double u, double v) {
  return static_cast<float>(125.0 + 30.0 * (value_noise(u / 0.12, v / 0.12, 991U) - 0.5));
}

double distance_to_segment(const Eigen::Vector2d& p, const Eigen::Vector2d& a,
                           const Eigen::Vector2d& b) {
  const Eigen::Vector2d ab = b - a;
  const double t = std::clamp((p - a).dot(ab) / std::max(ab.squaredNorm(), 1e-12), 0.0, 1.0);
  return (p - (a + t * ab)).norm();
}

}  // namespace

float rich_texture(double u, double v, std::uint32_t seed) {
  const double n = 0.6 * value_noise(u / 0.035, v / 0.035, seed) +
                   0.4 * value_noise(u / 0.014 + 17.3, v / 0.014 - 5.1, seed ^ 0x5bd1e995U);
  const double t = 0.5 + 0.5 * std::tanh(6.0 * (n - 0.5));
  return static_cast<float>(25.0 + 205.0 * t);
}

std::vector<Eigen::Vector2d> default_koala_waypoints() {
  return {{0.4, 0.0}, {0.4, 0.6}, {-0.6, 0.6}, {-0.6, -0.5}, {0.3, -0.5}};
}

KoalaArena KoalaArena::generate(const KoalaArenaConfig& config) {
  if (!(config.grid_half_extent > 0.0) || !(config.grid_spacing > 0.0) ||
      !(config.wall_half_extent > config.grid_half_extent) || !(config.wall_height > 0.0) ||
      config.box_count < 0 || config.posters_per_wall < 0) {
    throw std::invalid_argument("KoalaArena: bad arena sizes");
  }
  KoalaArena arena;
  arena.config_ = config;
  arena.waypoints_ = config.waypoints.empty() ? default_koala_waypoints() : config.waypoints;
  std::vector<Eigen::Vector2d> path{config.initial_pose.head<2>()};
  path.insert(path.end(), arena.waypoints_.begin(), arena.waypoints_.end());

  std::mt19937_64 rng(config.seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const double reach = config.grid_half_extent - 0.1;
  int attempts = 0;
  while (static_cast<int>(arena.boxes_.size()) < config.box_count) {
    if (++attempts > 20000) throw std::invalid_argument("KoalaArena: cannot place the boxes");
    ArenaBox box;
    box.size =
        Eigen::Vector3d(0.12 + 0.22 * unit(rng), 0.12 + 0.22 * unit(rng), 0.12 + 0.33 * unit(rng));
    box.centre = Eigen::Vector2d(-reach + 2 * reach * unit(rng), -reach + 2 * reach * unit(rng));
    box.yaw = std::numbers::pi * (unit(rng) - 0.5);
    box.texture_seed = static_cast<std::uint32_t>(rng());
    const double radius = 0.5 * box.size.head<2>().norm();
    bool clear = true;
    for (std::size_t i = 0; i + 1 < path.size() && clear; ++i) {
      clear = distance_to_segment(box.centre, path[i], path[i + 1]) >
              radius + config.robot_half_width + config.path_clearance;
    }
    for (const ArenaBox& other : arena.boxes_) {
      if (!clear) break;
      clear =
          (other.centre - box.centre).norm() > radius + 0.5 * other.size.head<2>().norm() + 0.05;
    }
    if (clear) {
      arena.boxes_.push_back(box);
      arena.box_cos_.push_back(std::cos(box.yaw));
      arena.box_sin_.push_back(std::sin(box.yaw));
    }
  }
  const double wall = config.wall_half_extent;
  for (int w = 0; w < 4; ++w) {
    for (int p = 0; p < config.posters_per_wall; ++p) {
      ArenaPoster poster;
      poster.wall = w;
      poster.width = 0.3 + 0.25 * unit(rng);
      poster.height = 0.22 + 0.2 * unit(rng);
      const double slot = 2.0 * wall / config.posters_per_wall;
      poster.u = -wall + slot * (p + 0.5) + (slot - poster.width) * 0.4 * (unit(rng) - 0.5);
      poster.z = 0.18 + poster.height / 2 + 0.25 * unit(rng);
      poster.z = std::min(poster.z, config.wall_height - poster.height / 2 - 0.02);
      poster.texture_seed = static_cast<std::uint32_t>(rng());
      arena.posters_.push_back(poster);
    }
  }
  return arena;
}

std::optional<RayHit> KoalaArena::cast(const Eigen::Vector3d& origin,
                                       const Eigen::Vector3d& direction_in) const {
  const double norm = direction_in.norm();
  if (!(norm > 0.0)) return std::nullopt;
  const Eigen::Vector3d d = direction_in / norm;
  double best = kInfinity;
  float intensity = kCeiling;

  // The room: floor, then the walls (from inside).
  const double wall = config_.wall_half_extent;
  if (d.z() < 0.0) {
    const double t = -origin.z() / d.z();
    const Eigen::Vector3d p = origin + t * d;
    if (t > 0.0 && std::abs(p.x()) <= wall && std::abs(p.y()) <= wall) {
      best = t;
      double shade = 150.0 + 40.0 * (value_noise(p.x() / 0.05, p.y() / 0.05, 77U) - 0.5);
      const double g = config_.grid_half_extent + 0.5 * config_.grid_line_width;
      if (std::abs(p.x()) <= g && std::abs(p.y()) <= g) {
        const double s = config_.grid_spacing;
        const double dx = std::abs(p.x() / s - std::round(p.x() / s)) * s;
        const double dy = std::abs(p.y() / s - std::round(p.y() / s)) * s;
        const double half = 0.5 * config_.grid_line_width;
        const double line = 1.0 - smoothstep(half - 0.002, half + 0.002, std::min(dx, dy));
        shade = shade + (45.0 - shade) * line;
      }
      intensity = static_cast<float>(shade);
    }
  }
  for (int w = 0; w < 4; ++w) {
    const int axis = w % 2;
    const double sign = w < 2 ? 1.0 : -1.0;
    const double dc = d(axis);
    if (dc * sign <= 0.0) continue;
    const double t = (sign * wall - origin(axis)) / dc;
    if (!(t > 0.0) || t >= best) continue;
    const Eigen::Vector3d p = origin + t * d;
    const double u = p(1 - axis);
    if (p.z() < 0.0 || p.z() > config_.wall_height || std::abs(u) > wall) continue;
    best = t;
    intensity = plain_wall_texture(u + 7.0 * w, p.z());
    for (const ArenaPoster& poster : posters_) {
      if (poster.wall != w) continue;
      if (std::abs(u - poster.u) <= poster.width / 2 &&
          std::abs(p.z() - poster.z) <= poster.height / 2) {
        intensity = rich_texture(u, p.z(), poster.texture_seed);
      }
    }
  }

  for (std::size_t b = 0; b < boxes_.size(); ++b) {
    const ArenaBox& box = boxes_[b];
    const double c = box_cos_[b];
    const double s = box_sin_[b];
    const double rx = origin.x() - box.centre.x();
    const double ry = origin.y() - box.centre.y();
    const Eigen::Vector3d o(c * rx + s * ry, -s * rx + c * ry, origin.z());
    const Eigen::Vector3d v(c * d.x() + s * d.y(), -s * d.x() + c * d.y(), d.z());
    const Eigen::Vector3d lo(-box.size.x() / 2, -box.size.y() / 2, 0.0);
    const Eigen::Vector3d hi(box.size.x() / 2, box.size.y() / 2, box.size.z());
    double t_near = -kInfinity;
    double t_far = kInfinity;
    int face_axis = -1;
    bool miss = false;
    for (int a = 0; a < 3; ++a) {
      if (std::abs(v(a)) < 1e-15) {
        if (o(a) < lo(a) || o(a) > hi(a)) miss = true;
        continue;
      }
      double t0 = (lo(a) - o(a)) / v(a);
      double t1 = (hi(a) - o(a)) / v(a);
      if (t0 > t1) std::swap(t0, t1);
      if (t0 > t_near) {
        t_near = t0;
        face_axis = a;
      }
      t_far = std::min(t_far, t1);
    }
    if (miss || t_near > t_far || !(t_near > 0.0) || t_near >= best || face_axis < 0) continue;
    best = t_near;
    const Eigen::Vector3d q = o + t_near * v;
    const bool positive = v(face_axis) < 0.0;
    const std::uint32_t face_seed =
        box.texture_seed +
        0x9E3779B9U * static_cast<std::uint32_t>(2 * face_axis + (positive ? 1 : 0));
    float value = 0.0F;
    float shade = 1.0F;
    if (face_axis == 0) {
      value = rich_texture(q.y(), q.z(), face_seed);
      shade = 0.92F;
    } else if (face_axis == 1) {
      value = rich_texture(q.x(), q.z(), face_seed);
      shade = 0.82F;
    } else {
      value = rich_texture(q.x(), q.y(), face_seed);
    }
    intensity = value * shade;
  }
  if (best == kInfinity) return std::nullopt;
  return RayHit{best, origin + best * d, intensity};
}

float KoalaArena::radiance(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction) const {
  const std::optional<RayHit> hit = cast(origin, direction);
  return hit ? hit->intensity : kCeiling;
}

vision::PinholeCamera KoalaHeadConfig::camera() const {
  return vision::PinholeCamera(focal_length, focal_length, 0.5 * (width - 1), 0.5 * (height - 1),
                               width, height);
}

vision::ActiveHead KoalaHeadConfig::head() const {
  return vision::ActiveHead(geometry, camera(), camera());
}

std::vector<vision::HeadAngles> KoalaHeadConfig::pan_positions() const {
  const vision::ActiveHead h = head();
  const double vergence = h.vergence_for_fixation(fixation_distance);
  std::vector<vision::HeadAngles> angles;
  for (const double pan : {0.0, pan_angle, -pan_angle}) {
    angles.push_back(vision::HeadAngles{pan, tilt, vergence, vergence});
  }
  return angles;
}

std::vector<KoalaMotion> plan_koala_motion(const Eigen::Vector3d& initial_pose,
                                           const std::vector<Eigen::Vector2d>& waypoints,
                                           const KoalaRobotConfig& config, std::uint64_t seed) {
  if (!(config.translation_step > 0.0) || !(config.max_rotation_step > 0.0) ||
      !(config.translation_speed > 0.0) || !(config.rotation_speed > 0.0) ||
      !(config.heading_std_per_metre >= 0.0)) {
    throw std::invalid_argument("plan_koala_motion: steps, speeds and noise must be positive");
  }
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  const models::DiffDriveArcModel model;
  std::vector<KoalaMotion> motions;
  Eigen::Vector3d pose = initial_pose;
  const auto move = [&](const Eigen::Vector2d& arc, int waypoint) {
    KoalaMotion m;
    m.true_arc = arc;
    m.waypoint = waypoint;
    const Eigen::Matrix2d cov = config.encoder_noise.covariance(arc);
    const double heading_std = config.heading_std_per_metre * std::abs(arc(0));
    m.odometry_arc =
        arc + Eigen::Vector2d(std::sqrt(cov(0, 0)) * normal(rng),
                              std::sqrt(cov(1, 1) + heading_std * heading_std) * normal(rng));
    // Encoder readings that give the odometry arc through eqs. 8.2, 8.3.
    const double r = config.wheels.wheel_radius;
    const double b = config.wheels.wheel_base;
    m.wheel_rotations = Eigen::Vector2d((m.odometry_arc(0) - m.odometry_arc(1) * b / 2) / r,
                                        (m.odometry_arc(0) + m.odometry_arc(1) * b / 2) / r);
    m.odometry_arc =
        models::arc_from_wheel_rotations(m.wheel_rotations(0), m.wheel_rotations(1), config.wheels);
    pose = model.predict(pose, arc);
    m.true_pose = pose;
    m.duration =
        std::abs(arc(0)) / config.translation_speed + std::abs(arc(1)) / config.rotation_speed;
    motions.push_back(m);
  };
  for (std::size_t w = 0; w < waypoints.size(); ++w) {
    const Eigen::Vector2d delta = waypoints[w] - pose.head<2>();
    const double distance = delta.norm();
    if (distance < 1e-9) continue;
    const double turn = wrap_angle(std::atan2(delta.y(), delta.x()) - pose(2));
    const int rotations =
        static_cast<int>(std::ceil(std::abs(turn) / config.max_rotation_step - 1e-9));
    for (int k = 0; k < rotations; ++k) move({0.0, turn / rotations}, static_cast<int>(w));
    const int translations = static_cast<int>(std::ceil(distance / config.translation_step - 1e-9));
    for (int k = 0; k < translations; ++k) {
      // Re-aim at the waypoint: the chord of a straight move ends where it points.
      const double remaining = (waypoints[w] - pose.head<2>()).norm();
      move({std::min(config.translation_step, remaining), 0.0}, static_cast<int>(w));
    }
  }
  return motions;
}

vision::CameraPose world_camera_pose(const Eigen::Vector3d& robot_pose,
                                     const vision::CameraPose& camera_in_robot) {
  const double c = std::cos(robot_pose(2));
  const double s = std::sin(robot_pose(2));
  Eigen::Matrix3d R;
  R << c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0;
  vision::CameraPose pose;
  pose.rotation = R * camera_in_robot.rotation;
  pose.centre = Eigen::Vector3d(robot_pose(0), robot_pose(1), 0.0) + R * camera_in_robot.centre;
  return pose;
}

cv::Mat render_koala_image(const KoalaArena& arena, const vision::PinholeCamera& camera,
                           const vision::CameraPose& world_pose, double noise_sigma,
                           int supersample, std::mt19937_64& rng) {
  if (supersample < 1) throw std::invalid_argument("render_koala_image: supersample must be >= 1");
  cv::Mat image(camera.height(), camera.width(), CV_8U);
  std::normal_distribution<double> noise(0.0, 1.0);
  const Eigen::Matrix3d& R = world_pose.rotation;
  const double inv_fx = 1.0 / camera.fx();
  const double inv_fy = 1.0 / camera.fy();
  const int n = supersample;
  const double inv_samples = 1.0 / (n * n);
  for (int row = 0; row < camera.height(); ++row) {
    auto* out = image.ptr<std::uint8_t>(row);
    for (int col = 0; col < camera.width(); ++col) {
      double sum = 0.0;
      for (int sy = 0; sy < n; ++sy) {
        for (int sx = 0; sx < n; ++sx) {
          const double u = col + (sx + 0.5) / n - 0.5;
          const double v = row + (sy + 0.5) / n - 0.5;
          const Eigen::Vector3d ray((u - camera.cx()) * inv_fx, (v - camera.cy()) * inv_fy, 1.0);
          sum += static_cast<double>(arena.radiance(world_pose.centre, R * ray));
        }
      }
      double value = sum * inv_samples;
      if (noise_sigma > 0.0) value += noise_sigma * noise(rng);
      out[col] = static_cast<std::uint8_t>(std::clamp(std::lround(value), 0L, 255L));
    }
  }
  return image;
}

std::optional<Eigen::Vector3d> koala_surface_point(const KoalaArena& arena,
                                                   const vision::PinholeCamera& camera,
                                                   const vision::CameraPose& world_pose,
                                                   const Eigen::Vector2d& pixel) {
  const Eigen::Vector3d ray((pixel.x() - camera.cx()) / camera.fx(),
                            (pixel.y() - camera.cy()) / camera.fy(), 1.0);
  const std::optional<RayHit> hit = arena.cast(world_pose.centre, world_pose.rotation * ray);
  if (!hit) return std::nullopt;
  return hit->point;
}

}  // namespace ekfslam::sim
