#include "ekfslam/sim/swing_scene.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <utility>

#include "ekfslam/sim/swing_random.hpp"

namespace ekfslam::sim {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr double kInfinity = std::numeric_limits<double>::infinity();

double clamp01(double x) { return std::clamp(x, 0.0, 1.0); }
double smoothstep(double lo, double hi, double x) {
  const double t = clamp01((x - lo) / (hi - lo));
  return t * t * (3.0 - 2.0 * t);
}
double lerp(double a, double b, double t) { return a + (b - a) * t; }

/// Integral over [0, x] of a periodic bar pattern (1 on [kP, kP + b)), for box filtering.
double bar_integral(double x, double period, double bar) {
  const double cycles = std::floor(x / period);
  return cycles * bar + std::min(x - cycles * period, bar);
}
/// Fraction of the window [x - w/2, x + w/2] covered by the periodic bars.
double periodic_bar_coverage(double x, double period, double bar, double window) {
  return (bar_integral(x + 0.5 * window, period, bar) -
          bar_integral(x - 0.5 * window, period, bar)) /
         window;
}
/// Fraction of the window [-w/2, w/2] covered by a strip [d - r, d + r].
double strip_coverage(double d, double half_width, double window) {
  const double overlap =
      std::min(d + half_width, 0.5 * window) - std::max(d - half_width, -0.5 * window);
  return std::clamp(overlap / window, 0.0, 1.0);
}

// --------------------------------------------------------------------------------------
// Procedural texture canvas (texel grid, texel centres at (i + 0.5) * texel metres).

class Canvas {
 public:
  Canvas(double width_m, double height_m, double texel_m, bool wrap)
      : texel_(texel_m), wrap_(wrap) {
    width_ = std::max(2, static_cast<int>(std::ceil(width_m / texel_m)));
    height_ = std::max(2, static_cast<int>(std::ceil(height_m / texel_m)));
    texels_.assign(static_cast<std::size_t>(width_) * static_cast<std::size_t>(height_), 0.5F);
  }
  /// A tile of exactly width x height texels (periodic noise needs whole lattice periods).
  Canvas(int width, int height, double texel_m, bool wrap)
      : width_(width), height_(height), texel_(texel_m), wrap_(wrap) {
    texels_.assign(static_cast<std::size_t>(width_) * static_cast<std::size_t>(height_), 0.5F);
  }

  int width() const { return width_; }
  int height() const { return height_; }
  double texel() const { return texel_; }
  double width_m() const { return width_ * texel_; }
  double height_m() const { return height_ * texel_; }
  float& at(int x, int y) {
    return texels_[static_cast<std::size_t>(y) * static_cast<std::size_t>(width_) +
                   static_cast<std::size_t>(x)];
  }
  std::vector<float>& texels() { return texels_; }

  void fill(double value) { std::fill(texels_.begin(), texels_.end(), static_cast<float>(value)); }

  /// Value noise in [-1, 1] with lattice cells of `cell_m` (>= 4 texels: band limited).
  /// Periodic over the canvas when it wraps (the cell is rounded to divide the size).
  std::vector<float> noise(double cell_m, std::uint64_t seed) const {
    double cell_x = std::max(4.0, cell_m / texel_);
    double cell_y = cell_x;
    std::int64_t period_x = std::numeric_limits<std::int64_t>::max();
    std::int64_t period_y = period_x;
    if (wrap_) {
      period_x = std::max<std::int64_t>(1, std::llround(width_ / cell_x));
      period_y = std::max<std::int64_t>(1, std::llround(height_ / cell_y));
      cell_x = static_cast<double>(width_) / static_cast<double>(period_x);
      cell_y = static_cast<double>(height_) / static_cast<double>(period_y);
    }
    const int lattice_width = static_cast<int>(std::floor(width_ / cell_x)) + 3;
    std::vector<float> out(texels_.size());
    std::vector<double> row0(static_cast<std::size_t>(lattice_width));
    std::vector<double> row1(row0.size());
    std::int64_t cached_row = std::numeric_limits<std::int64_t>::min();
    auto wrap_index = [](std::int64_t i, std::int64_t period) {
      const std::int64_t m = i % period;
      return m < 0 ? m + period : m;
    };
    for (int y = 0; y < height_; ++y) {
      const double fy = (y + 0.5) / cell_y;
      const auto iy = static_cast<std::int64_t>(std::floor(fy));
      double ty = fy - static_cast<double>(iy);
      ty = ty * ty * (3.0 - 2.0 * ty);
      if (iy != cached_row) {
        for (int ix = 0; ix < lattice_width; ++ix) {
          row0[static_cast<std::size_t>(ix)] =
              lattice_hash(wrap_index(ix, period_x), wrap_index(iy, period_y), seed);
          row1[static_cast<std::size_t>(ix)] =
              lattice_hash(wrap_index(ix, period_x), wrap_index(iy + 1, period_y), seed);
        }
        cached_row = iy;
      }
      for (int x = 0; x < width_; ++x) {
        const double fx = (x + 0.5) / cell_x;
        const auto ix = static_cast<std::size_t>(fx);
        double tx = fx - static_cast<double>(ix);
        tx = tx * tx * (3.0 - 2.0 * tx);
        const double a = lerp(row0[ix], row0[ix + 1], tx);
        const double b = lerp(row1[ix], row1[ix + 1], tx);
        out[static_cast<std::size_t>(y) * static_cast<std::size_t>(width_) +
            static_cast<std::size_t>(x)] = static_cast<float>(2.0 * lerp(a, b, ty) - 1.0);
      }
    }
    return out;
  }

  /// Adds octaves of noise: cells from `finest_m` growing by 2.6, amplitudes growing by `gain`.
  void add_fractal_noise(double finest_m, int octaves, double amplitude, double gain,
                         std::uint64_t seed) {
    double cell = finest_m;
    double amp = amplitude;
    for (int o = 0; o < octaves; ++o) {
      const std::vector<float> n = noise(cell, mix_seed(seed, static_cast<std::uint64_t>(o)));
      for (std::size_t i = 0; i < texels_.size(); ++i) {
        texels_[i] += static_cast<float>(amp * static_cast<double>(n[i]));
      }
      cell *= 2.6;
      amp *= gain;
    }
  }

