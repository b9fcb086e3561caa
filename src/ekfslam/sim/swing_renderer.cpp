#include "ekfslam/sim/swing_renderer.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <thread>
#include <vector>

#include "ekfslam/sim/swing_random.hpp"

namespace ekfslam::sim {
namespace {

constexpr double kPi = std::numbers::pi;
double rad(double deg) { return deg * kPi / 180.0; }

Eigen::Matrix3d rot_z(double angle) {
  return Eigen::AngleAxisd(angle, Eigen::Vector3d::UnitZ()).toRotationMatrix();
}

/// Runs body(row_begin, row_end) over `rows` split into `threads` contiguous bands.
template <typename Body>
void parallel_rows(int rows, int threads, Body&& body) {
  threads = std::clamp(threads, 1, std::max(1, rows));
  if (threads == 1) {
    body(0, rows);
    return;
  }
  std::vector<std::thread> workers;
  for (int k = 0; k < threads; ++k) {
    const int begin = rows * k / threads, end = rows * (k + 1) / threads;
    workers.emplace_back([&body, begin, end] { body(begin, end); });
  }
  for (std::thread& w : workers) w.join();
}

/// Approximately standard normal from four uniforms (cheap; tails end at +/-3.5).
double fast_normal(SplitMix64& random) {
  const std::uint64_t bits = random.next();
  double sum = 0.0;
  for (int k = 0; k < 4; ++k) {
    sum += static_cast<double>((bits >> (16 * k)) & 0xffffU) * (1.0 / 65536.0);
  }
  return (sum - 2.0) * 1.7320508075688772;  // variance of a sum of 4 uniforms is 1/3
}

}  // namespace

Eigen::Matrix3d SwingCameraMount::rotation_house_camera() const {
  const double azimuth = rad(azimuth_deg);
  const Eigen::Vector3d inwards(-std::cos(azimuth), -std::sin(azimuth), 0.0);
  const Eigen::Vector3d turned = rot_z(rad(yaw_deg)) * inwards;
  const double pitch = rad(pitch_deg);
  const Eigen::Vector3d forward =
      std::cos(pitch) * turned - std::sin(pitch) * Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d right0 = forward.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d down0 = forward.cross(right0);
  const double roll = rad(roll_deg);
  const Eigen::Vector3d right = std::cos(roll) * right0 + std::sin(roll) * down0;
  const Eigen::Vector3d down = -std::sin(roll) * right0 + std::cos(roll) * down0;
  Eigen::Matrix3d r;
  r.col(0) = right;
  r.col(1) = down;
  r.col(2) = forward;
  return r;
}

Eigen::Vector3d SwingCameraMount::position_house() const {
  const double azimuth = rad(azimuth_deg);
  return {radius_m * std::cos(azimuth), radius_m * std::sin(azimuth), height_m};
}

Eigen::Vector3d SwingLighting::sun_direction() const {
  const double e = rad(sun_elevation_deg), a = rad(sun_azimuth_deg);
  return {std::cos(e) * std::cos(a), std::cos(e) * std::sin(a), std::sin(e)};
}

SwingRenderOptions SwingRenderOptions::from_seed(std::uint64_t seed) {
  SwingRenderOptions o;
  o.seed = seed;
  SplitMix64 random(mix_seed(seed, 0x4d0u));
  o.mount.radius_m = random.uniform(4.3, 4.7);
  o.mount.height_m = random.uniform(3.12, 3.26);
  o.mount.azimuth_deg = -90.0 + random.uniform(-15.0, 15.0);
  o.mount.pitch_deg = random.uniform(32.0, 42.0);
  o.mount.yaw_deg = random.uniform(-15.0, 15.0);
  o.mount.roll_deg = random.uniform(-8.0, 8.0);
  o.lighting.sun_elevation_deg = random.uniform(30.0, 65.0);
  o.lighting.sun_azimuth_deg = random.uniform(0.0, 360.0);
  o.lighting.sky_irradiance = random.uniform(0.2, 0.35);
  o.lighting.ground_bounce = random.uniform(0.04, 0.1);
  o.exposure.target_mean_grey = random.uniform(95.0, 120.0);
  o.noise.read_noise_dn = random.uniform(0.7, 1.4);
  o.noise.shot_noise_dn2_per_dn = random.uniform(0.02, 0.06);
  o.scene = SwingSceneOptions::from_seed(seed);
  return o;
}

struct SwingRenderer::CameraBuffers {
  int width = 0, height = 0;
  std::vector<float> radiance;
  std::vector<std::uint16_t> key;  ///< surface and hard-shadow state of the centre sample
  cv::Mat depth, sun;
  int supersampled = 0;
};

SwingRenderer::SwingRenderer(const SwingRenderOptions& options)
    : options_(options),
      scene_(std::make_unique<SwingScene>(options.scene)),
      exposure_(options.exposure) {
  options_.rig.validate();
  if (options_.mount.height_m >= options_.scene.walkway_z) {
    throw std::invalid_argument("SwingRenderer: the camera must hang below the walkway");
  }
}

SwingRenderer::~SwingRenderer() = default;

Eigen::Isometry3d SwingRenderer::camera_in_carbody(double swing_deg, bool right) const {
  const Eigen::Matrix3d rz = rot_z(rad(swing_deg));
  const Eigen::Matrix3d r_hc = options_.mount.rotation_house_camera();
  Eigen::Vector3d p_h = options_.mount.position_house();
  if (right) p_h += options_.rig.baseline * r_hc.col(0);
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = rz * r_hc;
  pose.translation() = rz * p_h;
  return pose;
}

Eigen::Isometry3d SwingRenderer::left_camera_relative(double swing_deg,
                                                      double reference_deg) const {
  return camera_in_carbody(reference_deg).inverse() * camera_in_carbody(swing_deg);
}

io::SwingAxis SwingRenderer::axis_in_camera(double reference_deg) const {
  const Eigen::Isometry3d carbody_to_camera = camera_in_carbody(reference_deg).inverse();
  io::SwingAxis axis;
  axis.point = carbody_to_camera * Eigen::Vector3d::Zero();
  axis.direction = carbody_to_camera.linear() * Eigen::Vector3d::UnitZ();
  return axis;
}

void SwingRenderer::render_camera(double swing_rad, bool right, int frame_index,
                                  CameraBuffers& buffers, const SwingFrameRequest& request) const {
  const vision::RectifiedStereo& rig = options_.rig;
  const int width = rig.width, height = rig.height;
  buffers.width = width;
  buffers.height = height;
  const std::size_t pixels = static_cast<std::size_t>(width) * static_cast<std::size_t>(height);
  buffers.radiance.assign(pixels, 0.0F);
  buffers.key.assign(pixels, 0);
  if (request.depth) buffers.depth = cv::Mat(height, width, CV_32F, cv::Scalar(0.0));
  if (request.sun_visibility) buffers.sun = cv::Mat(height, width, CV_32F, cv::Scalar(-1.0));

  const Eigen::Isometry3d pose = camera_in_carbody(swing_rad * 180.0 / kPi, right);
  const Eigen::Matrix3d r = pose.linear();
  const Eigen::Vector3d origin = pose.translation();
  const SwingLighting& light = options_.lighting;
  const Eigen::Vector3d sun = light.sun_direction();
  const double sun_radius = rad(light.sun_angular_radius_deg);
  const double inv_f = 1.0 / rig.f;
  const SwingScene& scene = *scene_;
  const SwingFrameContext context = SwingScene::frame_context(swing_rad, sun, sun_radius);

  // Radiance of one ray through image point (u, v); key and optional outputs.
  auto shade = [&](double u, double v, std::uint16_t* key, double* depth, double* visibility) {
    const Eigen::Vector3d d = r * Eigen::Vector3d((u - rig.cx) * inv_f, (v - rig.cy) * inv_f, 1.0);
    SwingHit hit;
    if (!scene.intersect(origin, d, context, 1e-4, &hit)) {
      *key = 0xffff;
      *depth = 0.0;
      *visibility = -1.0;
      return light.sky_radiance;
    }
    const double ray_length = d.norm();
    const double cosine = std::abs(hit.normal.dot(d)) / ray_length;
    const double footprint = hit.t * inv_f / std::sqrt(std::max(cosine, 0.05));
    const double albedo = scene.albedo(hit, footprint);
    const Eigen::Vector3d n = scene.shading_normal(hit, footprint);
    const SunVisibility sv = scene.sun_visibility(hit.point, hit.normal, context, footprint);
    const double direct = light.sun_irradiance * std::max(0.0, n.dot(sun)) * sv.visibility;
    const double ambient =
        light.sky_irradiance * (0.5 + 0.5 * n.z()) + light.ground_bounce * (0.5 - 0.5 * n.z());
    *key = static_cast<std::uint16_t>(hit.surface | (sv.house_body ? 0x100 : 0) |
                                      (sv.carbody ? 0x200 : 0));
    *depth = hit.t;
    *visibility = sv.visibility;
    return albedo * (direct + ambient);
  };

  // Pass 1: pixel centres.
  parallel_rows(height, options_.threads, [&](int row_begin, int row_end) {
    for (int y = row_begin; y < row_end; ++y) {
      for (int x = 0; x < width; ++x) {
        const std::size_t i = static_cast<std::size_t>(y) * static_cast<std::size_t>(width) +
                              static_cast<std::size_t>(x);
        double depth = 0.0, visibility = 0.0;
        buffers.radiance[i] = static_cast<float>(shade(x, y, &buffers.key[i], &depth, &visibility));
        if (request.depth) buffers.depth.at<float>(y, x) = static_cast<float>(depth);
        if (request.sun_visibility) buffers.sun.at<float>(y, x) = static_cast<float>(visibility);
      }
    }
  });

  // Pass 2: 2x2 rotated-grid supersampling where the surface or a hard shadow changes.
  if (options_.supersample_edges) {
    std::vector<std::uint8_t> edge(pixels, 0);
    for (int y = 0; y < height; ++y) {
      for (int x = 0; x < width; ++x) {
        const std::size_t i = static_cast<std::size_t>(y) * static_cast<std::size_t>(width) +
                              static_cast<std::size_t>(x);
        if (x + 1 < width && buffers.key[i] != buffers.key[i + 1]) edge[i] = edge[i + 1] = 1;
        if (y + 1 < height && buffers.key[i] != buffers.key[i + static_cast<std::size_t>(width)]) {
          edge[i] = edge[i + static_cast<std::size_t>(width)] = 1;
        }
      }
    }
    static constexpr double kOffsets[4][2] = {
        {-0.125, -0.375}, {0.375, -0.125}, {0.125, 0.375}, {-0.375, 0.125}};
    std::vector<int> counts(static_cast<std::size_t>(std::max(1, options_.threads)), 0);
    parallel_rows(height, options_.threads, [&](int row_begin, int row_end) {
      for (int y = row_begin; y < row_end; ++y) {
        for (int x = 0; x < width; ++x) {
          const std::size_t i = static_cast<std::size_t>(y) * static_cast<std::size_t>(width) +
                                static_cast<std::size_t>(x);
          if (!edge[i]) continue;
          double sum = 0.0;
          for (const auto& offset : kOffsets) {
            std::uint16_t key = 0;
            double depth = 0.0, visibility = 0.0;
            sum += shade(x + offset[0], y + offset[1], &key, &depth, &visibility);
          }
          buffers.radiance[i] = static_cast<float>(0.25 * sum);
        }
      }
    });
    buffers.supersampled = static_cast<int>(std::count(edge.begin(), edge.end(), 1));
  }
  (void)frame_index;
}

SwingStereoFrame SwingRenderer::render(double swing_deg, int frame_index,
                                       const SwingFrameRequest& request) {
  const double swing_rad = rad(swing_deg);
  CameraBuffers left, right;
  render_camera(swing_rad, false, frame_index, left, request);
  render_camera(swing_rad, true, frame_index, right, request);

  double sum = 0.0;
  for (float v : left.radiance) sum += static_cast<double>(v);
  for (float v : right.radiance) sum += static_cast<double>(v);
  SwingStereoFrame frame;
  frame.mean_radiance = sum / static_cast<double>(left.radiance.size() + right.radiance.size());
  // Metering on every 4th pixel of both images, saturation included.
  auto mean_grey_at = [&](double gain) {
    double total = 0.0;
    std::size_t count = 0;
    for (const CameraBuffers* b : {&left, &right}) {
      for (std::size_t i = 0; i < b->radiance.size(); i += 4) {
        total += std::min(255.0, gain * static_cast<double>(b->radiance[i]));
        ++count;
      }
    }
    return total / static_cast<double>(count);
  };
  frame.gain = exposure_.gain_for_frame(mean_grey_at);

  const SwingSensorNoise& noise = options_.noise;
  auto develop = [&](const CameraBuffers& buffers, int camera) {
    cv::Mat image(buffers.height, buffers.width, CV_8U);
    parallel_rows(buffers.height, options_.threads, [&](int row_begin, int row_end) {
      for (int y = row_begin; y < row_end; ++y) {
        SplitMix64 random(mix_seed(options_.seed, (static_cast<std::uint64_t>(frame_index) << 20) ^
                                                      (static_cast<std::uint64_t>(camera) << 16) ^
                                                      static_cast<std::uint64_t>(y)));
        auto* out = image.ptr<std::uint8_t>(y);
        for (int x = 0; x < buffers.width; ++x) {
          const double signal =
              frame.gain *
              static_cast<double>(buffers.radiance[static_cast<std::size_t>(y) *
                                                       static_cast<std::size_t>(buffers.width) +
                                                   static_cast<std::size_t>(x)]);
          const double sigma = std::sqrt(noise.read_noise_dn * noise.read_noise_dn +
                                         noise.shot_noise_dn2_per_dn * std::max(signal, 0.0));
          const double value = signal + sigma * fast_normal(random);
          out[x] = static_cast<std::uint8_t>(std::clamp(std::lround(value), 0L, 255L));
        }
      }
    });
    return image;
  };
  frame.left = develop(left, 0);
  frame.right = develop(right, 1);
  frame.mean_grey = cv::mean(frame.left)[0];
  frame.saturated_fraction = static_cast<double>(cv::countNonZero(frame.left == 255)) /
                             static_cast<double>(frame.left.total());
  frame.supersampled_fraction = static_cast<double>(left.supersampled + right.supersampled) /
                                static_cast<double>(left.radiance.size() + right.radiance.size());
  frame.left_depth = left.depth;
  frame.right_depth = right.depth;
  frame.left_sun = left.sun;
  frame.right_sun = right.sun;
  return frame;
}

}  // namespace ekfslam::sim
