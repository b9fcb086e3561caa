#include "ekfslam/sim/swing_profile.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "ekfslam/sim/swing_random.hpp"

namespace ekfslam::sim {
namespace {

/// Distance covered after t seconds of a rest-to-rest trapezoidal move of length
/// `distance` (>= 0) with peak rate `rate` and acceleration `accel`; also the duration.
struct Trapezoid {
  double distance = 0.0, rate = 0.0, accel = 0.0, ramp_s = 0.0, duration_s = 0.0;

  Trapezoid(double d, double peak_rate, double acceleration)
      : distance(d), rate(peak_rate), accel(acceleration) {
    ramp_s = rate / accel;
    if (distance < rate * ramp_s) {  // never reaches the peak rate: triangular
      rate = std::sqrt(distance * accel);
      ramp_s = rate / accel;
      duration_s = 2.0 * ramp_s;
    } else {
      duration_s = distance / rate + ramp_s;
    }
  }

  double at(double t) const {
    if (t <= 0.0) return 0.0;
    if (t >= duration_s) return distance;
    if (t < ramp_s) return 0.5 * accel * t * t;
    if (t > duration_s - ramp_s) {
      const double left = duration_s - t;
      return distance - 0.5 * accel * left * left;
    }
    return 0.5 * accel * ramp_s * ramp_s + rate * (t - ramp_s);
  }
};

class ProgrammeBuilder {
 public:
  explicit ProgrammeBuilder(std::vector<SwingMove>& moves) : moves_(moves) {}

  void pause(double seconds) {
    if (seconds <= 0.0) return;
    moves_.push_back({time_, seconds, angle_, angle_, 0.0, 0.0});
    time_ += seconds;
  }
  void move_to(double target_deg, double rate, double accel) {
    const double distance = std::abs(target_deg - angle_);
    if (distance <= 0.0) return;
    const Trapezoid shape(distance, rate, accel);
    moves_.push_back({time_, shape.duration_s, angle_, target_deg, shape.rate, accel});
    time_ += shape.duration_s;
    angle_ = target_deg;
  }
  double angle() const { return angle_; }

 private:
  std::vector<SwingMove>& moves_;
  double time_ = 0.0;
  double angle_ = 0.0;
};

void validate(const SwingProfileOptions& o) {
  const bool ok = o.frames_per_second > 0.0 && o.calibration_rate_deg_s > 0.0 &&
                  o.calibration_accel_deg_s2 > 0.0 && o.min_rate_deg_s > 0.0 &&
                  o.max_rate_deg_s >= o.min_rate_deg_s && o.min_accel_deg_s2 > 0.0 &&
                  o.max_accel_deg_s2 >= o.min_accel_deg_s2 && o.revolutions >= 0 &&
                  o.dig_dump_cycles >= 0 && o.max_dump_angle_deg >= o.min_dump_angle_deg &&
                  o.max_pause_s >= o.min_pause_s && o.min_pause_s >= 0.0 && o.max_frames >= 0;
  if (!ok) throw std::invalid_argument("make_swing_profile: inconsistent SwingProfileOptions");
}

}  // namespace

SwingProfileKind parse_swing_profile_kind(std::string_view name) {
  if (name == "calibration") return SwingProfileKind::kCalibration;
  if (name == "revolutions") return SwingProfileKind::kRevolutions;
  if (name == "dig-dump") return SwingProfileKind::kDigDump;
  if (name == "full") return SwingProfileKind::kFull;
  throw std::invalid_argument(fmt::format(
      "unknown swing profile '{}' (expected calibration, revolutions, dig-dump or full)", name));
}

std::string to_string(SwingProfileKind kind) {
  switch (kind) {
    case SwingProfileKind::kCalibration:
      return "calibration";
    case SwingProfileKind::kRevolutions:
      return "revolutions";
    case SwingProfileKind::kDigDump:
      return "dig-dump";
    case SwingProfileKind::kFull:
      return "full";
  }
  return "unknown";
}

double SwingProfile::duration_s() const {
  return moves.empty() ? 0.0 : moves.back().start_s + moves.back().duration_s;
}

double SwingProfile::angle_at(double t_s) const {
  if (moves.empty()) return 0.0;
  if (t_s <= moves.front().start_s) return moves.front().from_deg;
  // The move containing t (moves are contiguous and sorted by start).
  auto it = std::upper_bound(moves.begin(), moves.end(), t_s,
                             [](double t, const SwingMove& m) { return t < m.start_s; });
  const SwingMove& m = *(it - 1);
  if (m.peak_rate_deg_s <= 0.0) return m.from_deg;
  const Trapezoid shape(std::abs(m.to_deg - m.from_deg), m.peak_rate_deg_s, m.accel_deg_s2);
  const double s = shape.at(t_s - m.start_s);
  return m.from_deg + (m.to_deg >= m.from_deg ? s : -s);
}

SwingProfile make_swing_profile(SwingProfileKind kind, const SwingProfileOptions& options) {
  validate(options);
  SwingProfile profile;
  profile.kind = kind;
  profile.frames_per_second = options.frames_per_second;
  SplitMix64 random(mix_seed(options.seed, 0x5717'6e6f'7270ULL));
  auto rate = [&] { return random.uniform(options.min_rate_deg_s, options.max_rate_deg_s); };
  auto accel = [&] { return random.uniform(options.min_accel_deg_s2, options.max_accel_deg_s2); };
  auto pause = [&] { return random.uniform(options.min_pause_s, options.max_pause_s); };

  ProgrammeBuilder build(profile.moves);
  const double a = options.calibration_amplitude_deg;
  build.pause(options.initial_rest_s);
  build.move_to(+a, options.calibration_rate_deg_s, options.calibration_accel_deg_s2);
  build.move_to(-a, options.calibration_rate_deg_s, options.calibration_accel_deg_s2);
  build.move_to(0.0, options.calibration_rate_deg_s, options.calibration_accel_deg_s2);
  build.pause(options.rest_after_calibration_s);

  const bool revolutions =
      kind == SwingProfileKind::kRevolutions || kind == SwingProfileKind::kFull;
  const bool dig_dump = kind == SwingProfileKind::kDigDump || kind == SwingProfileKind::kFull;
  if (revolutions && options.revolutions > 0) {
    const double sign = random.uniform(0.0, 1.0) < 0.5 ? 1.0 : -1.0;
    build.move_to(sign * 360.0 * options.revolutions, rate(), accel());
    build.pause(options.pause_between_directions_s);
    build.move_to(0.0, rate(), accel());
    build.pause(pause());
  }
  if (dig_dump) {
    double side = random.uniform(0.0, 1.0) < 0.5 ? 1.0 : -1.0;
    for (int cycle = 0; cycle < options.dig_dump_cycles; ++cycle) {
      const double dump =
          side * random.uniform(options.min_dump_angle_deg, options.max_dump_angle_deg);
      build.move_to(dump, rate(), accel());
      build.pause(pause());
      build.move_to(random.uniform(-options.dig_angle_spread_deg, options.dig_angle_spread_deg),
                    rate(), accel());
      build.pause(pause());
      side = -side;
    }
  }
  build.pause(options.final_rest_s);

  int frames = static_cast<int>(std::floor(profile.duration_s() * options.frames_per_second)) + 1;
  if (options.max_frames > 0) frames = std::min(frames, options.max_frames);
  profile.angles_deg.reserve(static_cast<std::size_t>(frames));
  for (int k = 0; k < frames; ++k) {
    profile.angles_deg.push_back(profile.angle_at(k / options.frames_per_second));
  }
  return profile;
}

}  // namespace ekfslam::sim