  /// Blends towards `dirt` where low-frequency noise exceeds a threshold (mud, dust, rust).
  void add_blotches(double cell_m, double threshold, double amount, double dirt,
                    std::uint64_t seed) {
    if (amount <= 0.0) return;
    const std::vector<float> a = noise(cell_m, seed);
    const std::vector<float> b = noise(cell_m * 0.37, mix_seed(seed, 7));
    const std::vector<float> c = noise(std::max(cell_m * 0.09, 4.0 * texel_), mix_seed(seed, 9));
    for (std::size_t i = 0; i < texels_.size(); ++i) {
      const double bi = static_cast<double>(b[i]);
      const double field =
          0.6 * static_cast<double>(a[i]) + 0.3 * bi + 0.1 * static_cast<double>(c[i]);
      const double m = amount * smoothstep(threshold, threshold + 0.25, field);
      texels_[i] =
          static_cast<float>(lerp(static_cast<double>(texels_[i]), dirt * (1.0 + 0.25 * bi), m));
    }
  }

  /// Paints with an anti-aliased coverage: `coverage(x_m, y_m)` in [0, 1] over the texel
  /// box [x0, x1] x [y0, y1] (metres), blended towards value (or multiplied when multiply).
  template <typename Coverage>
  void paint(double x0, double y0, double x1, double y1, double value, bool multiply,
             Coverage&& coverage) {
    const int i0 = static_cast<int>(std::floor(x0 / texel_)) - 1;
    const int i1 = static_cast<int>(std::ceil(x1 / texel_)) + 1;
    const int j0 = static_cast<int>(std::floor(y0 / texel_)) - 1;
    const int j1 = static_cast<int>(std::ceil(y1 / texel_)) + 1;
    for (int j = j0; j <= j1; ++j) {
      int jj = j;
      if (wrap_) {
        jj = ((j % height_) + height_) % height_;
      } else if (j < 0 || j >= height_) {
        continue;
      }
      for (int i = i0; i <= i1; ++i) {
        int ii = i;
        if (wrap_) {
          ii = ((i % width_) + width_) % width_;
        } else if (i < 0 || i >= width_) {
          continue;
        }
        const double c = coverage((i + 0.5) * texel_, (j + 0.5) * texel_);
        if (c <= 0.0) continue;
        float& t = at(ii, jj);
        const auto old = static_cast<double>(t);
        t = static_cast<float>(multiply ? old * lerp(1.0, value, c) : lerp(old, value, c));
      }
    }
  }

  void disc(double cx, double cy, double r, double value, bool multiply = false) {
    const double inv = 1.0 / texel_;
    paint(cx - r, cy - r, cx + r, cy + r, value, multiply, [&](double x, double y) {
      const double d = std::sqrt((x - cx) * (x - cx) + (y - cy) * (y - cy));
      return clamp01((r - d) * inv + 0.5);
    });
  }
  void ring(double cx, double cy, double r_in, double r_out, double value) {
    const double inv = 1.0 / texel_;
    paint(cx - r_out, cy - r_out, cx + r_out, cy + r_out, value, false, [&](double x, double y) {
      const double d = std::sqrt((x - cx) * (x - cx) + (y - cy) * (y - cy));
      return clamp01((r_out - d) * inv + 0.5) * clamp01((d - r_in) * inv + 0.5);
    });
  }
  void rect(double cx, double cy, double half_w, double half_h, double angle, double value,
            bool multiply = false) {
    const double c = std::cos(angle), s = std::sin(angle);
    const double ext = std::abs(c) * half_w + std::abs(s) * half_h;
    const double eyt = std::abs(s) * half_w + std::abs(c) * half_h;
    const double inv = 1.0 / texel_;
    paint(cx - ext, cy - eyt, cx + ext, cy + eyt, value, multiply, [&](double x, double y) {
      const double lx = c * (x - cx) + s * (y - cy);
      const double ly = -s * (x - cx) + c * (y - cy);
      // Box filter of each edge separately (exact for axis-aligned boxes).
      const double ax = clamp01((half_w - std::abs(lx)) * inv + 0.5);
      const double ay = clamp01((half_h - std::abs(ly)) * inv + 0.5);
      return ax * ay;
    });
  }
  void bolt(double cx, double cy, double r, double rim, double centre) {
    disc(cx + 0.25 * r, cy + 0.25 * r, 1.1 * r, 0.55, true);  // its shadow
    disc(cx, cy, r, rim);
    disc(cx, cy, 0.45 * r, centre);
  }

