#pragma once
// Stereo renderer of the rope-shovel swing scene (swing_scene.hpp): a rectified stereo
// camera clamped under the outer edge of the house looks down and in at the carbody and
// turns with the house. Per pixel a ray is cast against the analytic primitives; shading
// is Lambertian with sun (soft and hard shadows of the house, carbody self-shadows), sky
// and ground bounce; pixels on geometry or hard-shadow edges are supersampled 2x2.
// Auto exposure follows the metered scene brightness with a lag, the sensor adds shot and
// read noise, output is 8-bit grey, saturated at 255. Deterministic from the seed.
//
// Frames: carbody B (z up, swing axis = z); house H with p_B = Rz(alpha) p_H, alpha the
// swing angle, positive right-handed about +z (from the carbody to the house). Camera:
// x right, y down, z forward; the right camera sits at +baseline along the left's x.

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <opencv2/core.hpp>

#include "ekfslam/io/swing_truth.hpp"
#include "ekfslam/sim/swing_scene.hpp"
#include "ekfslam/vision/stereo_rig.hpp"

namespace ekfslam::sim {

struct SwingCameraMount {
  double radius_m = 4.5;       ///< from the swing axis
  double height_m = 3.22;      ///< above the ground, just below the house floor
  double azimuth_deg = -90.0;  ///< position about the axis in the house frame, atan2(y, x)
  double pitch_deg = 36.0;     ///< optical axis below the horizontal
  double yaw_deg = 0.0;        ///< optical axis turned about the vertical from "inwards"
  double roll_deg = 0.0;       ///< about the optical axis
  /// Camera-to-house rotation (columns: camera x, y, z in the house frame).
  Eigen::Matrix3d rotation_house_camera() const;
  Eigen::Vector3d position_house() const;
};

struct SwingLighting {
  double sun_elevation_deg = 45.0;
  double sun_azimuth_deg = 30.0;  ///< in the carbody frame, from +x towards +y
  double sun_irradiance = 1.0;
  double sky_irradiance = 0.28;  ///< on an upward surface
  double ground_bounce = 0.07;   ///< on a downward surface
  double sky_radiance = 1.4;     ///< rays that hit nothing
  double sun_angular_radius_deg = 0.267;
  Eigen::Vector3d sun_direction() const;  ///< unit, towards the sun, carbody frame
};

struct SwingExposureOptions {
  bool automatic = true;
  double target_mean_grey = 105.0;  ///< metered mean of the image
  /// Fraction of the log-gain error corrected per frame (0.3 at 20 frames/s: ~0.15 s lag).
  double adaptation = 0.3;
  double fixed_gain = 250.0;                  ///< grey levels per unit radiance when not automatic
  double min_gain = 20.0, max_gain = 5000.0;  ///< shutter limits
};

struct SwingSensorNoise {
  double read_noise_dn = 1.0;           ///< sigma, grey levels
  double shot_noise_dn2_per_dn = 0.04;  ///< variance per grey level of signal
};

struct SwingRenderOptions {
  std::uint64_t seed = 1;
  vision::RectifiedStereo rig{400.0, 255.5, 191.5, 0.12, 512, 384};
  SwingCameraMount mount;
  SwingLighting lighting;
  SwingSceneOptions scene;
  SwingExposureOptions exposure;
  SwingSensorNoise noise;
  bool supersample_edges = true;
  int threads = 1;
  /// Mount (within limits that keep the carbody in view), sun, sky, noise and textures
  /// drawn from `seed`.
  static SwingRenderOptions from_seed(std::uint64_t seed);
};

/// Auto exposure with a lag, metering the developed (saturated) image as a camera does:
/// the gain of frame k comes from the metering of frames < k.
class AutoExposure {
 public:
  explicit AutoExposure(const SwingExposureOptions& options) : options_(options) {}
  /// The gain (grey levels per unit radiance) to apply to a frame; `mean_grey_at(gain)`
  /// is the mean grey level the frame would have (saturation included). The first frame
  /// is metered until converged (bisection); later frames correct a fraction
  /// `adaptation` of the log error measured with the gain they were taken with.
  template <typename MeanGreyAt>
  double gain_for_frame(MeanGreyAt&& mean_grey_at) {
    if (!options_.automatic) return options_.fixed_gain;
    if (!started_) {
      started_ = true;
      double lo = std::log(options_.min_gain), hi = std::log(options_.max_gain);
      for (int i = 0; i < 40; ++i) {
        const double mid = 0.5 * (lo + hi);
        (mean_grey_at(std::exp(mid)) < options_.target_mean_grey ? lo : hi) = mid;
      }
      gain_ = std::exp(0.5 * (lo + hi));
    }
    const double used = gain_;
    const double measured = std::max(mean_grey_at(used), 1e-3);
    const double error = std::log(options_.target_mean_grey / measured);
    gain_ = std::clamp(used * std::exp(options_.adaptation * error), options_.min_gain,
                       options_.max_gain);
    return used;
  }
  void reset() { started_ = false; }

 private:
  SwingExposureOptions options_;
  bool started_ = false;
  double gain_ = 0.0;
};

struct SwingFrameRequest {
  bool depth = false;           ///< z-depth maps (CV_32F, metres, 0 for the sky)
  bool sun_visibility = false;  ///< sun visibility maps (CV_32F 0..1; 0 also for surfaces
                                ///< facing away from the sun; -1 for the sky)
};

struct SwingStereoFrame {
  cv::Mat left, right;  ///< CV_8U
  cv::Mat left_depth, right_depth;
  cv::Mat left_sun, right_sun;
  double gain = 0.0;                ///< applied exposure gain
  double mean_radiance = 0.0;       ///< metered (both images)
  double mean_grey = 0.0;           ///< of the left image
  double saturated_fraction = 0.0;  ///< pixels at 255 (left)
  double supersampled_fraction = 0.0;
};

class SwingRenderer {
 public:
  explicit SwingRenderer(const SwingRenderOptions& options);
  ~SwingRenderer();
  SwingRenderer(const SwingRenderer&) = delete;
  SwingRenderer& operator=(const SwingRenderer&) = delete;

  const SwingRenderOptions& options() const { return options_; }
  const SwingScene& scene() const { return *scene_; }

  /// Renders both cameras with the house at `swing_deg`; `frame_index` seeds the sensor
  /// noise. Advances the auto exposure (call in frame order).
  SwingStereoFrame render(double swing_deg, int frame_index, const SwingFrameRequest& request = {});
  void reset_exposure() { exposure_.reset(); }

  /// Left (or right) camera-to-carbody pose at `swing_deg`.
  Eigen::Isometry3d camera_in_carbody(double swing_deg, bool right = false) const;
  /// Left camera at `swing_deg` in the left-camera frame at `reference_deg` (poses.txt).
  Eigen::Isometry3d left_camera_relative(double swing_deg, double reference_deg) const;
  /// The swing axis in the left-camera frame at `reference_deg`, direction from the
  /// carbody to the house (axis.txt).
  io::SwingAxis axis_in_camera(double reference_deg) const;

 private:
  struct CameraBuffers;
  void render_camera(double swing_rad, bool right, int frame_index, CameraBuffers& buffers,
                     const SwingFrameRequest& request) const;

  SwingRenderOptions options_;
  std::unique_ptr<SwingScene> scene_;
  AutoExposure exposure_;
};

}  // namespace ekfslam::sim
