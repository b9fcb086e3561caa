#include "ekfslam/sim/swing_sequence.hpp"

#include <fmt/format.h>

#include <chrono>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <stdexcept>

#include "ekfslam/io/swing_truth.hpp"
#include "ekfslam/io/trajectory_io.hpp"

namespace ekfslam::sim {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

void write_text(const fs::path& file, const std::string& text) {
  std::ofstream stream(file);
  if (!stream)
    throw std::runtime_error(fmt::format("{}: cannot open file for writing", file.string()));
  stream << text;
  stream.flush();
  if (!stream) throw std::runtime_error(fmt::format("{}: write failed", file.string()));
}

json matrix_json(const Eigen::Matrix3d& m) {
  json rows = json::array();
  for (int r = 0; r < 3; ++r) rows.push_back({m(r, 0), m(r, 1), m(r, 2)});
  return rows;
}
json vector_json(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }

}  // namespace

SwingSequenceOptions SwingSequenceOptions::from_seed(std::uint64_t seed, SwingProfileKind profile) {
  SwingSequenceOptions o;
  o.render = SwingRenderOptions::from_seed(seed);
  o.profile = profile;
  o.profile_options.seed = seed;
  return o;
}

json swing_render_json(const SwingSequenceOptions& options, const SwingProfile& profile,
                       const SwingRenderer& renderer) {
  const SwingRenderOptions& r = options.render;
  const SwingSceneOptions& s = r.scene;
  const SwingProfileOptions& p = options.profile_options;
  json j;
  j["generator"] = "ekfslam render-swing (src/ekfslam/sim/swing_*)";
  j["seed"] = r.seed;
  j["frames"] = profile.angles_deg.size();
  j["stereo"] = {{"width", r.rig.width}, {"height", r.rig.height}, {"f_px", r.rig.f},
                 {"cx", r.rig.cx},       {"cy", r.rig.cy},         {"baseline_m", r.rig.baseline}};
  const Eigen::Isometry3d camera0 =
      renderer.camera_in_carbody(profile.angles_deg.empty() ? 0.0 : profile.angles_deg.front());
  j["mount"] = {{"radius_m", r.mount.radius_m},
                {"height_m", r.mount.height_m},
                {"azimuth_deg", r.mount.azimuth_deg},
                {"pitch_deg", r.mount.pitch_deg},
                {"yaw_deg", r.mount.yaw_deg},
                {"roll_deg", r.mount.roll_deg},
                {"rotation_house_camera", matrix_json(r.mount.rotation_house_camera())},
                {"position_house_m", vector_json(r.mount.position_house())},
                {"frame0_left_camera_in_carbody",
                 {{"rotation", matrix_json(camera0.linear())},
                  {"translation_m", vector_json(camera0.translation())}}}};
  j["sun"] = {{"elevation_deg", r.lighting.sun_elevation_deg},
              {"azimuth_deg", r.lighting.sun_azimuth_deg},
              {"direction_carbody", vector_json(r.lighting.sun_direction())},
              {"irradiance", r.lighting.sun_irradiance},
              {"sky_irradiance", r.lighting.sky_irradiance},
              {"ground_bounce", r.lighting.ground_bounce},
              {"sky_radiance", r.lighting.sky_radiance},
              {"angular_radius_deg", r.lighting.sun_angular_radius_deg}};
  j["exposure"] = {{"automatic", r.exposure.automatic},
                   {"target_mean_grey", r.exposure.target_mean_grey},
                   {"adaptation_per_frame", r.exposure.adaptation},
                   {"fixed_gain", r.exposure.fixed_gain},
                   {"min_gain", r.exposure.min_gain},
                   {"max_gain", r.exposure.max_gain}};
  j["noise"] = {{"read_noise_dn", r.noise.read_noise_dn},
                {"shot_noise_dn2_per_dn", r.noise.shot_noise_dn2_per_dn}};
  j["texture"] = {{"seed", s.texture_seed},
                  {"texel_size_m", s.texel_size_m},
                  {"ground_texel_size_m", s.ground_texel_size_m},
                  {"contrast", s.texture_contrast},
                  {"paint_marks_per_m2", s.paint_marks_per_m2},
                  {"bolt_spacing_m", s.bolt_spacing_m},
                  {"dirt_amount", s.dirt_amount},
                  {"gravel_density", s.gravel_density},
                  {"texels", renderer.scene().texel_count()}};
  j["geometry"] = {
      {"track",
       {{"length", s.track_length},
        {"width", s.track_width},
        {"height", s.track_height},
        {"inner_y", s.track_inner_y},
        {"shoe_pitch", s.shoe_pitch}}},
      {"frame", {{"half_x", s.frame_half_x}, {"bottom_z", s.frame_bottom_z}}},
      {"centre_body", {{"radius", s.body_radius}, {"top_z", s.body_top_z}}},
      {"swing_gear",
       {{"radius", s.ring_radius}, {"top_z", s.ring_top_z}, {"tooth_pitch", s.tooth_pitch}}},
      {"centre_pin", {{"radius", s.pin_radius}}},
      {"house",
       {{"floor_z", s.house_floor_z},
        {"top_z", s.house_top_z},
        {"min_x", s.house_min_x},
        {"max_x", s.house_max_x},
        {"half_y", s.house_half_y}}},
      {"walkway",
       {{"width", s.walkway_width},
        {"z", s.walkway_z},
        {"grating_pitch_x", s.grating_pitch_x},
        {"grating_pitch_y", s.grating_pitch_y},
        {"grating_bar_x", s.grating_bar_x},
        {"grating_bar_y", s.grating_bar_y}}},
      {"handrail",
       {{"top_height", s.rail_top_height},
        {"mid_height", s.rail_mid_height},
        {"rail_radius", s.rail_radius},
        {"post_radius", s.post_radius},
        {"post_spacing", s.post_spacing}}}};
  json moves = json::array();
  for (const SwingMove& m : profile.moves) {
    moves.push_back({{"start_s", m.start_s},
                     {"duration_s", m.duration_s},
                     {"from_deg", m.from_deg},
                     {"to_deg", m.to_deg},
                     {"peak_rate_deg_s", m.peak_rate_deg_s},
                     {"accel_deg_s2", m.accel_deg_s2}});
  }
  j["profile"] = {{"kind", options.angles_deg.empty() ? to_string(profile.kind) : "explicit"},
                  {"seed", p.seed},
                  {"frames_per_second", profile.frames_per_second},
                  {"calibration_amplitude_deg", p.calibration_amplitude_deg},
                  {"calibration_rate_deg_s", p.calibration_rate_deg_s},
                  {"rate_range_deg_s", {p.min_rate_deg_s, p.max_rate_deg_s}},
                  {"accel_range_deg_s2", {p.min_accel_deg_s2, p.max_accel_deg_s2}},
                  {"revolutions_each_way", p.revolutions},
                  {"dig_dump_cycles", p.dig_dump_cycles},
                  {"dump_angle_range_deg", {p.min_dump_angle_deg, p.max_dump_angle_deg}},
                  {"max_frames", options.max_frames},
                  {"moves", moves}};
  j["supersample_edges"] = r.supersample_edges;
  return j;
}