 private:
  int width_ = 0, height_ = 0;
  double texel_ = 1.0;
  bool wrap_ = false;
  std::vector<float> texels_;
};

MipTexture to_texture(Canvas& canvas, bool wrap) {
  for (float& t : canvas.texels()) t = std::clamp(t, 0.02F, 0.95F);
  return MipTexture(canvas.width(), canvas.height(), canvas.texel(), wrap,
                    std::move(canvas.texels()));
}

/// Style of a painted steel part.
struct PaintStyle {
  double base = 0.45;
  double seam_spacing_u = 1.2;  ///< 0: none
  double seam_spacing_v = 0.0;
  bool bolts = true;
};

/// Marks that make a steel surface rich in corners: seams with bolts, paint marks,
/// stencil-like bars, scratches, pits; seeded.
void decorate(Canvas& c, const SwingSceneOptions& o, const PaintStyle& style, SplitMix64& random,
              std::uint64_t seed) {
  const double k = o.texture_contrast;
  c.add_fractal_noise(0.02, 4, 0.03 * k, 1.35, mix_seed(seed, 1));
  c.add_blotches(0.9, 0.25, 0.55 * o.dirt_amount, 0.22, mix_seed(seed, 2));
  c.add_blotches(0.35, 0.45, 0.5 * o.dirt_amount, 0.62, mix_seed(seed, 3));  // dust, light
  const double w = c.width_m(), h = c.height_m();
  const double area = w * h;
  const double seam_half = 0.004;
  if (style.seam_spacing_u > 0.0) {
    const double offset = random.uniform(0.1, style.seam_spacing_u);
    for (double u = offset; u < w; u += style.seam_spacing_u * random.uniform(0.7, 1.3)) {
      c.rect(u, 0.5 * h, seam_half, h, 0.0, 0.45, true);
      if (style.bolts) {
        for (double v = random.uniform(0.03, o.bolt_spacing_m); v < h - 0.02;
             v += o.bolt_spacing_m) {
          c.bolt(u + 0.035, v, 0.012, 0.75, 0.25);
          c.bolt(u - 0.035, v, 0.012, 0.75, 0.25);
        }
      }
    }
  }
  if (style.seam_spacing_v > 0.0) {
    for (double v = random.uniform(0.1, style.seam_spacing_v); v < h;
         v += style.seam_spacing_v * random.uniform(0.7, 1.3)) {
      c.rect(0.5 * w, v, w, seam_half, 0.0, 0.45, true);
    }
  }
  const int marks = static_cast<int>(area * o.paint_marks_per_m2 + random.uniform());
  for (int m = 0; m < marks; ++m) {
    const double x = random.uniform(0.0, w), y = random.uniform(0.0, h);
    const double value =
        random.uniform() < 0.5 ? random.uniform(0.75, 0.92) : random.uniform(0.06, 0.18);
    const double kind = random.uniform();
    const double size = random.uniform(0.04, 0.3);
    if (kind < 0.35) {
      c.rect(x, y, size, size * random.uniform(0.3, 1.0), random.uniform(-0.3, 0.3), value);
    } else if (kind < 0.6) {
      c.disc(x, y, 0.6 * size, value);
    } else if (kind < 0.8) {  // stencil-like group of bars (numbers, arrows)
      const int bars = random.integer(2, 5);
      const double bar_h = random.uniform(0.04, 0.1);
      for (int b = 0; b < bars; ++b) {
        const double bx = x + b * bar_h * 0.8;
        c.rect(bx, y, 0.012, bar_h * 0.5, 0.0, value);
        if (random.uniform() < 0.6) c.rect(bx + 0.02, y - bar_h * 0.45, 0.025, 0.01, 0.0, value);
        if (random.uniform() < 0.5) c.rect(bx + 0.02, y + bar_h * 0.45, 0.025, 0.01, 0.0, value);
      }
    } else {  // hazard stripes
      const int stripes = random.integer(3, 6);
      const double a = random.uniform(0.5, 1.0);
      for (int s = 0; s < stripes; ++s) {
        c.rect(x + s * 0.06, y, 0.015, 0.12, a, value);
      }
    }
  }
  const int scratches = static_cast<int>(area * 4.0 * k);
  for (int s = 0; s < scratches; ++s) {
    c.rect(random.uniform(0.0, w), random.uniform(0.0, h), random.uniform(0.03, 0.25), 0.0025,
           random.uniform(0.0, kPi), random.uniform(0.6, 0.85));
  }
  const int pits = static_cast<int>(area * 60.0 * k);
  for (int p = 0; p < pits; ++p) {
    c.disc(random.uniform(0.0, w), random.uniform(0.0, h), random.uniform(0.005, 0.012),
           random.uniform() < 0.5 ? random.uniform(0.08, 0.2) : random.uniform(0.65, 0.85));
  }
}

Canvas painted(double w, double h, const SwingSceneOptions& o, const PaintStyle& style,
               std::uint64_t seed) {
  Canvas c(w, h, o.texel_size_m, false);
  SplitMix64 random(seed);
  c.fill(style.base * random.uniform(0.85, 1.15));
  decorate(c, o, style, random, seed);
  return c;
}

/// Top of a crawler track: shoes with grooves, grouser bars and pin bosses, mud.
Canvas track_top(double length, double width, const SwingSceneOptions& o, std::uint64_t seed) {
  Canvas c(length, width, o.texel_size_m, false);
  SplitMix64 random(seed);
  const double base = random.uniform(0.28, 0.4);
  const double p = o.shoe_pitch;
  const double texel = o.texel_size_m;
  const double groove = 0.03, grouser = 0.05;
  for (int y = 0; y < c.height(); ++y) {
    for (int x = 0; x < c.width(); ++x) {
      const double u = (x + 0.5) * texel;
      const double g = periodic_bar_coverage(u, p, groove, texel);
      const double b = periodic_bar_coverage(u - 0.5 * p, p, grouser, texel);
      c.at(x, y) = static_cast<float>(base * (1.0 - 0.75 * g) * (1.0 + 0.5 * b));
    }
  }
  PaintStyle none;
  none.seam_spacing_u = 0.0;
  const int shoes = static_cast<int>(length / p) + 1;
  for (int s = 0; s < shoes; ++s) {
    const double u = s * p + 0.5 * p;
    for (double v : {0.12, width - 0.12}) c.bolt(u + 0.1, v, 0.03, 0.6, 0.15);
    if (random.uniform() < 0.4)
      c.disc(u + random.uniform(-0.1, 0.1), random.uniform(0, width), random.uniform(0.05, 0.2),
             random.uniform(0.15, 0.25));
  }
  decorate(c, o, none, random, mix_seed(seed, 11));
  return c;
}

/// Side of a crawler track: shoe edges at top and bottom, the side frame with rollers.
Canvas track_side(double length, double height, const SwingSceneOptions& o, std::uint64_t seed) {
  PaintStyle style;
  style.base = 0.5;
  style.seam_spacing_u = 1.5;
  Canvas c = painted(length, height, o, style, seed);
  SplitMix64 random(mix_seed(seed, 21));
  const double band = 0.3;
  const double texel = o.texel_size_m;
  for (int y = 0; y < c.height(); ++y) {
    const double v = (y + 0.5) * texel;
    if (v > band && v < height - band) continue;
    for (int x = 0; x < c.width(); ++x) {
      const double u = (x + 0.5) * texel;
      const double gap = periodic_bar_coverage(u, o.shoe_pitch, 0.035, texel);
      c.at(x, y) = static_cast<float>(0.3 * (1.0 - 0.7 * gap) +
                                      0.1 * (static_cast<double>(c.at(x, y)) - 0.5));
    }
  }
  for (double u = 0.5; u < length - 0.3; u += 1.05) {
    c.ring(u, band + 0.2, 0.09, 0.16, 0.2);
    c.bolt(u, band + 0.2, 0.035, 0.7, 0.2);
  }
  (void)random;
  return c;
}

/// The swing gear: teeth (bright flanks, dark gaps), grease.
Canvas gear_ring(double circumference, double height, const SwingSceneOptions& o,
                 std::uint64_t seed) {
  Canvas c(circumference, height, o.texel_size_m, false);
  SplitMix64 random(seed);
  const double texel = o.texel_size_m;
  const double metal = random.uniform(0.45, 0.6);
  for (int y = 0; y < c.height(); ++y) {
    const double v = (y + 0.5) * texel;
    const bool lip = v > height - 0.035;
    for (int x = 0; x < c.width(); ++x) {
      const double u = (x + 0.5) * texel;
      const double tooth = periodic_bar_coverage(u, o.tooth_pitch, 0.55 * o.tooth_pitch, texel);
      c.at(x, y) = static_cast<float>(lip ? 0.5 * metal : lerp(0.1, metal, tooth));
    }
  }
  c.add_fractal_noise(0.02, 3, 0.03 * o.texture_contrast, 1.4, mix_seed(seed, 1));
  c.add_blotches(0.5, 0.3, 0.6, 0.12, mix_seed(seed, 2));  // grease
  return c;
}

/// Roller path disc on top of the ring: concentric rail, bolt circle, painted centre.
Canvas ring_top(double radius, const SwingSceneOptions& o, std::uint64_t seed) {
  PaintStyle style;
  style.base = 0.4;
  style.seam_spacing_u = 1.1;
  style.seam_spacing_v = 1.3;
  Canvas c = painted(2.0 * radius, 2.0 * radius, o, style, seed);
  SplitMix64 random(mix_seed(seed, 31));
  const double texel = o.texel_size_m;
  const double rail_in = radius - 0.45, rail_out = radius - 0.12;
  for (int y = 0; y < c.height(); ++y) {
    for (int x = 0; x < c.width(); ++x) {
      const double r = std::hypot((x + 0.5) * texel - radius, (y + 0.5) * texel - radius);
      const double on_rail =
          clamp01((r - rail_in) / texel + 0.5) * clamp01((rail_out - r) / texel + 0.5);
      if (on_rail > 0.0) {
        // Worn rail: bright, streaked along the circle.
        const double streak = 0.08 * std::sin(r * 180.0) + 0.05 * std::sin(r * 530.0);
        c.at(x, y) =
            static_cast<float>(lerp(static_cast<double>(c.at(x, y)), 0.62 + streak, on_rail));
      }
    }
  }
  const int bolts = 72;
  for (int b = 0; b < bolts; ++b) {
    const double a = 2.0 * kPi * b / bolts;
    const double r = radius - 0.06;
    c.bolt(radius + r * std::cos(a), radius + r * std::sin(a), 0.018, 0.7, 0.2);
  }
  (void)random;
  return c;
}

/// Gravel and dirt on a periodic tile.
Canvas ground_tile(const SwingSceneOptions& o, std::uint64_t seed) {
  const int size = 1024;
  Canvas c(size, size, o.ground_texel_size_m, true);
  SplitMix64 random(seed);
  c.fill(random.uniform(0.34, 0.46));
  c.add_fractal_noise(0.04, 5, 0.04 * o.texture_contrast, 1.3, mix_seed(seed, 1));
  c.add_blotches(1.6, 0.2, 0.5 * o.dirt_amount, 0.25, mix_seed(seed, 2));
  const double cell = 0.035;
  const int cells = static_cast<int>(c.width_m() / cell);
  for (int j = 0; j < cells; ++j) {
    for (int i = 0; i < cells; ++i) {
      if (random.uniform() > o.gravel_density) continue;
      const double x = (i + random.uniform()) * cell, y = (j + random.uniform()) * cell;
      const double r = random.uniform(0.006, 0.017);
      const double value =
          random.uniform() < 0.25 ? random.uniform(0.65, 0.85) : random.uniform(0.18, 0.55);
      c.disc(x + 0.3 * r, y + 0.3 * r, r, 0.6, true);  // the stone's own shade
      c.disc(x, y, r, value);
    }
  }
  return c;
}

}  // namespace

