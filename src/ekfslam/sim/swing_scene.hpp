#pragma once
// The rope-shovel swing scene of the swing-angle paper, for ray casting (swing renderer):
//
//  carbody frame B (metres, z up, the swing axis is the z axis, ground at z = 0):
//   - ground: gravel and dirt (a periodic tile plus non-periodic low-frequency shading);
//   - two crawler tracks (boxes along x) with track shoes, links and side frames;
//   - the car body frame between them, the centre body (cylinder), the swing-gear ring
//     (cylinder, teeth as texture and shading normal) whose top is the roller path disc,
//     and the centre pin;
//  house frame H (rotates by the swing angle alpha about z: p_B = Rz(alpha) p_H):
//   - the house body (a box above the carbody), its floor seen from below, a mesh
//     walkway (grating with holes) along both sides and handrails (posts, two rails).
//
// Textures are generated procedurally from the seed into mip-mapped texel grids (band
// limited: noise no finer than 4 texels, anti-aliased marks) and sampled with the
// pixel footprint, so nothing aliases at 512x384. Shadows of the house (body: hard; grating,
// rails, posts: soft, the sun disc and the pixel footprint box-filtered analytically)
// and carbody self-shadows are traced per shading point.

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace ekfslam::sim {

struct SwingSceneOptions {
  std::uint64_t texture_seed = 1;
  double texel_size_m = 0.004;         ///< carbody textures
  double ground_texel_size_m = 0.008;  ///< ground tile
  double texture_contrast = 1.0;       ///< scales the fine noise and wear
  double paint_marks_per_m2 = 0.8;     ///< bright/dark paint marks, stencils
  double bolt_spacing_m = 0.18;        ///< bolts along panel seams
  double dirt_amount = 0.5;            ///< 0..1: mud and dust blotches
  double gravel_density = 1.0;         ///< stones per 3 cm cell (0..1)

  // Carbody (frame B).
  double track_length = 9.2, track_width = 1.9, track_height = 1.5, track_inner_y = 2.0;
  double shoe_pitch = 0.40;
  double frame_half_x = 2.6, frame_bottom_z = 0.5;  ///< between the tracks, top at track_height
  double body_radius = 2.2, body_top_z = 2.35;      ///< centre body, on the frame
  double ring_radius = 2.4, ring_top_z = 2.6;       ///< swing gear; its top is the roller path
  double tooth_pitch = 0.10;
  double pin_radius = 0.45;  ///< centre pin, up to the house floor

  // House (frame H).
  double house_floor_z = 3.35, house_top_z = 8.5;
  double house_min_x = -5.5, house_max_x = 3.5, house_half_y = 3.2;
  double walkway_width = 1.2;  ///< outside the house sides, at the floor level
  double walkway_z = 3.32;     ///< grating plane
  double grating_pitch_x = 0.05, grating_pitch_y = 0.05;
  double grating_bar_x = 0.012;  ///< width of the bars that run along y (repeat along x)
  double grating_bar_y = 0.010;
  double rail_top_height = 1.1, rail_mid_height = 0.55;  ///< above the walkway
  double rail_radius = 0.025, post_radius = 0.03, post_spacing = 1.5;

  /// Texture parameters drawn from `seed` (geometry stays at the defaults).
  static SwingSceneOptions from_seed(std::uint64_t seed);
};

/// A mip-mapped grey texture over a rectangle of u x v metres.
class MipTexture {
 public:
  MipTexture() = default;
  MipTexture(int width, int height, double texel_m, bool wrap, std::vector<float> texels);
  /// Trilinear sample at (u, v) metres with a filter of `footprint_m`.
  double sample(double u_m, double v_m, double footprint_m) const;
  int width() const { return levels_.empty() ? 0 : levels_[0].width; }
  int height() const { return levels_.empty() ? 0 : levels_[0].height; }

 private:
  struct Level {
    int width = 0, height = 0;
    double texels_per_m_u = 1.0, texels_per_m_v = 1.0;
    std::vector<float> texels;
  };
  double bilinear(const Level& level, double u_m, double v_m) const;
  std::vector<Level> levels_;
  double texel_m_ = 1.0;
  double inverse_texel_m_ = 1.0;
  bool wrap_ = false;
};

/// Surfaces (texture indices) of the scene.
enum SwingSurface : int {
  kGround = 0,
  kTrackFirst = 1,                 ///< 2 tracks x 6 faces (-x, +x, -y, +y, -z, +z)
  kFrameFirst = kTrackFirst + 12,  ///< car body frame, 6 faces
  kBodySide = kFrameFirst + 6,
  kRingSide,
  kRingTop,
  kPinSide,
  kHouseFloor,
  kSurfaceCount,
};

struct SwingHit {
  double t = 0.0;                                    ///< ray parameter
  Eigen::Vector3d point = Eigen::Vector3d::Zero();   ///< carbody frame
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();  ///< geometric, unit, carbody frame
  int surface = -1;
  double u = 0.0, v = 0.0;  ///< texture coordinates, metres
};

/// What occludes the sun at a point (for the shadow mask and edge supersampling).
struct SunVisibility {
  double visibility = 1.0;  ///< 0 (shadow) .. 1 (lit), soft edges from the sun disc
  bool house_body = false;  ///< hard shadow of the house body
  bool carbody = false;     ///< carbody self-shadow
};

/// Per-frame quantities shared by all rays of a frame (swing angle, sun).
struct SwingFrameContext {
  double swing_rad = 0.0, cos_swing = 1.0, sin_swing = 0.0;
  Eigen::Vector3d sun = Eigen::Vector3d::UnitZ();         ///< carbody frame, unit
  Eigen::Vector3d sun_inverse = Eigen::Vector3d::Ones();  ///< componentwise 1 / sun
  Eigen::Vector3d sun_house = Eigen::Vector3d::UnitZ();   ///< house frame
  Eigen::Vector3d sun_house_inverse = Eigen::Vector3d::Ones();
  double sun_xy2 = 0.0;         ///< sun.x^2 + sun.y^2
  double sun_house_yz = 0.0;    ///< |(s_y, s_z)| in the house frame
  double sun_house_xy = 0.0;    ///< |(s_x, s_y)|
  double penumbra_per_m = 0.0;  ///< width of the sun's blur per metre from the occluder
};

class SwingScene {
 public:
  explicit SwingScene(const SwingSceneOptions& options);

  const SwingSceneOptions& options() const { return options_; }

  /// The context of a frame: house at `swing_rad`, sun towards `sun_dir` (carbody frame,
  /// unit) with an angular radius `sun_radius_rad`.
  static SwingFrameContext frame_context(double swing_rad, const Eigen::Vector3d& sun_dir,
                                         double sun_radius_rad);

  /// Nearest hit of the ray origin + t dir (t > t_min; dir need not be unit) with the
  /// carbody and the house floor; false for the sky.
  bool intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir,
                 const SwingFrameContext& frame, double t_min, SwingHit* hit) const;

  /// Sun visibility at a carbody-frame point with geometric normal `normal`;
  /// `footprint_m` widens the soft edges to the pixel.
  SunVisibility sun_visibility(const Eigen::Vector3d& point, const Eigen::Vector3d& normal,
                               const SwingFrameContext& frame, double footprint_m) const;

  /// Albedo at a hit, filtered with `footprint_m`.
  double albedo(const SwingHit& hit, double footprint_m) const;

  /// Shading normal (the gear teeth tilt it), unit.
  Eigen::Vector3d shading_normal(const SwingHit& hit, double footprint_m) const;

  /// Texels held by all textures (for the report).
  std::size_t texel_count() const;

 private:
  struct Box {
    Eigen::Vector3d lo, hi;
    int first_surface;
  };
  bool carbody_occludes(const Eigen::Vector3d& origin, const SwingFrameContext& frame) const;
  double house_transmission(const Eigen::Vector3d& p_house, const SwingFrameContext& frame,
                            double footprint_m, bool* body) const;

  SwingSceneOptions options_;
  std::vector<Box> boxes_;
  std::vector<MipTexture> textures_;
  std::vector<double> post_x_;
  double ground_shade_seed_ = 0.0;
};

}  // namespace ekfslam::sim