SwingSequenceSummary write_swing_sequence(const fs::path& directory,
                                          const SwingSequenceOptions& options) {
  SwingProfile profile;
  if (options.angles_deg.empty()) {
    SwingProfileOptions profile_options = options.profile_options;
    if (options.max_frames > 0) profile_options.max_frames = options.max_frames;
    profile = make_swing_profile(options.profile, profile_options);
  } else {
    profile.kind = options.profile;
    profile.frames_per_second = options.profile_options.frames_per_second;
    profile.angles_deg = options.angles_deg;
    if (options.max_frames > 0 &&
        profile.angles_deg.size() > static_cast<std::size_t>(options.max_frames)) {
      profile.angles_deg.resize(static_cast<std::size_t>(options.max_frames));
    }
  }
  if (profile.angles_deg.empty()) throw std::invalid_argument("write_swing_sequence: no frames");

  SwingSequenceSummary summary;
  const auto setup_start = Clock::now();
  SwingRenderer renderer(options.render);
  summary.scene_setup_s = seconds_since(setup_start);

  fs::create_directories(directory / "image_0");
  fs::create_directories(directory / "image_1");
  const vision::RectifiedStereo& rig = options.render.rig;
  write_text(directory / "calib.txt", fmt::format("P0: {:e} 0 {:e} {:e} 0 {:e} {:e} 0 0 0 1 0\n"
                                                  "P1: {:e} 0 {:e} {:e} 0 {:e} {:e} 0 0 0 1 0\n",
                                                  rig.f, rig.cx, 0.0, rig.f, rig.cy, rig.f, rig.cx,
                                                  -rig.f * rig.baseline, rig.f, rig.cy));

  const double reference = profile.angles_deg.front();
  const double fps = profile.frames_per_second;
  Trajectory poses;
  std::vector<io::SwingTruthSample> truth;
  std::string times, exposure = "# frame gain mean_grey saturated_fraction supersampled_fraction\n";
  const std::vector<int> png = {cv::IMWRITE_PNG_COMPRESSION, options.png_compression};
  double render_s = 0.0, write_s = 0.0;
  const int total = static_cast<int>(profile.angles_deg.size());
  for (int k = 0; k < total; ++k) {
    const double angle = profile.angles_deg[static_cast<std::size_t>(k)];
    const double time = k / fps;
    const auto render_start = Clock::now();
    const SwingStereoFrame frame = renderer.render(angle, k);
    render_s += seconds_since(render_start);
    const auto write_start = Clock::now();
    const std::string name = fmt::format("{:06d}.png", k);
    if (!cv::imwrite((directory / "image_0" / name).string(), frame.left, png) ||
        !cv::imwrite((directory / "image_1" / name).string(), frame.right, png)) {
      throw std::runtime_error(fmt::format("{}: cannot write {}", directory.string(), name));
    }
    write_s += seconds_since(write_start);
    poses.push_back({time, renderer.left_camera_relative(angle, reference)});
    truth.push_back({k, time, angle});
    times += fmt::format("{:e}\n", time);
    exposure += fmt::format("{} {:.4f} {:.2f} {:.5f} {:.5f}\n", k, frame.gain, frame.mean_grey,
                            frame.saturated_fraction, frame.supersampled_fraction);
    if (options.progress) options.progress(k + 1, total, 1000.0 * render_s / (k + 1));
  }
  write_text(directory / "times.txt", times);
  write_text(directory / "exposure.txt", exposure);
  write_kitti_trajectory(directory / "poses.txt", poses);
  io::write_swing_truth(directory / "swing.txt", truth);
  io::write_swing_axis(directory / "axis.txt", renderer.axis_in_camera(reference));

  summary.frames = total;
  summary.render_ms_per_frame = 1000.0 * render_s / total;
  summary.write_ms_per_frame = 1000.0 * write_s / total;
  summary.angles_deg = profile.angles_deg;
  json j = swing_render_json(options, profile, renderer);
  j["timing"] = {{"scene_setup_s", summary.scene_setup_s},
                 {"render_ms_per_frame", summary.render_ms_per_frame},
                 {"write_ms_per_frame", summary.write_ms_per_frame},
                 {"threads", options.render.threads}};
  write_text(directory / "render.json", j.dump(2) + "\n");
  return summary;
}

}  // namespace ekfslam::sim