// ----------------------------------------------------------------------------------------

MipTexture::MipTexture(int width, int height, double texel_m, bool wrap, std::vector<float> texels)
    : texel_m_(texel_m), inverse_texel_m_(1.0 / texel_m), wrap_(wrap) {
  if (width < 1 || height < 1 ||
      texels.size() != static_cast<std::size_t>(width) * static_cast<std::size_t>(height)) {
    throw std::invalid_argument("MipTexture: size does not match the texels");
  }
  levels_.push_back({width, height, 1.0 / texel_m, 1.0 / texel_m, std::move(texels)});
  while (levels_.back().width > 1 || levels_.back().height > 1) {
    const Level& fine = levels_.back();
    Level coarse;
    coarse.width = std::max(1, (fine.width + 1) / 2);
    coarse.height = std::max(1, (fine.height + 1) / 2);
    // Texel coordinates per metre keep the level covering the same rectangle.
    coarse.texels_per_m_u = fine.texels_per_m_u * coarse.width / fine.width;
    coarse.texels_per_m_v = fine.texels_per_m_v * coarse.height / fine.height;
    coarse.texels.resize(static_cast<std::size_t>(coarse.width) *
                         static_cast<std::size_t>(coarse.height));
    for (int y = 0; y < coarse.height; ++y) {
      for (int x = 0; x < coarse.width; ++x) {
        double sum = 0.0;
        int count = 0;
        for (int dy = 0; dy < 2; ++dy) {
          for (int dx = 0; dx < 2; ++dx) {
            const int fx = 2 * x + dx, fy = 2 * y + dy;
            if (fx >= fine.width || fy >= fine.height) continue;
            sum += static_cast<double>(
                fine.texels[static_cast<std::size_t>(fy) * static_cast<std::size_t>(fine.width) +
                            static_cast<std::size_t>(fx)]);
            ++count;
          }
        }
        coarse.texels[static_cast<std::size_t>(y) * static_cast<std::size_t>(coarse.width) +
                      static_cast<std::size_t>(x)] = static_cast<float>(sum / count);
      }
    }
    levels_.push_back(std::move(coarse));
  }
}

double MipTexture::bilinear(const Level& level, double u_m, double v_m) const {
  double x = u_m * level.texels_per_m_u - 0.5;
  double y = v_m * level.texels_per_m_v - 0.5;
  const double w = level.width, h = level.height;
  int x0, x1, y0, y1;
  double tx, ty;
  if (wrap_) {
    x -= std::floor(x / w) * w;
    y -= std::floor(y / h) * h;
    x0 = std::min(level.width - 1, static_cast<int>(x));
    y0 = std::min(level.height - 1, static_cast<int>(y));
    tx = x - x0;
    ty = y - y0;
    x1 = x0 + 1 == level.width ? 0 : x0 + 1;
    y1 = y0 + 1 == level.height ? 0 : y0 + 1;
  } else {
    x = std::clamp(x, 0.0, w - 1.0);
    y = std::clamp(y, 0.0, h - 1.0);
    x0 = static_cast<int>(x);
    y0 = static_cast<int>(y);
    tx = x - x0;
    ty = y - y0;
    x1 = std::min(x0 + 1, level.width - 1);
    y1 = std::min(y0 + 1, level.height - 1);
  }
  const auto stride = static_cast<std::size_t>(level.width);
  const float* row0 = level.texels.data() + static_cast<std::size_t>(y0) * stride;
  const float* row1 = level.texels.data() + static_cast<std::size_t>(y1) * stride;
  const double a = lerp(static_cast<double>(row0[x0]), static_cast<double>(row0[x1]), tx);
  const double b = lerp(static_cast<double>(row1[x0]), static_cast<double>(row1[x1]), tx);
  return lerp(a, b, ty);
}

double MipTexture::sample(double u_m, double v_m, double footprint_m) const {
  if (levels_.empty()) return 0.5;
  const double ratio = footprint_m * inverse_texel_m_;
  if (!(ratio > 1.0)) return bilinear(levels_[0], u_m, v_m);
  // log2 from the exponent and a linear mantissa (within 0.09 of a level).
  int exponent = 0;
  const double mantissa = std::frexp(ratio, &exponent);  // ratio = mantissa 2^exponent
  const double lod =
      std::min(exponent - 1 + 2.0 * (mantissa - 0.5), static_cast<double>(levels_.size() - 1));
  const auto l0 = static_cast<std::size_t>(lod);
  const double t = lod - static_cast<double>(l0);
  const double fine = bilinear(levels_[l0], u_m, v_m);
  if (t <= 0.0 || l0 + 1 >= levels_.size()) return fine;
  return lerp(fine, bilinear(levels_[l0 + 1], u_m, v_m), t);
}

// ----------------------------------------------------------------------------------------

SwingSceneOptions SwingSceneOptions::from_seed(std::uint64_t seed) {
  SwingSceneOptions o;
  SplitMix64 random(mix_seed(seed, 0x7e87'0e5ULL));
  o.texture_seed = random.next();
  o.texture_contrast = random.uniform(0.75, 1.3);
  o.paint_marks_per_m2 = random.uniform(0.5, 1.2);
  o.bolt_spacing_m = random.uniform(0.14, 0.24);
  o.dirt_amount = random.uniform(0.2, 0.8);
  o.gravel_density = random.uniform(0.5, 1.0);
  o.grating_pitch_x = random.uniform(0.04, 0.06);
  o.grating_pitch_y = random.uniform(0.04, 0.07);
  o.grating_bar_x = random.uniform(0.008, 0.014);
  o.grating_bar_y = random.uniform(0.006, 0.012);
  return o;
}

SwingScene::SwingScene(const SwingSceneOptions& options) : options_(options) {
  const SwingSceneOptions& o = options_;
  if (!(o.texel_size_m > 0.0) || !(o.ground_texel_size_m > 0.0)) {
    throw std::invalid_argument("SwingScene: texel sizes must be positive");
  }
  const double half_length = 0.5 * o.track_length;
  boxes_.push_back({{-half_length, -(o.track_inner_y + o.track_width), 0.0},
                    {half_length, -o.track_inner_y, o.track_height},
                    kTrackFirst});
  boxes_.push_back({{-half_length, o.track_inner_y, 0.0},
                    {half_length, o.track_inner_y + o.track_width, o.track_height},
                    kTrackFirst + 6});
  boxes_.push_back({{-o.frame_half_x, -o.track_inner_y, o.frame_bottom_z},
                    {o.frame_half_x, o.track_inner_y, o.track_height},
                    kFrameFirst});
  for (double x = o.house_min_x + 0.2; x <= o.house_max_x; x += o.post_spacing) {
    post_x_.push_back(x);
  }

  textures_.resize(kSurfaceCount);
  const std::uint64_t seed = o.texture_seed;
  auto seed_of = [seed](int surface) {
    return mix_seed(seed, static_cast<std::uint64_t>(surface) + 1000);
  };
  {
    Canvas c = ground_tile(o, seed_of(kGround));
    textures_[kGround] = to_texture(c, true);
  }
  auto dummy = [] { return MipTexture(2, 2, 1.0, false, std::vector<float>(4, 0.3F)); };
  for (const Box& box : boxes_) {
    const Eigen::Vector3d size = box.hi - box.lo;
    const bool track = box.first_surface != kFrameFirst;
    for (int face = 0; face < 6; ++face) {
      const int surface = box.first_surface + face;
      const int axis = face / 2;
      const double w = axis == 0 ? size.y() : size.x();
      const double h = axis == 2 ? size.y() : size.z();
      const bool hidden = face == 4 || (!track && axis == 1);  // bottoms, frame inside tracks
      if (hidden) {
        textures_[static_cast<std::size_t>(surface)] = dummy();
        continue;
      }
      PaintStyle style;
      style.base = track ? 0.42 : 0.55;
      style.seam_spacing_u = axis == 2 ? 0.9 : 1.3;
      style.seam_spacing_v = axis == 2 ? 1.1 : 0.0;
      Canvas c = track && axis == 2   ? track_top(w, h, o, seed_of(surface))
                 : track && axis == 1 ? track_side(w, h, o, seed_of(surface))
                                      : painted(w, h, o, style, seed_of(surface));
      textures_[static_cast<std::size_t>(surface)] = to_texture(c, false);
    }
  }
  {
    PaintStyle style;
    style.base = 0.55;
    style.seam_spacing_u = 1.7;
    style.seam_spacing_v = 0.45;
    Canvas c = painted(2.0 * kPi * o.body_radius, o.body_top_z - o.track_height, o, style,
                       seed_of(kBodySide));
    textures_[kBodySide] = to_texture(c, false);
  }
  {
    Canvas c =
        gear_ring(2.0 * kPi * o.ring_radius, o.ring_top_z - o.body_top_z, o, seed_of(kRingSide));
    textures_[kRingSide] = to_texture(c, false);
  }
  {
    Canvas c = ring_top(o.ring_radius, o, seed_of(kRingTop));
    textures_[kRingTop] = to_texture(c, false);
  }
  {
    PaintStyle style;
    style.base = 0.32;
    style.seam_spacing_u = 0.7;
    Canvas c = painted(2.0 * kPi * o.pin_radius, o.house_floor_z - o.ring_top_z, o, style,
                       seed_of(kPinSide));
    textures_[kPinSide] = to_texture(c, false);
  }
  {
    SwingSceneOptions coarse = o;
    coarse.texel_size_m = std::max(0.01, o.texel_size_m);
    PaintStyle style;
    style.base = 0.25;
    style.seam_spacing_u = 1.0;
    style.seam_spacing_v = 1.0;
    Canvas c = painted(o.house_max_x - o.house_min_x, 2.0 * (o.house_half_y + o.walkway_width),
                       coarse, style, seed_of(kHouseFloor));
    textures_[kHouseFloor] = to_texture(c, false);
  }
  ground_shade_seed_ = static_cast<double>(mix_seed(seed, 77) >> 40);
}

std::size_t SwingScene::texel_count() const {
  std::size_t n = 0;
  for (const MipTexture& t : textures_) {
    n += static_cast<std::size_t>(t.width()) * static_cast<std::size_t>(t.height());
  }
  return n;
}

namespace {

/// Slab test; entry parameter and entry face (0..5 = -x, +x, -y, +y, -z, +z).
bool ray_box(const Eigen::Vector3d& o, const Eigen::Vector3d& inv, const Eigen::Vector3d& lo,
             const Eigen::Vector3d& hi, double t_min, double t_max, double* t_hit, int* face) {
  double t_near = -kInfinity, t_far = kInfinity;
  int near_face = 0;
  for (int k = 0; k < 3; ++k) {
    double t0 = (lo[k] - o[k]) * inv[k];
    double t1 = (hi[k] - o[k]) * inv[k];
    int f = 2 * k;  // entering through the low face when the ray goes up the axis
    if (t0 > t1) {
      std::swap(t0, t1);
      f = 2 * k + 1;
    }
    if (t0 > t_near) {
      t_near = t0;
      near_face = f;
    }
    t_far = std::min(t_far, t1);
  }
  if (t_near > t_far || t_near <= t_min || t_near >= t_max) return false;
  *t_hit = t_near;
  *face = near_face;
  return true;
}

Eigen::Vector3d safe_inverse(const Eigen::Vector3d& d) {
  Eigen::Vector3d inv;
  for (int k = 0; k < 3; ++k) {
    const double dk = std::abs(d[k]) < 1e-300 ? 1e-300 : d[k];
    inv[k] = 1.0 / dk;
  }
  return inv;
}

/// Entering hit of a vertical cylinder about the z axis (side between z0 and z1, and the
/// top cap when `cap`), for a ray with xy quadratic a t^2 + 2 b t + c0.
bool ray_cylinder(const Eigen::Vector3d& o, const Eigen::Vector3d& d, double a, double b, double c0,
                  double radius, double z0, double z1, bool cap, double t_min, double t_max,
                  double* t_hit, bool* on_cap) {
  if (a > 1e-18) {
    const double c = c0 - radius * radius;
    const double disc = b * b - a * c;
    if (disc >= 0.0 && c > 0.0) {  // origin outside the infinite cylinder
      const double t = (-b - std::sqrt(disc)) / a;
      if (t > t_min && t < t_max) {
        const double z = o.z() + t * d.z();
        if (z >= z0 && z <= z1) {
          *t_hit = t;
          *on_cap = false;
          return true;
        }
      }
    }
  }
  if (cap && d.z() < 0.0 && o.z() > z1) {
    const double t = (z1 - o.z()) / d.z();
    if (t > t_min && t < t_max) {
      const double x = o.x() + t * d.x(), y = o.y() + t * d.y();
      if (x * x + y * y <= radius * radius) {
        *t_hit = t;
        *on_cap = true;
        return true;
      }
    }
  }
  return false;
}

Eigen::Vector3d rotate_z(const Eigen::Vector3d& p, double c, double s) {
  return {c * p.x() - s * p.y(), s * p.x() + c * p.y(), p.z()};
}

}  // namespace

SwingFrameContext SwingScene::frame_context(double swing_rad, const Eigen::Vector3d& sun_dir,
                                            double sun_radius_rad) {
  SwingFrameContext f;
  f.swing_rad = swing_rad;
  f.cos_swing = std::cos(swing_rad);
  f.sin_swing = std::sin(swing_rad);
  f.sun = sun_dir.normalized();
  f.sun_inverse = safe_inverse(f.sun);
  f.sun_house = rotate_z(f.sun, f.cos_swing, -f.sin_swing);
  f.sun_house_inverse = safe_inverse(f.sun_house);
  f.sun_xy2 = f.sun.x() * f.sun.x() + f.sun.y() * f.sun.y();
  f.sun_house_yz = std::sqrt(f.sun_house.y() * f.sun_house.y() + f.sun_house.z() * f.sun_house.z());
  f.sun_house_xy = std::sqrt(f.sun_xy2);
  f.penumbra_per_m = 2.0 * std::tan(sun_radius_rad);
  return f;
}

bool SwingScene::intersect(const Eigen::Vector3d& o, const Eigen::Vector3d& d,
                           const SwingFrameContext& frame, double t_min, SwingHit* hit) const {
  const SwingSceneOptions& opt = options_;
  double best = kInfinity;
  int surface = -1;
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
  if (d.z() < 0.0) {
    const double t = -o.z() / d.z();
    if (t > t_min) {
      best = t;
      surface = kGround;
    }
  }
  const Eigen::Vector3d inv = safe_inverse(d);
  for (const Box& box : boxes_) {
    double t = 0.0;
    int face = 0;
    if (ray_box(o, inv, box.lo, box.hi, t_min, best, &t, &face)) {
      best = t;
      surface = box.first_surface + face;
      normal = Eigen::Vector3d::Zero();
      normal[face / 2] = (face % 2 == 0) ? -1.0 : 1.0;
    }
  }
  const double a = d.x() * d.x() + d.y() * d.y();
  const double b = o.x() * d.x() + o.y() * d.y();
  const double c0 = o.x() * o.x() + o.y() * o.y();
  // All cylinders are coaxial and within the ring's radius: a ray from outside that
  // misses the ring's infinite cylinder misses them all.
  const double c_ring = c0 - opt.ring_radius * opt.ring_radius;
  if (!(c_ring > 0.0 && b * b - a * c_ring < 0.0)) {
    struct Cyl {
      double r, z0, z1;
      bool cap;
      int side, top;
    };
    const Cyl cylinders[] = {
        {opt.body_radius, opt.track_height, opt.body_top_z, false, kBodySide, kBodySide},
        {opt.ring_radius, opt.body_top_z, opt.ring_top_z, true, kRingSide, kRingTop},
        {opt.pin_radius, opt.ring_top_z, opt.house_floor_z, false, kPinSide, kPinSide},
    };
    for (const Cyl& cyl : cylinders) {
      double t = 0.0;
      bool on_cap = false;
      if (ray_cylinder(o, d, a, b, c0, cyl.r, cyl.z0, cyl.z1, cyl.cap, t_min, best, &t, &on_cap)) {
        best = t;
        surface = on_cap ? cyl.top : cyl.side;
        if (on_cap) {
          normal = Eigen::Vector3d::UnitZ();
        } else {
          normal = Eigen::Vector3d(o.x() + t * d.x(), o.y() + t * d.y(), 0.0) / cyl.r;
        }
      }
    }
  }
  const double cs = frame.cos_swing, sn = frame.sin_swing;
  if (d.z() > 0.0 && o.z() < opt.house_floor_z) {
    const double t = (opt.house_floor_z - o.z()) / d.z();
    if (t > t_min && t < best) {
      const Eigen::Vector3d p_house = rotate_z(o + t * d, cs, -sn);
      if (p_house.x() >= opt.house_min_x && p_house.x() <= opt.house_max_x &&
          std::abs(p_house.y()) <= opt.house_half_y + opt.walkway_width) {
        best = t;
        surface = kHouseFloor;
        normal = -Eigen::Vector3d::UnitZ();
      }
    }
  }
  if (surface < 0) return false;
  hit->t = best;
  hit->point = o + best * d;
  hit->normal = normal;
  hit->surface = surface;
  const Eigen::Vector3d& p = hit->point;
  if (surface == kGround) {
    hit->u = p.x();
    hit->v = p.y();
  } else if (surface >= kTrackFirst && surface < kBodySide) {
    const int first = surface < kTrackFirst + 6    ? kTrackFirst
                      : surface < kTrackFirst + 12 ? kTrackFirst + 6
                                                   : kFrameFirst;
    const Box& box = boxes_[static_cast<std::size_t>((first - kTrackFirst) / 6)];
    const int axis = (surface - first) / 2;
    const Eigen::Vector3d q = p - box.lo;
    hit->u = axis == 0 ? q.y() : q.x();
    hit->v = axis == 2 ? q.y() : q.z();
  } else if (surface == kBodySide || surface == kRingSide || surface == kPinSide) {
    const double r = surface == kBodySide   ? opt.body_radius
                     : surface == kRingSide ? opt.ring_radius
                                            : opt.pin_radius;
    const double z0 = surface == kBodySide   ? opt.track_height
                      : surface == kRingSide ? opt.body_top_z
                                             : opt.ring_top_z;
    hit->u = r * (std::atan2(p.y(), p.x()) + kPi);
    hit->v = p.z() - z0;
  } else if (surface == kRingTop) {
    hit->u = p.x() + opt.ring_radius;
    hit->v = p.y() + opt.ring_radius;
  } else {  // house floor, in house coordinates
    const Eigen::Vector3d q = rotate_z(p, cs, -sn);
    hit->u = q.x() - opt.house_min_x;
    hit->v = q.y() + opt.house_half_y + opt.walkway_width;
  }
  return true;
}

double SwingScene::albedo(const SwingHit& hit, double footprint_m) const {
  const double a =
      textures_[static_cast<std::size_t>(hit.surface)].sample(hit.u, hit.v, footprint_m);
  if (hit.surface != kGround) return a;
  // Non-periodic large-scale shading breaks the repetition of the ground tile.
  const double x = hit.point.x() / 2.3 + ground_shade_seed_, y = hit.point.y() / 2.3;
  const double fx = std::floor(x), fy = std::floor(y);
  auto h = [](double i, double j) {
    return lattice_hash(static_cast<std::int64_t>(i), static_cast<std::int64_t>(j), 0x51ULL);
  };
  double tx = x - fx, ty = y - fy;
  tx = tx * tx * (3 - 2 * tx);
  ty = ty * ty * (3 - 2 * ty);
  const double n =
      lerp(lerp(h(fx, fy), h(fx + 1, fy), tx), lerp(h(fx, fy + 1), h(fx + 1, fy + 1), tx), ty);
  return a * (0.8 + 0.4 * n);
}

Eigen::Vector3d SwingScene::shading_normal(const SwingHit& hit, double footprint_m) const {
  if (hit.surface != kRingSide) return hit.normal;
  // Tooth flanks: the normal turns along the circle, faded out when the pixel spans a tooth.
  const double pitch = options_.tooth_pitch;
  const double x = kPi * footprint_m / pitch;
  const double fade = std::exp(-2.0 * x * x);
  const double tilt = 0.5 * fade * std::sin(2.0 * kPi * hit.u / pitch);
  const Eigen::Vector3d tangent(-hit.normal.y(), hit.normal.x(), 0.0);
  return (hit.normal + tilt * tangent).normalized();
}

bool SwingScene::carbody_occludes(const Eigen::Vector3d& o, const SwingFrameContext& frame) const {
  for (const Box& box : boxes_) {
    double t = 0.0;
    int face = 0;
    if (ray_box(o, frame.sun_inverse, box.lo, box.hi, 0.0, kInfinity, &t, &face)) return true;
  }
  const SwingSceneOptions& opt = options_;
  const Eigen::Vector3d& d = frame.sun;
  if (o.z() >= opt.house_floor_z) return false;
  const double a = frame.sun_xy2;
  const double b = o.x() * d.x() + o.y() * d.y();
  const double c0 = o.x() * o.x() + o.y() * o.y();
  const double c_ring = c0 - opt.ring_radius * opt.ring_radius;
  if (c_ring > 0.0 && (b >= 0.0 || b * b - a * c_ring < 0.0)) return false;  // away or past
  double t = 0.0;
  bool cap = false;
  return ray_cylinder(o, d, a, b, c0, opt.body_radius, opt.track_height, opt.body_top_z, false, 0.0,
                      kInfinity, &t, &cap) ||
         ray_cylinder(o, d, a, b, c0, opt.ring_radius, opt.body_top_z, opt.ring_top_z, false, 0.0,
                      kInfinity, &t, &cap) ||
         ray_cylinder(o, d, a, b, c0, opt.pin_radius, opt.ring_top_z, opt.house_floor_z, false, 0.0,
                      kInfinity, &t, &cap);
}

double SwingScene::house_transmission(const Eigen::Vector3d& p, const SwingFrameContext& frame,
                                      double footprint_m, bool* body) const {
  const SwingSceneOptions& o = options_;
  const Eigen::Vector3d& s = frame.sun_house;
  const double spread = frame.penumbra_per_m;
  {
    double t = 0.0;
    int face = 0;
    if (ray_box(p, frame.sun_house_inverse, {o.house_min_x, -o.house_half_y, o.house_floor_z},
                {o.house_max_x, o.house_half_y, o.house_top_z}, 0.0, kInfinity, &t, &face)) {
      *body = true;
      return 0.0;
    }
  }
  if (s.z() <= 1e-6 || p.z() >= o.walkway_z + o.rail_top_height) return 1.0;
  double transmission = 1.0;
  const double outer_y = o.house_half_y + o.walkway_width;
  if (p.z() < o.walkway_z) {
    const double t = (o.walkway_z - p.z()) / s.z();
    const double x = p.x() + t * s.x(), y = p.y() + t * s.y();
    const double ay = std::abs(y);
    const double window = spread * t + footprint_m;
    if (x >= o.house_min_x && x <= o.house_max_x && ay >= o.house_half_y - window &&
        ay <= outer_y + window) {
      // Grating (separable bars, box-filtered), its outer stringer, and the soft edges
      // of the walkway's width.
      const double inside =
          clamp01((ay - o.house_half_y) / window + 0.5) * clamp01((outer_y - ay) / window + 0.5);
      const double bars_x = periodic_bar_coverage(x, o.grating_pitch_x, o.grating_bar_x, window);
      const double bars_y = periodic_bar_coverage(ay, o.grating_pitch_y, o.grating_bar_y, window);
      const double stringer = strip_coverage(ay - (outer_y - 0.03), 0.03, window);
      const double open = (1.0 - bars_x) * (1.0 - bars_y) * (1.0 - stringer);
      transmission *= 1.0 - inside * (1.0 - open);
    }
  }
  // Handrails along x on both sides at rail_y, and their posts.
  const double rail_y = outer_y - 0.03;
  const double syz = frame.sun_house_yz;
  const double sxy = frame.sun_house_xy;
  const double z_lo = o.walkway_z, z_hi = o.walkway_z + o.rail_top_height;
  // Where the ray is between the rail heights (it climbs: s.z > 0).
  const double t_lo = std::max(0.0, (z_lo - p.z()) / s.z());
  const double t_hi = (z_hi + 0.05 - p.z()) / s.z();
  const double y_a = p.y() + t_lo * s.y(), y_b = p.y() + t_hi * s.y();
  const double x_a = p.x() + t_lo * s.x(), x_b = p.x() + t_hi * s.x();
  if (std::max(x_a, x_b) < o.house_min_x - 0.2 || std::min(x_a, x_b) > o.house_max_x + 0.2) {
    return transmission;
  }
  for (const double side : {-1.0, 1.0}) {
    const double y0 = side * rail_y;
    if (y0 < std::min(y_a, y_b) - 0.2 || y0 > std::max(y_a, y_b) + 0.2) continue;
    if (syz > 1e-9) {
      for (const double height : {o.rail_mid_height, o.rail_top_height}) {
        const double z0 = o.walkway_z + height;
        const double t = ((y0 - p.y()) * s.y() + (z0 - p.z()) * s.z()) / (syz * syz);
        if (t <= 0.0) continue;
        const double x = p.x() + t * s.x();
        if (x < o.house_min_x || x > o.house_max_x) continue;
        const double d = ((p.y() - y0) * s.z() - (p.z() - z0) * s.y()) / syz;
        transmission *= 1.0 - strip_coverage(d, o.rail_radius, spread * t + footprint_m);
      }
    }
    if (sxy < 1e-9) continue;
    for (const double x0 : post_x_) {
      const double t = ((x0 - p.x()) * s.x() + (y0 - p.y()) * s.y()) / (sxy * sxy);
      if (t <= 0.0) continue;
      const double z = p.z() + t * s.z();
      if (z < z_lo || z > z_hi) continue;
      const double d = ((p.x() - x0) * s.y() - (p.y() - y0) * s.x()) / sxy;
      transmission *= 1.0 - strip_coverage(d, o.post_radius, spread * t + footprint_m);
    }
  }
  return transmission;
}

SunVisibility SwingScene::sun_visibility(const Eigen::Vector3d& point,
                                         const Eigen::Vector3d& normal,
                                         const SwingFrameContext& frame, double footprint_m) const {
  SunVisibility v;
  if (normal.dot(frame.sun) <= 0.0) {
    v.visibility = 0.0;
    return v;
  }
  const Eigen::Vector3d p = point + 0.003 * normal;
  if (carbody_occludes(p, frame)) {
    v.carbody = true;
    v.visibility = 0.0;
    return v;
  }
  v.visibility = house_transmission(rotate_z(p, frame.cos_swing, -frame.sin_swing), frame,
                                    footprint_m, &v.house_body);
  return v;
}

}  // namespace ekfslam::sim
