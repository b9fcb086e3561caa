#include "ekfslam/plot/svg_figure.hpp"

#include <Eigen/Eigenvalues>
#include <fmt/format.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <stdexcept>
#include <unordered_set>

namespace ekfslam::plot {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

constexpr double kTickFont = 12.0;
constexpr double kLabelFont = 13.0;
constexpr double kTitleFont = 16.0;
constexpr double kPanelTitleFont = 14.0;
constexpr double kLegendFont = 12.0;
constexpr double kTickLength = 5.0;
constexpr double kLegendPad = 8.0;
constexpr double kLegendSwatch = 26.0;
constexpr double kLegendRow = kLegendFont * 1.5;
constexpr double kRangeMargin = 0.04;   // of the data span, each side
constexpr double kDecimatePx = 0.5;     // polyline points closer than this are dropped
constexpr double kScatterCellPx = 1.0;  // one scatter marker per cell of this size
constexpr double kCoordLimit = 1.0e5;   // px; coordinates are clamped to +-this
constexpr double kMinEllipsePx = 0.5;   // smallest drawn semi-axis
constexpr double kPsdTolerance = 1e-9;  // relative, for negative eigenvalues
constexpr double kBandFillOpacity = 0.25;
constexpr const char* kFontFamily = "DejaVu Sans, Helvetica, Arial, sans-serif";
constexpr Color kTextColor{0x22, 0x22, 0x22};
constexpr Color kFrameColor{0x44, 0x44, 0x44};
constexpr Color kGridColor{0xe3, 0xe3, 0xe3};
constexpr Color kMinorGridColor{0xf2, 0xf2, 0xf2};
constexpr Color kReferenceColor{0x55, 0x55, 0x55};

constexpr std::array<Color, 10> kTab10{{{0x1f, 0x77, 0xb4},
                                        {0xff, 0x7f, 0x0e},
                                        {0x2c, 0xa0, 0x2c},
                                        {0xd6, 0x27, 0x28},
                                        {0x94, 0x67, 0xbd},
                                        {0x8c, 0x56, 0x4b},
                                        {0xe3, 0x77, 0xc2},
                                        {0x7f, 0x7f, 0x7f},
                                        {0xbc, 0xbd, 0x22},
                                        {0x17, 0xbe, 0xcf}}};

double pow10(int exponent) { return std::pow(10.0, static_cast<double>(exponent)); }

// An estimate of the rendered width of `text` in a DejaVu-Sans-like font: there are
// no font metrics here, so per-character classes of advance widths (in em).
double text_width(std::string_view text, double font_size) {
  double em = 0.0;
  for (const char ch : text) {
    const auto c = static_cast<unsigned char>(ch);
    if ((c & 0xC0U) == 0x80U) continue;  // UTF-8 continuation byte
    if (c >= '0' && c <= '9') {
      em += 0.636;
    } else if (c == '.' || c == ',' || c == ':' || c == ';' || c == 'i' || c == 'l' ||
               c == 'j' || c == '\'' || c == '|' || c == '!') {
      em += 0.3;
    } else if (c == ' ') {
      em += 0.32;
    } else if (c == '-' || c == 'f' || c == 't' || c == 'r' || c == '(' || c == ')' ||
               c == '[' || c == ']' || c == '/') {
      em += 0.4;
    } else if (c == 'm' || c == 'w' || c == 'M' || c == 'W') {
      em += 0.92;
    } else if (c >= 'A' && c <= 'Z') {
      em += 0.72;
    } else {
      em += 0.62;
    }
  }
  return em * font_size;
}

// ---- SVG text writing ------------------------------------------------------------

// A coordinate or length: at most two decimals, trailing zeros dropped, never "-0",
// never a non-finite value (those are clamped; callers skip them before).
void put_number(std::string& out, double value) {
  if (!std::isfinite(value)) value = 0.0;
  value = std::clamp(value, -kCoordLimit, kCoordLimit);
  std::array<char, 48> buffer{};
  const auto result = std::to_chars(buffer.data(), buffer.data() + buffer.size(), value,
                                    std::chars_format::fixed, 2);
  std::string_view text(buffer.data(), static_cast<std::size_t>(result.ptr - buffer.data()));
  if (text.find('.') != std::string_view::npos) {
    while (text.back() == '0') text.remove_suffix(1);
    if (text.back() == '.') text.remove_suffix(1);
  }
  if (text == "-0") text = "0";
  out += text;
}

std::string num(double value) {
  std::string s;
  put_number(s, value);
  return s;
}

void put_attr(std::string& out, std::string_view name, double value) {
  out += ' ';
  out += name;
  out += "=\"";
  put_number(out, value);
  out += '"';
}

void put_attr(std::string& out, std::string_view name, std::string_view value) {
  out += ' ';
  out += name;
  out += "=\"";
  out += xml_escape(value);
  out += '"';
}

// A paint with its opacity folded in: "#rrggbb", or "rgba(r,g,b,a)" when translucent.
// ImageMagick's own SVG renderer (what `convert` uses without librsvg) ignores
// fill-opacity / stroke-opacity / opacity but honours rgba(), which browsers and
// librsvg read as well.
std::string paint(const Color& color, double opacity) {
  opacity = std::clamp(opacity, 0.0, 1.0);
  if (!(opacity < 1.0)) return color.hex();
  return fmt::format("rgba({},{},{},{:.3g})", color.r, color.g, color.b, opacity);
}

void put_stroke(std::string& out, const Color& color, const Style& style) {
  put_attr(out, "stroke", paint(color, style.opacity));
  put_attr(out, "stroke-width", std::max(0.0, style.stroke_width));
  if (!style.dash.empty()) put_attr(out, "stroke-dasharray", style.dash);
}

const char* anchor_name(Anchor anchor) {
  switch (anchor) {
    case Anchor::kStart: return "start";
    case Anchor::kMiddle: return "middle";
    case Anchor::kEnd: return "end";
  }
  return "start";
}

void put_text(std::string& out, std::string_view cls, double x, double y, std::string_view text,
              double font_size, const Color& color, Anchor anchor, bool bold = false,
              std::string_view transform = {}) {
  out += "<text";
  put_attr(out, "class", cls);
  if (transform.empty()) {
    put_attr(out, "x", x);
    put_attr(out, "y", y);
  } else {
    put_attr(out, "x", 0.0);
    put_attr(out, "y", 0.0);
    put_attr(out, "transform", transform);
  }
  put_attr(out, "font-size", font_size);
  put_attr(out, "font-family", kFontFamily);
  put_attr(out, "fill", color.hex());
  out += " stroke=\"none\"";  // ImageMagick strokes text by default
  if (anchor != Anchor::kStart) put_attr(out, "text-anchor", anchor_name(anchor));
  if (bold) put_attr(out, "font-weight", "bold");
  out += '>';
  out += xml_escape(text);
  out += "</text>\n";
}

// ---- ranges and mapping ----------------------------------------------------------

struct Span {
  double lo = kInf;
  double hi = -kInf;
  void add(double v) {
    if (!std::isfinite(v)) return;
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
  void add(const Span& other) {
    if (other.empty()) return;
    add(other.lo);
    add(other.hi);
  }
  bool empty() const { return !(lo <= hi); }
};

// y as drawn: log10 on a log axis (NaN for y <= 0).
double transform_y(double y, bool log_y) {
  if (!log_y) return y;
  return y > 0.0 ? std::log10(y) : kNaN;
}

// The visible range (transformed) from the data span and an optional manual limit.
std::pair<double, double> finalize_span(const Span& span,
                                        const std::optional<std::pair<double, double>>& limit,
                                        bool log_scale) {
  if (limit) {
    if (!log_scale) return *limit;
    if (limit->first > 0.0) return {std::log10(limit->first), std::log10(limit->second)};
  }
  if (span.empty()) return {0.0, 1.0};
  double lo = span.lo;
  double hi = span.hi;
  const double extent = hi - lo;
  if (!(extent > 1e-12 * std::max(std::abs(lo), std::abs(hi)))) {
    const double half = log_scale ? 0.5 : (lo != 0.0 ? 0.05 * std::abs(lo) : 0.5);
    return {lo - half, hi + half};
  }
  return {lo - kRangeMargin * extent, hi + kRangeMargin * extent};
}

struct Mapper {
  double left = 0.0, top = 0.0, width = 1.0, height = 1.0;
  double x0 = 0.0, x1 = 1.0, y0 = 0.0, y1 = 1.0;  // y transformed
  bool log_y = false;

  double sx() const { return width / (x1 - x0); }
  double sy() const { return height / (y1 - y0); }
  double px(double x) const { return left + (x - x0) * sx(); }
  double py_transformed(double ty) const { return top + height - (ty - y0) * sy(); }
  double py(double y) const { return py_transformed(transform_y(y, log_y)); }
  // Pixels, or NaN coordinates when the point cannot be drawn.
  Eigen::Vector2d operator()(double x, double y) const {
    const double u = px(x);
    const double v = py(y);
    if (!std::isfinite(u) || !std::isfinite(v)) return {kNaN, kNaN};
    return {u, v};
  }
  double right() const { return left + width; }
  double bottom() const { return top + height; }
};

// ---- clipping to the plot area ---------------------------------------------------
// Done here rather than with an SVG clipPath, which ImageMagick's renderer gets wrong.

struct Rect {
  double x0 = 0.0, y0 = 0.0, x1 = 0.0, y1 = 0.0;
  bool contains(const Eigen::Vector2d& p, double tolerance = 0.0) const {
    return p.x() >= x0 - tolerance && p.x() <= x1 + tolerance && p.y() >= y0 - tolerance &&
           p.y() <= y1 + tolerance;
  }
};

// Liang-Barsky: clips segment a-b to r; false when nothing is left. Ends inside the
// rectangle are returned bit for bit.
bool clip_segment(Eigen::Vector2d& a, Eigen::Vector2d& b, const Rect& r) {
  const Eigen::Vector2d d = b - a;
  double t0 = 0.0;
  double t1 = 1.0;
  const auto test = [&](double p, double q) {
    if (p == 0.0) return q >= 0.0;
    const double t = q / p;
    if (p < 0.0) {
      if (t > t1) return false;
      t0 = std::max(t0, t);
    } else {
      if (t < t0) return false;
      t1 = std::min(t1, t);
    }
    return true;
  };
  if (!test(-d.x(), a.x() - r.x0) || !test(d.x(), r.x1 - a.x()) || !test(-d.y(), a.y() - r.y0) ||
      !test(d.y(), r.y1 - a.y())) {
    return false;
  }
  const Eigen::Vector2d start = a;
  if (t1 < 1.0) b = start + t1 * d;
  if (t0 > 0.0) a = start + t0 * d;
  return true;
}

// The parts of a polyline inside r.
std::vector<std::vector<Eigen::Vector2d>> clip_polyline(const std::vector<Eigen::Vector2d>& run,
                                                        const Rect& r) {
  std::vector<std::vector<Eigen::Vector2d>> pieces;
  if (run.size() == 1) {
    if (r.contains(run[0])) pieces.push_back(run);
    return pieces;
  }
  std::vector<Eigen::Vector2d> current;
  for (std::size_t i = 0; i + 1 < run.size(); ++i) {
    Eigen::Vector2d a = run[i];
    Eigen::Vector2d b = run[i + 1];
    if (!clip_segment(a, b, r)) {
      if (!current.empty()) pieces.push_back(std::move(current));
      current.clear();
      continue;
    }
    if (!current.empty() && current.back() != a) {
      pieces.push_back(std::move(current));
      current.clear();
    }
    if (current.empty()) current.push_back(a);
    current.push_back(b);
  }
  if (!current.empty()) pieces.push_back(std::move(current));
  return pieces;
}

// Sutherland-Hodgman: a polygon clipped to r (empty when nothing is left).
std::vector<Eigen::Vector2d> clip_polygon(std::vector<Eigen::Vector2d> polygon, const Rect& r) {
  const auto clip_edge = [&](const auto& inside, const auto& cross) {
    std::vector<Eigen::Vector2d> out;
    out.reserve(polygon.size() + 4);
    for (std::size_t i = 0; i < polygon.size(); ++i) {
      const Eigen::Vector2d& p = polygon[i];
      const Eigen::Vector2d& q = polygon[(i + 1) % polygon.size()];
      const bool p_in = inside(p);
      const bool q_in = inside(q);
      if (p_in) out.push_back(p);
      if (p_in != q_in) out.push_back(cross(p, q));
    }
    polygon = std::move(out);
  };
  const auto at_x = [](double x) {
    return [x](const Eigen::Vector2d& p, const Eigen::Vector2d& q) {
      const double t = (x - p.x()) / (q.x() - p.x());
      return Eigen::Vector2d(x, p.y() + t * (q.y() - p.y()));
    };
  };
  const auto at_y = [](double y) {
    return [y](const Eigen::Vector2d& p, const Eigen::Vector2d& q) {
      const double t = (y - p.y()) / (q.y() - p.y());
      return Eigen::Vector2d(p.x() + t * (q.x() - p.x()), y);
    };
  };
  clip_edge([&](const Eigen::Vector2d& p) { return p.x() >= r.x0; }, at_x(r.x0));
  if (polygon.empty()) return polygon;
  clip_edge([&](const Eigen::Vector2d& p) { return p.x() <= r.x1; }, at_x(r.x1));
  if (polygon.empty()) return polygon;
  clip_edge([&](const Eigen::Vector2d& p) { return p.y() >= r.y0; }, at_y(r.y0));
  if (polygon.empty()) return polygon;
  clip_edge([&](const Eigen::Vector2d& p) { return p.y() <= r.y1; }, at_y(r.y1));
  if (polygon.size() < 3) polygon.clear();
  return polygon;
}

Rect plot_rect(const Mapper& m) { return {m.left, m.top, m.right(), m.bottom()}; }

Mapper mapper_of(const AxesLayout& layout) {
  Mapper m;
  m.left = layout.left;
  m.top = layout.top;
  m.width = layout.width;
  m.height = layout.height;
  m.x0 = layout.x_min;
  m.x1 = layout.x_max;
  m.log_y = layout.log_y;
  m.y0 = layout.log_y ? std::log10(layout.y_min) : layout.y_min;
  m.y1 = layout.log_y ? std::log10(layout.y_max) : layout.y_max;
  return m;
}

// Symmetrised, PSD-clamped covariance, or nullopt for the ones ellipse() skips.
std::optional<Eigen::Matrix2d> sanitize_covariance(const Eigen::Matrix2d& covariance) {
  if (!covariance.allFinite()) return std::nullopt;
  const Eigen::Matrix2d symmetric = 0.5 * (covariance + covariance.transpose());
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> solver(symmetric);
  Eigen::Vector2d values = solver.eigenvalues();  // ascending
  const double largest = values.cwiseAbs().maxCoeff();
  if (!(largest > 0.0) || !std::isfinite(largest)) return std::nullopt;
  if (values(0) < -kPsdTolerance * largest) return std::nullopt;
  values = values.cwiseMax(0.0);
  if (!(values(1) > 0.0)) return std::nullopt;
  return solver.eigenvectors() * values.asDiagonal() * solver.eigenvectors().transpose();
}

std::string shell_quote(const std::string& text) {
  std::string quoted = "'";
  for (const char c : text) {
    if (c == '\'') {
      quoted += "'\\''";
    } else {
      quoted += c;
    }
  }
  quoted += '\'';
  return quoted;
}

bool is_executable(const std::filesystem::path& path) {
  return ::access(path.c_str(), X_OK) == 0 && !std::filesystem::is_directory(path);
}

std::string find_convert() {
  if (is_executable("/usr/bin/convert")) return "/usr/bin/convert";
  if (const char* env_path = std::getenv("PATH")) {
    std::string_view rest(env_path);
    while (!rest.empty()) {
      const auto colon = rest.find(':');
      const std::string_view dir = rest.substr(0, colon);
      rest = colon == std::string_view::npos ? std::string_view{} : rest.substr(colon + 1);
      if (dir.empty()) continue;
      const std::filesystem::path candidate = std::filesystem::path(dir) / "convert";
      if (is_executable(candidate)) return candidate.string();
    }
  }
  return {};
}

bool ends_with_png(const std::string& path) {
  if (path.size() < 4) return false;
  std::string tail = path.substr(path.size() - 4);
  std::transform(tail.begin(), tail.end(), tail.begin(),
                 [](char c) { return static_cast<char>(std::tolower(static_cast<unsigned char>(c))); });
  return tail == ".png";
}

void save_as(const Figure& figure, const std::string& path) {
  if (ends_with_png(path)) {
    figure.save_png(path);
  } else {
    figure.save(path);
  }
}

}  // namespace

// ---------------------------------------------------------------------------------
// Colours

Color Color::from_hex(std::string_view hex) {
  if (!hex.empty() && hex.front() == '#') hex.remove_prefix(1);
  if (hex.size() != 6) throw std::invalid_argument(fmt::format("Color::from_hex: bad colour '{}'", hex));
  unsigned value = 0;
  const auto result = std::from_chars(hex.data(), hex.data() + hex.size(), value, 16);
  if (result.ec != std::errc{} || result.ptr != hex.data() + hex.size()) {
    throw std::invalid_argument(fmt::format("Color::from_hex: bad colour '{}'", hex));
  }
  return Color{static_cast<std::uint8_t>((value >> 16U) & 0xFFU),
               static_cast<std::uint8_t>((value >> 8U) & 0xFFU),
               static_cast<std::uint8_t>(value & 0xFFU)};
}

std::string Color::hex() const { return fmt::format("#{:02x}{:02x}{:02x}", r, g, b); }

Color tab10(std::size_t index) { return kTab10[index % kTab10.size()]; }

// ---------------------------------------------------------------------------------
// Building blocks

Ticks nice_ticks(double lo, double hi, int max_ticks) {
  if (!std::isfinite(lo) || !std::isfinite(hi) || !(lo < hi) || max_ticks < 1) {
    throw std::invalid_argument(
        fmt::format("nice_ticks: need finite lo < hi and max_ticks >= 1 (got {}, {}, {})", lo, hi,
                    max_ticks));
  }
  const double raw = (hi - lo) / static_cast<double>(max_ticks);
  const int base = static_cast<int>(std::floor(std::log10(raw)));
  struct Choice {
    int multiplier = 1;
    int exponent = 0;
    long long first = 0;
    long long last = -1;
    long long count() const { return last - first + 1; }
  };
  std::optional<Choice> previous;
  std::optional<Choice> chosen;
  for (int exponent = base - 1; exponent <= base + 2 && !chosen; ++exponent) {
    for (const int multiplier : {1, 2, 5}) {
      const double step = multiplier * pow10(exponent);
      Choice c{multiplier, exponent, static_cast<long long>(std::ceil(lo / step - 1e-9)),
               static_cast<long long>(std::floor(hi / step + 1e-9))};
      if (c.count() <= max_ticks) {
        chosen = (c.count() < 2 && previous) ? *previous : c;
        break;
      }
      previous = c;
    }
  }
  if (!chosen) chosen = previous;  // unreachable: the last candidate gives <= 1 tick
  Ticks ticks;
  ticks.step = chosen->multiplier * pow10(chosen->exponent);
  for (long long i = chosen->first; i <= chosen->last; ++i) {
    // i * m * 10^e computed so that 0.1-steps give 0.3, not 0.30000000000000004.
    const double units = static_cast<double>(i) * chosen->multiplier;
    ticks.values.push_back(chosen->exponent >= 0 ? units * pow10(chosen->exponent)
                                                 : units / pow10(-chosen->exponent));
  }
  ticks.labels = format_ticks(ticks.values, ticks.step);
  return ticks;
}

std::vector<std::string> format_ticks(const std::vector<double>& values, double step) {
  std::vector<std::string> labels;
  labels.reserve(values.size());
  if (!(step > 0.0) || !std::isfinite(step)) {
    for (const double v : values) labels.push_back(fmt::format("{:g}", v));
    return labels;
  }
  const int step_exponent = static_cast<int>(std::floor(std::log10(step) + 1e-9));
  double max_abs = 0.0;
  for (const double v : values) max_abs = std::max(max_abs, std::abs(v));
  const bool scientific = max_abs >= 1e6 || step < 1e-4;
  for (double v : values) {
    if (std::abs(v) < step * 1e-6) v = 0.0;  // no "-0.0"
    if (!scientific) {
      labels.push_back(fmt::format("{:.{}f}", v, std::max(0, -step_exponent)));
      continue;
    }
    if (v == 0.0) {
      labels.emplace_back("0");
      continue;
    }
    int exponent = static_cast<int>(std::floor(std::log10(std::abs(v)) + 1e-12));
    double mantissa = v / pow10(exponent);
    int decimals = std::clamp(exponent - step_exponent, 0, 8);
    // 9.96e5 with no decimals would print as "10e5": carry into the exponent.
    if (std::abs(std::round(mantissa * pow10(decimals))) >= pow10(decimals + 1)) {
      ++exponent;
      mantissa /= 10.0;
      decimals = std::clamp(exponent - step_exponent, 0, 8);
    }
    std::string m = fmt::format("{:.{}f}", mantissa, decimals);
    if (m.find('.') != std::string::npos) {
      while (m.back() == '0') m.pop_back();
      if (m.back() == '.') m.pop_back();
    }
    labels.push_back(fmt::format("{}e{}", m, exponent));
  }
  return labels;
}

std::string format_log_tick(double value) {
  if (!(value > 0.0) || !std::isfinite(value)) return fmt::format("{:g}", value);
  int exponent = static_cast<int>(std::floor(std::log10(value) + 1e-9));
  double mantissa = value / pow10(exponent);
  if (mantissa >= 9.9999995) {
    mantissa /= 10.0;
    ++exponent;
  }
  if (exponent >= -3 && exponent <= 4) return fmt::format("{:g}", value);
  const double rounded = std::round(mantissa);
  if (std::abs(mantissa - rounded) < 1e-6) {
    return fmt::format("{}e{}", static_cast<int>(rounded), exponent);
  }
  return fmt::format("{:.3g}e{}", mantissa, exponent);
}

Ticks log_ticks(double lo, double hi, int max_ticks, std::vector<double>* minor) {
  if (!(lo > 0.0) || !(hi > lo) || !std::isfinite(hi) || max_ticks < 1) {
    throw std::invalid_argument(
        fmt::format("log_ticks: need 0 < lo < hi finite and max_ticks >= 1 (got {}, {})", lo, hi));
  }
  if (minor) minor->clear();
  const double a = std::log10(lo);
  const double b = std::log10(hi);
  const int d0 = static_cast<int>(std::ceil(a - 1e-9));
  const int d1 = static_cast<int>(std::floor(b + 1e-9));
  const auto inside = [&](double v) { return v >= lo * (1 - 1e-9) && v <= hi * (1 + 1e-9); };
  Ticks ticks;
  if (d1 - d0 + 1 >= 2) {
    const int decades = d1 - d0 + 1;
    int every = 1;
    while ((decades + every - 1) / every > max_ticks && every < decades) ++every;
    for (int d = d0; d <= d1; ++d) {
      if (((d % every) + every) % every == 0) ticks.values.push_back(pow10(d));
    }
    if (ticks.values.size() < 2) {  // e.g. every = 3 over 10^1..10^4 picked only 10^3
      ticks.values = {pow10(d0), pow10(d1)};
    }
    if (minor && every == 1) {
      for (int d = static_cast<int>(std::floor(a)); d <= d1; ++d) {
        for (int m = 2; m <= 9; ++m) {
          const double v = m * pow10(d);
          if (inside(v)) minor->push_back(v);
        }
      }
    }
  } else {
    const auto multiples = [&](std::initializer_list<int> ms) {
      std::vector<double> out;
      for (int e = static_cast<int>(std::floor(a)) - 1; e <= static_cast<int>(std::floor(b)); ++e) {
        for (const int m : ms) {
          const double v = m * pow10(e);
          if (inside(v)) out.push_back(v);
        }
      }
      return out;
    };
    std::vector<double> coarse = multiples({1, 2, 5});
    std::vector<double> fine = multiples({1, 2, 3, 4, 5, 6, 7, 8, 9});
    if (coarse.size() >= 2) {
      ticks.values = coarse;
    } else if (fine.size() >= 2 && static_cast<int>(fine.size()) <= max_ticks) {
      ticks.values = fine;
    } else {  // less than a factor of ~2: plain linear ticks read best
      Ticks linear = nice_ticks(lo, hi, max_ticks);
      linear.step = 0.0;
      return linear;
    }
  }
  for (const double v : ticks.values) ticks.labels.push_back(format_log_tick(v));
  return ticks;
}

std::vector<Eigen::Vector2d> decimate_polyline(std::span<const Eigen::Vector2d> points,
                                               double min_distance) {
  std::vector<Eigen::Vector2d> kept;
  if (points.size() <= 2) {
    kept.assign(points.begin(), points.end());
    return kept;
  }
  const double min_squared = min_distance * min_distance;
  kept.push_back(points.front());
  for (std::size_t i = 1; i + 1 < points.size(); ++i) {
    if ((points[i] - kept.back()).squaredNorm() >= min_squared) kept.push_back(points[i]);
  }
  kept.push_back(points.back());
  return kept;
}

std::optional<EllipseGeometry> covariance_ellipse(const Eigen::Matrix2d& covariance,
                                                  double n_sigma) {
  if (!(n_sigma > 0.0) || !std::isfinite(n_sigma)) {
    throw std::invalid_argument(fmt::format("covariance_ellipse: n_sigma must be > 0, got {}", n_sigma));
  }
  const auto clean = sanitize_covariance(covariance);
  if (!clean) return std::nullopt;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> solver(*clean);
  const Eigen::Vector2d values = solver.eigenvalues().cwiseMax(0.0);
  const Eigen::Vector2d major = solver.eigenvectors().col(1);
  double angle = std::atan2(major.y(), major.x());
  if (angle <= -std::numbers::pi / 2) angle += std::numbers::pi;
  if (angle > std::numbers::pi / 2) angle -= std::numbers::pi;
  return EllipseGeometry{n_sigma * std::sqrt(values(1)), n_sigma * std::sqrt(values(0)), angle};
}

namespace {

// Length of the valid UTF-8 sequence starting at text[i] (>= 0x80), or 0 if invalid.
std::size_t utf8_sequence_length(std::string_view text, std::size_t i) {
  const auto byte = [&](std::size_t k) { return static_cast<unsigned char>(text[k]); };
  const unsigned char lead = byte(i);
  std::size_t length = 0;
  unsigned char lo = 0x80, hi = 0xBF;  // allowed range of the second byte
  if (lead >= 0xC2 && lead <= 0xDF) {
    length = 2;
  } else if (lead >= 0xE0 && lead <= 0xEF) {
    length = 3;
    if (lead == 0xE0) lo = 0xA0;  // overlong
    if (lead == 0xED) hi = 0x9F;  // surrogates
  } else if (lead >= 0xF0 && lead <= 0xF4) {
    length = 4;
    if (lead == 0xF0) lo = 0x90;
    if (lead == 0xF4) hi = 0x8F;
  } else {
    return 0;
  }
  if (i + length > text.size()) return 0;
  if (byte(i + 1) < lo || byte(i + 1) > hi) return 0;
  for (std::size_t k = 2; k < length; ++k) {
    if ((byte(i + k) & 0xC0U) != 0x80U) return 0;
  }
  return length;
}

}  // namespace

std::string xml_escape(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  for (std::size_t i = 0; i < text.size();) {
    const char ch = text[i];
    const auto c = static_cast<unsigned char>(ch);
    if (c >= 0x80U) {
      const std::size_t length = utf8_sequence_length(text, i);
      if (length == 0) {
        out += "\xEF\xBF\xBD";  // U+FFFD for a byte that is not UTF-8
        ++i;
      } else {
        out.append(text.substr(i, length));
        i += length;
      }
      continue;
    }
    switch (ch) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&apos;"; break;
      default:
        if (c >= 0x20U || c == '\t' || c == '\n' || c == '\r') out += ch;  // others are not XML 1.0
    }
    ++i;
  }
  return out;
}

Eigen::Vector2d AxesLayout::to_pixel(const Eigen::Vector2d& data) const {
  return mapper_of(*this)(data.x(), data.y());
}

// ---------------------------------------------------------------------------------
// Axes

namespace {

void check_sizes(std::size_t a, std::size_t b, const char* what) {
  if (a != b) {
    throw std::invalid_argument(fmt::format("Axes::{}: sizes differ ({} vs {})", what, a, b));
  }
}

void split_points(std::span<const Eigen::Vector2d> points, std::vector<double>& xs,
                  std::vector<double>& ys) {
  xs.reserve(points.size());
  ys.reserve(points.size());
  for (const auto& p : points) {
    xs.push_back(p.x());
    ys.push_back(p.y());
  }
}

}  // namespace

Color Axes::next_color(const Style& style) {
  if (style.color) return *style.color;
  return tab10(color_index_++);
}

Axes& Axes::line(std::span<const double> xs, std::span<const double> ys, Style style) {
  check_sizes(xs.size(), ys.size(), "line");
  detail::Item item;
  item.kind = detail::ItemKind::kLine;
  item.x.assign(xs.begin(), xs.end());
  item.y.assign(ys.begin(), ys.end());
  item.color = next_color(style);
  item.style = std::move(style);
  items_.push_back(std::move(item));
  return *this;
}

Axes& Axes::line(std::span<const Eigen::Vector2d> points, Style style) {
  std::vector<double> xs, ys;
  split_points(points, xs, ys);
  return line(xs, ys, std::move(style));
}

Axes& Axes::scatter(std::span<const double> xs, std::span<const double> ys, Style style) {
  check_sizes(xs.size(), ys.size(), "scatter");
  detail::Item item;
  item.kind = detail::ItemKind::kScatter;
  item.x.assign(xs.begin(), xs.end());
  item.y.assign(ys.begin(), ys.end());
  item.color = next_color(style);
  item.style = std::move(style);
  items_.push_back(std::move(item));
  return *this;
}

Axes& Axes::scatter(std::span<const Eigen::Vector2d> points, Style style) {
  std::vector<double> xs, ys;
  split_points(points, xs, ys);
  return scatter(xs, ys, std::move(style));
}

bool Axes::ellipse(const Eigen::Vector2d& center, const Eigen::Matrix2d& covariance,
                   double n_sigma, Style style) {
  const std::array<Eigen::Vector2d, 1> centers{center};
  const std::array<Eigen::Matrix2d, 1> covariances{covariance};
  return ellipses(centers, covariances, n_sigma, std::move(style)) == 1;
}

std::size_t Axes::ellipses(std::span<const Eigen::Vector2d> centers,
                           std::span<const Eigen::Matrix2d> covariances, double n_sigma,
                           Style style) {
  check_sizes(centers.size(), covariances.size(), "ellipses");
  if (!(n_sigma > 0.0) || !std::isfinite(n_sigma)) {
    throw std::invalid_argument(fmt::format("Axes::ellipses: n_sigma must be > 0, got {}", n_sigma));
  }
  detail::Item item;
  item.kind = detail::ItemKind::kEllipses;
  item.n_sigma = n_sigma;
  for (std::size_t i = 0; i < centers.size(); ++i) {
    if (!centers[i].allFinite()) continue;
    const auto clean = sanitize_covariance(covariances[i]);
    if (!clean) continue;
    item.x.push_back(centers[i].x());
    item.y.push_back(centers[i].y());
    item.covariances.push_back(*clean);
  }
  const std::size_t drawn = item.x.size();
  if (drawn == 0) return 0;  // nothing drawn: no colour used, no legend entry
  item.color = next_color(style);
  item.style = std::move(style);
  items_.push_back(std::move(item));
  return drawn;
}

Axes& Axes::band(std::span<const double> xs, std::span<const double> lower,
                 std::span<const double> upper, Style style) {
  check_sizes(xs.size(), lower.size(), "band");
  check_sizes(xs.size(), upper.size(), "band");
  detail::Item item;
  item.kind = detail::ItemKind::kBand;
  item.x.assign(xs.begin(), xs.end());
  item.y.assign(lower.begin(), lower.end());
  item.y2.assign(upper.begin(), upper.end());
  item.color = next_color(style);
  item.style = std::move(style);
  items_.push_back(std::move(item));
  return *this;
}

Axes& Axes::hband(double y0, double y1, Style style) {
  detail::Item item;
  item.kind = detail::ItemKind::kHBand;
  item.y = {std::min(y0, y1), std::max(y0, y1)};
  item.color = style.color.value_or(kReferenceColor);
  item.style = std::move(style);
  items_.push_back(std::move(item));
  return *this;
}

Axes& Axes::hline(double y, Style style) {
  detail::Item item;
  item.kind = detail::ItemKind::kHLine;
  item.y = {y};
  item.color = style.color.value_or(kReferenceColor);
  item.style = std::move(style);
  items_.push_back(std::move(item));
  return *this;
}

Axes& Axes::vline(double x, Style style) {
  detail::Item item;
  item.kind = detail::ItemKind::kVLine;
  item.x = {x};
  item.color = style.color.value_or(kReferenceColor);
  item.style = std::move(style);
  items_.push_back(std::move(item));
  return *this;
}

Axes& Axes::text(double x, double y, std::string text, TextStyle style) {
  detail::Item item;
  item.kind = detail::ItemKind::kText;
  item.x = {x};
  item.y = {y};
  item.text = std::move(text);
  item.text_style = style;
  items_.push_back(std::move(item));
  return *this;
}

Axes& Axes::set_title(std::string title) {
  title_ = std::move(title);
  return *this;
}
Axes& Axes::set_xlabel(std::string label) {
  xlabel_ = std::move(label);
  return *this;
}
Axes& Axes::set_ylabel(std::string label) {
  ylabel_ = std::move(label);
  return *this;
}
Axes& Axes::set_equal_aspect(bool on) {
  equal_aspect_ = on;
  return *this;
}
Axes& Axes::set_log_y(bool on) {
  log_y_ = on;
  return *this;
}
Axes& Axes::set_xlim(double lo, double hi) {
  if (!std::isfinite(lo) || !std::isfinite(hi) || !(lo < hi)) {
    throw std::invalid_argument(fmt::format("Axes::set_xlim: need finite lo < hi (got {}, {})", lo, hi));
  }
  xlim_ = {lo, hi};
  return *this;
}
Axes& Axes::set_ylim(double lo, double hi) {
  if (!std::isfinite(lo) || !std::isfinite(hi) || !(lo < hi)) {
    throw std::invalid_argument(fmt::format("Axes::set_ylim: need finite lo < hi (got {}, {})", lo, hi));
  }
  ylim_ = {lo, hi};
  return *this;
}
Axes& Axes::set_grid(bool on) {
  grid_ = on;
  return *this;
}
Axes& Axes::set_legend(LegendLocation location) {
  legend_ = location;
  return *this;
}

// ---------------------------------------------------------------------------------
// Figure layout and rendering

struct detail::Access {
  struct Panel {
    AxesLayout layout;
    std::vector<double> y_minor;
  };
  struct Computed {
    std::vector<Panel> panels;
    double y_label_x = 0.0;  // baseline of the rotated y labels
  };

  // The automatic ranges of one axes on its own: data plus margins (y transformed).
  static std::pair<std::pair<double, double>, std::pair<double, double>> auto_ranges(const Axes& a) {
    Span xs, ys;
    data_spans(a, xs, ys);
    return {finalize_span(xs, a.xlim_, false), finalize_span(ys, a.ylim_, a.log_y_)};
  }

  // Width and height of the legend box in px; zero without a legend.
  static std::pair<double, double> legend_size(const Axes& a) {
    if (a.legend_ == LegendLocation::kNone) return {0.0, 0.0};
    const auto entries = legend_entries(a);
    if (entries.empty()) return {0.0, 0.0};
    double widest = 0.0;
    for (const auto& e : entries) widest = std::max(widest, text_width(e.style.label, kLegendFont));
    return {kLegendPad + kLegendSwatch + 6.0 + widest + kLegendPad,
            2.0 * 5.0 + kLegendRow * static_cast<double>(entries.size())};
  }

  // Data extents of one axes: x in data units, y transformed.
  static void data_spans(const Axes& a, Span& xs, Span& ys) {
    const bool lg = a.log_y_;
    for (const Item& item : a.items_) {
      switch (item.kind) {
        case ItemKind::kLine:
        case ItemKind::kScatter:
          for (std::size_t i = 0; i < item.x.size(); ++i) {
            const double ty = transform_y(item.y[i], lg);
            if (std::isfinite(item.x[i]) && std::isfinite(ty)) {
              xs.add(item.x[i]);
              ys.add(ty);
            }
          }
          break;
        case ItemKind::kBand:
          for (std::size_t i = 0; i < item.x.size(); ++i) {
            if (!std::isfinite(item.x[i]) || !std::isfinite(item.y[i]) || !std::isfinite(item.y2[i])) {
              continue;
            }
            xs.add(item.x[i]);
            ys.add(transform_y(item.y[i], lg));
            ys.add(transform_y(item.y2[i], lg));
          }
          break;
        case ItemKind::kHBand:
        case ItemKind::kHLine:
          for (const double y : item.y) ys.add(transform_y(y, lg));
          break;
        case ItemKind::kVLine:
          xs.add(item.x[0]);
          break;
        case ItemKind::kEllipses:
          for (std::size_t i = 0; i < item.x.size(); ++i) {
            const Eigen::Matrix2d& c = item.covariances[i];
            const double hx = item.n_sigma * std::sqrt(std::max(0.0, c(0, 0)));
            const double hy = item.n_sigma * std::sqrt(std::max(0.0, c(1, 1)));
            xs.add(item.x[i] - hx);
            xs.add(item.x[i] + hx);
            ys.add(transform_y(item.y[i] - hy, lg));
            ys.add(transform_y(item.y[i] + hy, lg));
            ys.add(transform_y(item.y[i], lg));
          }
          break;
        case ItemKind::kText:
          break;
      }
    }
  }

  static Ticks choose_linear_ticks(double lo, double hi, double length_px, bool horizontal) {
    int max_ticks = horizontal ? std::clamp(static_cast<int>(length_px / 70.0), 3, 10)
                               : std::clamp(static_cast<int>(length_px / 50.0), 2, 10);
    for (;; --max_ticks) {
      Ticks t = nice_ticks(lo, hi, max_ticks);
      if (max_ticks <= 2) return t;
      const double spacing = t.step / (hi - lo) * length_px;
      double need = kTickFont * 1.6;
      if (horizontal) {
        double widest = 0.0;
        for (const auto& label : t.labels) widest = std::max(widest, text_width(label, kTickFont));
        need = widest + 14.0;
      }
      if (spacing >= need) return t;
    }
  }

  static Computed compute(const Figure& f) {
    const std::size_t n = f.axes_.size();
    const double W = f.width_;
    const double H = f.height_;
    const Axes& bottom_axes = f.axes_.back();

    // Vertical layout: independent of the data.
    const double top0 = f.title_.empty() ? 0.0 : kTitleFont + 14.0;
    const double bottom_reserve = kTickLength + 4.0 + kTickFont + 6.0 +
                                  (bottom_axes.xlabel_.empty() ? 0.0 : kLabelFont + 8.0) + 8.0;
    const double gap = 14.0;
    std::vector<double> title_band(n);
    double fixed = top0 + bottom_reserve + gap * static_cast<double>(n - 1);
    for (std::size_t i = 0; i < n; ++i) {
      title_band[i] = f.axes_[i].title_.empty() ? (i == 0 ? 12.0 : 0.0) : kPanelTitleFont + 12.0;
      fixed += title_band[i];
    }
    const double h = std::max(40.0, (H - fixed) / static_cast<double>(n));
    std::vector<double> tops(n);
    double cursor = top0;
    for (std::size_t i = 0; i < n; ++i) {
      cursor += title_band[i];
      tops[i] = cursor;
      cursor += h + gap;
    }

    // Data ranges; x is shared by the stack.
    Span x_span;
    std::vector<Span> y_spans(n);
    std::optional<std::pair<double, double>> xlim;
    for (std::size_t i = 0; i < n; ++i) {
      Span xs;
      data_spans(f.axes_[i], xs, y_spans[i]);
      x_span.add(xs);
      if (!xlim && f.axes_[i].xlim_) xlim = f.axes_[i].xlim_;
    }
    const auto x_auto = finalize_span(x_span, xlim, false);
    std::vector<std::pair<double, double>> y_auto(n);
    for (std::size_t i = 0; i < n; ++i) {
      y_auto[i] = finalize_span(y_spans[i], f.axes_[i].ylim_, f.axes_[i].log_y_);
    }

    bool any_ylabel = false;
    for (const Axes& a : f.axes_) any_ylabel = any_ylabel || !a.ylabel_.empty();

    double left = 70.0;
    double right = 20.0;
    Computed result;
    for (int iteration = 0;; ++iteration) {
      const double w = std::max(40.0, W - left - right);
      auto xr = x_auto;
      auto yr = y_auto;
      // Equal aspect: widen x (for all rows) if some equal-aspect row needs it, then
      // widen each equal-aspect row's y to the common scale.
      const auto is_equal = [&](std::size_t i) { return f.axes_[i].equal_aspect_ && !f.axes_[i].log_y_; };
      double x_extent = xr.second - xr.first;
      for (std::size_t i = 0; i < n; ++i) {
        if (is_equal(i)) x_extent = std::max(x_extent, (yr[i].second - yr[i].first) * w / h);
      }
      if (x_extent > xr.second - xr.first) {
        const double mid = 0.5 * (xr.first + xr.second);
        xr = {mid - 0.5 * x_extent, mid + 0.5 * x_extent};
      }
      for (std::size_t i = 0; i < n; ++i) {
        if (!is_equal(i)) continue;
        const double target = x_extent * h / w;
        if (yr[i].second - yr[i].first < target) {
          const double mid = 0.5 * (yr[i].first + yr[i].second);
          yr[i] = {mid - 0.5 * target, mid + 0.5 * target};
        }
      }

      const Ticks x_ticks = choose_linear_ticks(xr.first, xr.second, w, true);
      result.panels.assign(n, Panel{});
      double widest_y_label = 0.0;
      for (std::size_t i = 0; i < n; ++i) {
        Panel& p = result.panels[i];
        AxesLayout& l = p.layout;
        l.left = left;
        l.top = tops[i];
        l.width = w;
        l.height = h;
        l.x_min = xr.first;
        l.x_max = xr.second;
        l.log_y = f.axes_[i].log_y_;
        l.y_min = l.log_y ? std::pow(10.0, yr[i].first) : yr[i].first;
        l.y_max = l.log_y ? std::pow(10.0, yr[i].second) : yr[i].second;
        l.x_ticks = x_ticks;
        l.x_tick_labels_shown = (i + 1 == n);
        if (l.log_y) {
          const int max_ticks = std::clamp(static_cast<int>(h / 28.0), 2, 12);
          l.y_ticks = log_ticks(l.y_min, l.y_max, max_ticks, &p.y_minor);
          const double px_per_decade = h / (yr[i].second - yr[i].first);
          if (px_per_decade < 25.0) p.y_minor.clear();
        } else {
          l.y_ticks = choose_linear_ticks(l.y_min, l.y_max, h, false);
        }
        for (const auto& label : l.y_ticks.labels) {
          widest_y_label = std::max(widest_y_label, text_width(label, kTickFont));
        }
      }
      result.y_label_x = left - kTickLength - 6.0 - widest_y_label - 6.0 - 0.24 * kLabelFont;

      const double new_left =
          8.0 + (any_ylabel ? kLabelFont + 8.0 : 0.0) + widest_y_label + 6.0 + kTickLength;
      double overhang = 0.0;
      if (!x_ticks.values.empty()) {
        const double last_px = left + (x_ticks.values.back() - xr.first) / (xr.second - xr.first) * w;
        overhang = last_px + 0.5 * text_width(x_ticks.labels.back(), kTickFont) - (left + w);
      }
      double new_right = std::max(16.0, overhang + 8.0);
      for (const Axes& a : f.axes_) {
        if (a.legend_ == LegendLocation::kOutsideRight) new_right = std::max(new_right, legend_size(a).first + 20.0);
      }
      if ((std::abs(new_left - left) < 0.5 && std::abs(new_right - right) < 0.5) || iteration >= 4) {
        break;
      }
      left = new_left;
      right = new_right;
    }
    return result;
  }

  // ---- rendering ----------------------------------------------------------------

  struct LegendEntry {
    ItemKind kind;
    Style style;
    Color color;
  };

  // Screen points the legend should avoid.
  struct Obstacles {
    std::vector<Eigen::Vector2d> points;
    void add(const Eigen::Vector2d& p) {
      if (p.allFinite()) points.push_back(p);
    }
    // Points of a polyline, with extra samples on long edges.
    void add_polyline(const std::vector<Eigen::Vector2d>& line) {
      for (std::size_t i = 0; i < line.size(); ++i) {
        add(line[i]);
        if (i + 1 < line.size()) {
          const double length = (line[i + 1] - line[i]).norm();
          const int extra = static_cast<int>(std::min(200.0, length / 10.0));
          for (int k = 1; k < extra; ++k) {
            add(line[i] + (line[i + 1] - line[i]) * (static_cast<double>(k) / extra));
          }
        }
      }
    }
  };

  // Splits the mapped points at non-finite ones and decimates each run.
  // The mapped points split at the ones that cannot be drawn (not decimated).
  static std::vector<std::vector<Eigen::Vector2d>> mapped_runs(const Mapper& m,
                                                               const std::vector<double>& xs,
                                                               const std::vector<double>& ys) {
    std::vector<std::vector<Eigen::Vector2d>> runs;
    std::vector<Eigen::Vector2d> current;
    for (std::size_t i = 0; i < xs.size(); ++i) {
      const Eigen::Vector2d p = m(xs[i], ys[i]);
      if (p.allFinite()) {
        current.push_back(p);
      } else if (!current.empty()) {
        runs.push_back(std::move(current));
        current.clear();
      }
    }
    if (!current.empty()) runs.push_back(std::move(current));
    return runs;
  }

  // Drawable pieces of a polyline: split at non-finite points, clipped to the plot
  // area, decimated.
  static std::vector<std::vector<Eigen::Vector2d>> polyline_pieces(const Mapper& m,
                                                                   const std::vector<double>& xs,
                                                                   const std::vector<double>& ys) {
    std::vector<std::vector<Eigen::Vector2d>> pieces;
    for (const auto& run : mapped_runs(m, xs, ys)) {
      for (auto& piece : clip_polyline(run, plot_rect(m))) {
        pieces.push_back(decimate_polyline(piece, kDecimatePx));
      }
    }
    return pieces;
  }

  static void put_polyline(std::string& d, const std::vector<Eigen::Vector2d>& run) {
    d += 'M';
    put_number(d, run[0].x());
    d += ' ';
    put_number(d, run[0].y());
    if (run.size() == 1) {
      d += "h0";  // a dot, visible with round caps
      return;
    }
    d += 'L';
    for (std::size_t i = 1; i < run.size(); ++i) {
      if (i > 1) d += ' ';
      put_number(d, run[i].x());
      d += ' ';
      put_number(d, run[i].y());
    }
  }

  static void put_marker(std::string& d, Marker marker, double x, double y, double size) {
    const double r = 0.5 * size;
    const auto move = [&](double mx, double my) {
      d += 'M';
      put_number(d, mx);
      d += ' ';
      put_number(d, my);
    };
    const auto lineto = [&](double lx, double ly) {
      d += 'L';
      put_number(d, lx);
      d += ' ';
      put_number(d, ly);
    };
    switch (marker) {
      case Marker::kCircle:
        move(x - r, y);
        d += 'a';
        put_number(d, r);
        d += ' ';
        put_number(d, r);
        d += " 0 1 0 ";
        put_number(d, 2 * r);
        d += " 0a";
        put_number(d, r);
        d += ' ';
        put_number(d, r);
        d += " 0 1 0 ";
        put_number(d, -2 * r);
        d += " 0Z";
        break;
      case Marker::kCross:
        move(x - r, y - r);
        lineto(x + r, y + r);
        move(x - r, y + r);
        lineto(x + r, y - r);
        break;
      case Marker::kPlus:
        move(x - r, y);
        lineto(x + r, y);
        move(x, y - r);
        lineto(x, y + r);
        break;
      case Marker::kSquare:
        move(x - r * 0.85, y - r * 0.85);
        lineto(x + r * 0.85, y - r * 0.85);
        lineto(x + r * 0.85, y + r * 0.85);
        lineto(x - r * 0.85, y + r * 0.85);
        d += 'Z';
        break;
      case Marker::kTriangle:
        move(x, y - r * 1.1);
        lineto(x + r, y + r * 0.65);
        lineto(x - r, y + r * 0.65);
        d += 'Z';
        break;
    }
  }

  static bool marker_is_stroked_only(const Style& style) {
    return style.marker == Marker::kCross || style.marker == Marker::kPlus || !style.marker_filled;
  }

  static void put_marker_paint(std::string& out, const Color& color, const Style& style) {
    const std::string colour = paint(color, style.opacity);
    if (marker_is_stroked_only(style)) {
      put_attr(out, "fill", "none");
      put_attr(out, "stroke", colour);
      put_attr(out, "stroke-width", std::max(0.0, style.stroke_width));
    } else {
      put_attr(out, "fill", colour);
      out += " stroke=\"none\"";
    }
  }

  static double band_fill_opacity(const Style& style) {
    return std::clamp(style.fill_opacity.value_or(kBandFillOpacity) * std::clamp(style.opacity, 0.0, 1.0),
                      0.0, 1.0);
  }

  // One stroked element: a <path>, or, for a dashed style with several subpaths, a
  // <g> of one <path> per subpath (ImageMagick draws a dashed line joining the
  // subpaths of one path).
  static void put_stroked(std::string& out, std::string_view cls, const std::vector<std::string>& subpaths,
                          const Color& color, const Style& style, std::string_view extra = {}) {
    if (subpaths.empty()) return;
    const bool split = !style.dash.empty() && subpaths.size() > 1;
    out += split ? "<g" : "<path";
    put_attr(out, "class", cls);
    out += " fill=\"none\"";
    put_stroke(out, color, style);
    out += extra;
    if (split) {
      out += ">\n";
      for (const auto& d : subpaths) out += "<path d=\"" + d + "\"/>\n";
      out += "</g>\n";
      return;
    }
    out += " d=\"";
    for (const auto& d : subpaths) out += d;
    out += "\"/>\n";
  }

  static void put_closed_path(std::string& d, const std::vector<Eigen::Vector2d>& polygon) {
    put_polyline(d, polygon);
    d += 'Z';
  }

  static void render_item(std::string& out, const Item& item, const Mapper& m, Obstacles& obstacles) {
    const Rect area = plot_rect(m);
    switch (item.kind) {
      case ItemKind::kLine: {
        std::vector<std::string> subpaths;
        for (const auto& piece : polyline_pieces(m, item.x, item.y)) {
          put_polyline(subpaths.emplace_back(), piece);
          obstacles.add_polyline(piece);
        }
        put_stroked(out, "line", subpaths, item.color, item.style,
                    " stroke-linejoin=\"round\" stroke-linecap=\"round\"");
        return;
      }
      case ItemKind::kScatter: {
        std::string d;
        std::unordered_set<std::uint64_t> seen;
        for (std::size_t i = 0; i < item.x.size(); ++i) {
          const Eigen::Vector2d p = m(item.x[i], item.y[i]);
          if (!p.allFinite() || !area.contains(p, 0.5)) continue;
          // One marker per pixel cell.
          const auto qx = static_cast<std::uint64_t>(std::llround((p.x() + 1e5) / kScatterCellPx));
          const auto qy = static_cast<std::uint64_t>(std::llround((p.y() + 1e5) / kScatterCellPx));
          if (!seen.insert((qx << 32U) | qy).second) continue;
          put_marker(d, item.style.marker, p.x(), p.y(), item.style.marker_size);
          obstacles.add(p);
        }
        if (d.empty()) return;
        out += "<path class=\"scatter\"";
        put_marker_paint(out, item.color, item.style);
        out += " stroke-linejoin=\"round\" d=\"";
        out += d;
        out += "\"/>\n";
        return;
      }
      case ItemKind::kBand: {
        // Runs where x, lower and upper are all drawable; each run is one closed
        // polygon (the upper edge forward, the lower edge back) clipped to the plot
        // area. On a log axis a lower bound <= 0 is drawn below the plot's bottom.
        const double floor_y = m.log_y ? std::pow(10.0, m.y0 - 1.0) : -kInf;
        std::string d;
        std::vector<double> rx, rlo, rhi;
        const auto flush = [&] {
          if (!rx.empty()) {
            const auto up = mapped_runs(m, rx, rhi);
            const auto down = mapped_runs(m, rx, rlo);
            if (up.size() == 1 && down.size() == 1) {
              std::vector<Eigen::Vector2d> polygon = decimate_polyline(up[0], kDecimatePx);
              const auto lower = decimate_polyline(down[0], kDecimatePx);
              polygon.insert(polygon.end(), lower.rbegin(), lower.rend());
              polygon = clip_polygon(std::move(polygon), area);
              if (!polygon.empty()) {
                put_closed_path(d, polygon);
                obstacles.add_polyline(polygon);
              }
            }
          }
          rx.clear();
          rlo.clear();
          rhi.clear();
        };
        for (std::size_t i = 0; i < item.x.size(); ++i) {
          double lo = item.y[i];
          const double hi = item.y2[i];
          if (m.log_y && lo <= 0.0) lo = floor_y;
          const bool ok = std::isfinite(item.x[i]) && std::isfinite(lo) && std::isfinite(hi) &&
                          std::isfinite(transform_y(hi, m.log_y));
          if (!ok) {
            flush();
            continue;
          }
          rx.push_back(item.x[i]);
          rlo.push_back(lo);
          rhi.push_back(hi);
        }
        flush();
        if (d.empty()) return;
        out += "<path class=\"band\" stroke=\"none\"";
        put_attr(out, "fill", paint(item.color, band_fill_opacity(item.style)));
        out += " d=\"";
        out += d;
        out += "\"/>\n";
        return;
      }
      case ItemKind::kHBand: {
        double y_lo = item.y[0];
        const double y_hi = item.y[1];
        if (m.log_y && y_lo <= 0.0) y_lo = std::pow(10.0, m.y0 - 1.0);
        const double top_px = m.py(y_hi);
        const double bottom_px = m.py(y_lo);
        if (!std::isfinite(top_px) || !std::isfinite(bottom_px)) return;
        const double y0 = std::clamp(top_px, m.top, m.bottom());
        const double y1 = std::clamp(bottom_px, m.top, m.bottom());
        if (y1 > y0) {
          out += "<rect class=\"hband\" stroke=\"none\"";
          put_attr(out, "x", m.left);
          put_attr(out, "y", y0);
          put_attr(out, "width", m.width);
          put_attr(out, "height", y1 - y0);
          put_attr(out, "fill", paint(item.color, band_fill_opacity(item.style)));
          out += "/>\n";
        }
        std::vector<std::string> edges;
        for (const double edge : {top_px, bottom_px}) {
          if (edge < m.top - 0.5 || edge > m.bottom() + 0.5) continue;
          edges.push_back('M' + num(m.left) + ' ' + num(edge) + 'H' + num(m.right()));
          for (double x = m.left; x <= m.right(); x += 10.0) obstacles.add({x, edge});
        }
        if (item.style.stroke_width > 0.0) put_stroked(out, "hband-edge", edges, item.color, item.style);
        return;
      }
      case ItemKind::kHLine:
      case ItemKind::kVLine: {
        const bool horizontal = item.kind == ItemKind::kHLine;
        const double at = horizontal ? m.py(item.y[0]) : m.px(item.x[0]);
        if (!std::isfinite(at)) return;
        if (horizontal ? (at < m.top - 0.5 || at > m.bottom() + 0.5) : (at < m.left - 0.5 || at > m.right() + 0.5)) {
          return;  // outside the plot area
        }
        out += horizontal ? "<path class=\"hline\" fill=\"none\"" : "<path class=\"vline\" fill=\"none\"";
        put_stroke(out, item.color, item.style);
        out += " d=\"M";
        if (horizontal) {
          out += num(m.left) + ' ' + num(at) + 'H' + num(m.right());
          for (double x = m.left; x <= m.right(); x += 10.0) obstacles.add({x, at});
        } else {
          out += num(at) + ' ' + num(m.top) + 'V' + num(m.bottom());
          for (double y = m.top; y <= m.bottom(); y += 10.0) obstacles.add({at, y});
        }
        out += "\"/>\n";
        return;
      }
      case ItemKind::kEllipses:
        render_ellipses(out, item, m, obstacles);
        return;
      case ItemKind::kText:
        return;  // drawn above the data, unclipped: see render_texts
    }
  }

  static void render_ellipses(std::string& out, const Item& item, const Mapper& m, Obstacles& obstacles) {
    const Rect area = plot_rect(m);
    const double fill_opacity = std::clamp(item.style.fill_opacity.value_or(0.0), 0.0, 1.0);
    std::string paint_attrs;
    put_attr(paint_attrs, "fill", fill_opacity > 0.0 ? paint(item.color, fill_opacity) : std::string("none"));
    put_stroke(paint_attrs, item.color, item.style);
    constexpr int kPolygonPoints = 96;
    for (std::size_t i = 0; i < item.x.size(); ++i) {
      const Eigen::Matrix2d& cov = item.covariances[i];
      std::vector<Eigen::Vector2d> polygon;  // used when the ellipse is not drawn whole
      if (!m.log_y) {
        // The data ellipse {c + A u : |u| = 1}, A A^T = n^2 cov, maps to the screen
        // through S = diag(sx, -sy): its screen shape matrix is S cov S.
        const Eigen::Vector2d center = m(item.x[i], item.y[i]);
        if (!center.allFinite()) continue;
        const Eigen::Matrix2d scale = Eigen::Vector2d(m.sx(), -m.sy()).asDiagonal();
        const auto geometry = covariance_ellipse(scale * cov * scale, item.n_sigma);
        if (!geometry) continue;
        const double rx = std::max(geometry->semi_major, kMinEllipsePx);
        const double ry = std::max(geometry->semi_minor, kMinEllipsePx);
        const double c = std::cos(geometry->angle);
        const double s = std::sin(geometry->angle);
        const double half_w = std::hypot(rx * c, ry * s);
        const double half_h = std::hypot(rx * s, ry * c);
        const Rect box{center.x() - half_w, center.y() - half_h, center.x() + half_w, center.y() + half_h};
        if (box.x1 < area.x0 || box.x0 > area.x1 || box.y1 < area.y0 || box.y0 > area.y1) continue;
        if (area.contains({box.x0, box.y0}, 0.5) && area.contains({box.x1, box.y1}, 0.5)) {
          // Whole: two half-ellipse arcs between the ends of the major axis. (A path
          // rather than <ellipse transform=...>: ImageMagick misplaces transformed
          // elements that follow a <text>.)
          const Eigen::Vector2d end = rx * Eigen::Vector2d(c, s);
          const std::string arc = fmt::format("A{} {} {} 1 0 ", num(rx), num(ry),
                                              num(geometry->angle * 180.0 / std::numbers::pi));
          const Eigen::Vector2d p0 = center + end;
          const Eigen::Vector2d p1 = center - end;
          out += "<path class=\"ellipse\"";
          out += paint_attrs;
          out += " d=\"M" + num(p0.x()) + ' ' + num(p0.y()) + arc + num(p1.x()) + ' ' + num(p1.y()) + arc +
                 num(p0.x()) + ' ' + num(p0.y()) + "Z\"/>\n";
          obstacles.add(center);
          obstacles.add(p0);
          obstacles.add(p1);
          continue;
        }
        for (int k = 0; k < kPolygonPoints; ++k) {
          const double t = 2.0 * std::numbers::pi * k / kPolygonPoints;
          const double u = rx * std::cos(t);
          const double v = ry * std::sin(t);
          polygon.emplace_back(center.x() + c * u - s * v, center.y() + s * u + c * v);
        }
      } else {
        // On a log axis the contour is no ellipse on screen: a polygon, with points at
        // y <= 0 put below the plot.
        const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> solver(cov);
        const Eigen::Matrix2d A = solver.eigenvectors() *
                                  solver.eigenvalues().cwiseMax(0.0).cwiseSqrt().asDiagonal() *
                                  item.n_sigma;
        bool ok = true;
        for (int k = 0; k < kPolygonPoints && ok; ++k) {
          const double t = 2.0 * std::numbers::pi * k / kPolygonPoints;
          const Eigen::Vector2d p = Eigen::Vector2d(item.x[i], item.y[i]) + A * Eigen::Vector2d(std::cos(t), std::sin(t));
          Eigen::Vector2d q = m(p.x(), p.y() > 0.0 ? p.y() : std::pow(10.0, m.y0 - 1.0));
          ok = q.allFinite();
          polygon.push_back(q);
        }
        if (!ok) continue;
      }
      polygon = clip_polygon(std::move(polygon), area);
      if (polygon.empty()) continue;
      std::string d;
      put_closed_path(d, polygon);
      obstacles.add_polyline(polygon);
      out += "<path class=\"ellipse\"";
      out += paint_attrs;
      out += " d=\"" + d + "\"/>\n";
    }
  }

  static void render_texts(std::string& out, const Axes& a, const Mapper& m) {
    for (const Item& item : a.items_) {
      if (item.kind != ItemKind::kText) continue;
      const Eigen::Vector2d p = m(item.x[0], item.y[0]);
      if (!p.allFinite()) continue;
      const TextStyle& s = item.text_style;
      put_text(out, "annotation", p.x() + s.dx, p.y() + s.dy, item.text, s.font_size, s.color,
               s.anchor, s.bold);
    }
  }

  static std::vector<LegendEntry> legend_entries(const Axes& a) {
    std::vector<LegendEntry> entries;
    for (const Item& item : a.items_) {
      if (item.style.label.empty() || item.kind == ItemKind::kText) continue;
      const bool duplicate = std::any_of(entries.begin(), entries.end(), [&](const LegendEntry& e) {
        return e.kind == item.kind && e.color == item.color && e.style.label == item.style.label;
      });
      if (!duplicate) entries.push_back({item.kind, item.style, item.color});
    }
    return entries;
  }

  static void render_legend(std::string& out, const Axes& a, const Mapper& m,
                            const Obstacles& obstacles) {
    if (a.legend_ == LegendLocation::kNone) return;
    const auto entries = legend_entries(a);
    if (entries.empty()) return;
    const double pad = kLegendPad;
    const double swatch = kLegendSwatch;
    const double row = kLegendRow;
    const auto [box_w, box_h] = legend_size(a);
    const double inset = 8.0;
    const double xl = m.left + inset;
    const double xr = m.right() - inset - box_w;
    const double xc = m.left + 0.5 * (m.width - box_w);
    const double yt = m.top + inset;
    const double yb = m.bottom() - inset - box_h;
    struct Candidate {
      LegendLocation location;
      double x, y;
    };
    const std::array<Candidate, 6> candidates{{{LegendLocation::kUpperRight, xr, yt},
                                               {LegendLocation::kUpperLeft, xl, yt},
                                               {LegendLocation::kLowerLeft, xl, yb},
                                               {LegendLocation::kLowerRight, xr, yb},
                                               {LegendLocation::kBest, xc, yt},
                                               {LegendLocation::kBest, xc, yb}}};
    Candidate chosen = candidates[0];
    if (a.legend_ == LegendLocation::kOutsideRight) {
      chosen = {LegendLocation::kOutsideRight, m.right() + 12.0, m.top};
    } else if (a.legend_ == LegendLocation::kBest) {
      std::size_t best_score = std::numeric_limits<std::size_t>::max();
      for (const auto& c : candidates) {
        std::size_t score = 0;
        for (const auto& p : obstacles.points) {
          if (p.x() >= c.x - 3 && p.x() <= c.x + box_w + 3 && p.y() >= c.y - 3 && p.y() <= c.y + box_h + 3) {
            ++score;
          }
        }
        if (score < best_score) {
          best_score = score;
          chosen = c;
        }
      }
    } else {
      for (const auto& c : candidates) {
        if (c.location == a.legend_) {
          chosen = c;
          break;
        }
      }
    }

    out += "<g class=\"legend\">\n<rect class=\"legend-box\"";
    put_attr(out, "x", chosen.x);
    put_attr(out, "y", chosen.y);
    put_attr(out, "width", box_w);
    put_attr(out, "height", box_h);
    out += " rx=\"3\" fill=\"rgba(255,255,255,0.88)\" stroke=\"#bbbbbb\" stroke-width=\"1\"/>\n";
    for (std::size_t i = 0; i < entries.size(); ++i) {
      const LegendEntry& e = entries[i];
      const double cy = chosen.y + 5.0 + row * (static_cast<double>(i) + 0.5);
      const double sx0 = chosen.x + pad;
      Style swatch_style = e.style;
      swatch_style.stroke_width = std::min(swatch_style.stroke_width, 4.0);
      switch (e.kind) {
        case ItemKind::kLine:
        case ItemKind::kHLine:
        case ItemKind::kVLine:
          out += "<path class=\"legend-swatch\" fill=\"none\"";
          put_stroke(out, e.color, swatch_style);
          out += " d=\"M" + num(sx0) + ' ' + num(cy) + 'h' + num(swatch) + "\"/>\n";
          break;
        case ItemKind::kScatter: {
          std::string d;
          put_marker(d, e.style.marker, sx0 + 0.5 * swatch, cy, std::min(e.style.marker_size, 12.0));
          out += "<path class=\"legend-swatch\"";
          put_marker_paint(out, e.color, e.style);
          out += " d=\"" + d + "\"/>\n";
          break;
        }
        case ItemKind::kBand:
        case ItemKind::kHBand:
          out += "<rect class=\"legend-swatch\"";
          put_attr(out, "x", sx0);
          put_attr(out, "y", cy - 5.0);
          put_attr(out, "width", swatch);
          put_attr(out, "height", 10.0);
          put_attr(out, "fill", paint(e.color, band_fill_opacity(e.style)));
          if (e.kind == ItemKind::kHBand && e.style.stroke_width > 0.0) {
            put_stroke(out, e.color, swatch_style);
          } else {
            out += " stroke=\"none\"";
          }
          out += "/>\n";
          break;
        case ItemKind::kEllipses: {
          out += "<ellipse class=\"legend-swatch\"";
          put_attr(out, "cx", sx0 + 0.5 * swatch);
          put_attr(out, "cy", cy);
          out += " rx=\"11\" ry=\"5\"";
          const double fo = std::clamp(e.style.fill_opacity.value_or(0.0), 0.0, 1.0);
          put_attr(out, "fill", fo > 0.0 ? paint(e.color, fo) : std::string("none"));
          put_stroke(out, e.color, swatch_style);
          out += "/>\n";
          break;
        }
        case ItemKind::kText:
          break;
      }
      put_text(out, "legend-label", sx0 + swatch + 6.0, cy + 0.36 * kLegendFont, e.style.label,
               kLegendFont, kTextColor, Anchor::kStart);
    }
    out += "</g>\n";
  }

  static void render_axes(std::string& out, const Axes& a, const Panel& panel, std::size_t index,
                          double y_label_x) {
    const AxesLayout& l = panel.layout;
    const Mapper m = mapper_of(l);
    out += fmt::format("<g class=\"axes\" id=\"axes-{}\">\n", index);

    // Grid.
    if (a.grid_) {
      std::string d;
      for (const double v : l.x_ticks.values) {
        const double x = m.px(v);
        if (x < l.left - 0.5 || x > m.right() + 0.5) continue;
        d += 'M' + num(x) + ' ' + num(l.top) + 'V' + num(m.bottom());
      }
      for (const double v : l.y_ticks.values) {
        const double y = m.py(v);
        if (!std::isfinite(y) || y < l.top - 0.5 || y > m.bottom() + 0.5) continue;
        d += 'M' + num(l.left) + ' ' + num(y) + 'H' + num(m.right());
      }
      std::string minor;
      for (const double v : panel.y_minor) {
        const double y = m.py(v);
        if (!std::isfinite(y) || y < l.top || y > m.bottom()) continue;
        minor += 'M' + num(l.left) + ' ' + num(y) + 'H' + num(m.right());
      }
      if (!minor.empty()) {
        out += "<path class=\"grid-minor\" fill=\"none\" stroke=\"" + kMinorGridColor.hex() +
               "\" stroke-width=\"1\" d=\"" + minor + "\"/>\n";
      }
      if (!d.empty()) {
        out += "<path class=\"grid\" fill=\"none\" stroke=\"" + kGridColor.hex() +
               "\" stroke-width=\"1\" d=\"" + d + "\"/>\n";
      }
    }

    // Data, clipped to the plot area.
    Obstacles obstacles;
    out += "<g class=\"data\">\n";
    for (const Item& item : a.items_) render_item(out, item, m, obstacles);
    out += "</g>\n";
    render_texts(out, a, m);

    // Frame, ticks, tick labels.
    out += "<rect class=\"frame\" fill=\"none\" stroke=\"" + kFrameColor.hex() + "\" stroke-width=\"1\"";
    put_attr(out, "x", l.left);
    put_attr(out, "y", l.top);
    put_attr(out, "width", l.width);
    put_attr(out, "height", l.height);
    out += "/>\n";
    std::string ticks;
    for (const double v : l.x_ticks.values) {
      const double x = m.px(v);
      if (x < l.left - 0.5 || x > m.right() + 0.5) continue;
      ticks += 'M' + num(x) + ' ' + num(m.bottom()) + 'v' + num(kTickLength);
    }
    for (const double v : l.y_ticks.values) {
      const double y = m.py(v);
      if (!std::isfinite(y) || y < l.top - 0.5 || y > m.bottom() + 0.5) continue;
      ticks += 'M' + num(l.left) + ' ' + num(y) + 'h' + num(-kTickLength);
    }
    for (const double v : panel.y_minor) {
      const double y = m.py(v);
      if (!std::isfinite(y) || y < l.top || y > m.bottom()) continue;
      ticks += 'M' + num(l.left) + ' ' + num(y) + 'h' + num(-0.6 * kTickLength);
    }
    out += "<path class=\"ticks\" fill=\"none\" stroke=\"" + kFrameColor.hex() +
           "\" stroke-width=\"1\" d=\"" + ticks + "\"/>\n";
    if (l.x_tick_labels_shown) {
      for (std::size_t i = 0; i < l.x_ticks.values.size(); ++i) {
        const double x = m.px(l.x_ticks.values[i]);
        if (x < l.left - 0.5 || x > m.right() + 0.5) continue;
        put_text(out, "tick-label", x, m.bottom() + kTickLength + 3.0 + 0.78 * kTickFont,
                 l.x_ticks.labels[i], kTickFont, kTextColor, Anchor::kMiddle);
      }
    }
    for (std::size_t i = 0; i < l.y_ticks.values.size(); ++i) {
      const double y = m.py(l.y_ticks.values[i]);
      if (!std::isfinite(y) || y < l.top - 0.5 || y > m.bottom() + 0.5) continue;
      put_text(out, "tick-label", l.left - kTickLength - 4.0, y + 0.36 * kTickFont, l.y_ticks.labels[i],
               kTickFont, kTextColor, Anchor::kEnd);
    }

    // Labels and title.
    if (l.x_tick_labels_shown && !a.xlabel_.empty()) {
      put_text(out, "x-label", l.left + 0.5 * l.width,
               m.bottom() + kTickLength + 3.0 + kTickFont + 8.0 + 0.78 * kLabelFont, a.xlabel_,
               kLabelFont, kTextColor, Anchor::kMiddle);
    }
    if (!a.ylabel_.empty()) {
      const double cy = l.top + 0.5 * l.height;
      put_text(out, "y-label", 0.0, 0.0, a.ylabel_, kLabelFont, kTextColor, Anchor::kMiddle, false,
               fmt::format("translate({} {}) rotate(-90)", num(y_label_x), num(cy)));
    }
    if (!a.title_.empty()) {
      put_text(out, "axes-title", l.left + 0.5 * l.width, l.top - 8.0, a.title_, kPanelTitleFont,
               kTextColor, Anchor::kMiddle);
    }
    render_legend(out, a, m, obstacles);
    out += "</g>\n";
  }

  static std::string render(const Figure& f) {
    const Computed c = compute(f);
    std::string out;
    out.reserve(16384);
    out += "<?xml version=\"1.0\" encoding=\"UTF-8\" standalone=\"no\"?>\n";
    out += fmt::format(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" version=\"1.1\" width=\"{0}\" height=\"{1}\" "
        "viewBox=\"0 0 {0} {1}\">\n",
        f.width_, f.height_);
    out += fmt::format("<rect class=\"background\" x=\"0\" y=\"0\" width=\"{}\" height=\"{}\" fill=\"#ffffff\" stroke=\"none\"/>\n",
                       f.width_, f.height_);
    if (!f.title_.empty()) {
      const AxesLayout& l = c.panels.front().layout;
      put_text(out, "title", l.left + 0.5 * l.width, 8.0 + kTitleFont, f.title_, kTitleFont, kTextColor,
               Anchor::kMiddle, true);
    }
    for (std::size_t i = 0; i < f.axes_.size(); ++i) {
      render_axes(out, f.axes_[i], c.panels[i], i, c.y_label_x);
    }
    out += "</svg>\n";
    return out;
  }
};

Figure::Figure(int width, int height, std::size_t rows) : width_(width), height_(height) {
  if (rows < 1) throw std::invalid_argument("Figure: need at least one row");
  if (width < 100 || height < 100) {
    throw std::invalid_argument(fmt::format("Figure: {} x {} px is too small (100 x 100 at least)", width, height));
  }
  axes_.resize(rows);
}

Figure& Figure::set_size(int width, int height) {
  if (width < 100 || height < 100) {
    throw std::invalid_argument(fmt::format("Figure: {} x {} px is too small (100 x 100 at least)", width, height));
  }
  width_ = width;
  height_ = height;
  return *this;
}

Axes& Figure::axes(std::size_t row) {
  if (row >= axes_.size()) throw std::out_of_range(fmt::format("Figure::axes: no row {}", row));
  return axes_[row];
}

const Axes& Figure::axes(std::size_t row) const {
  if (row >= axes_.size()) throw std::out_of_range(fmt::format("Figure::axes: no row {}", row));
  return axes_[row];
}

Figure& Figure::set_title(std::string title) {
  title_ = std::move(title);
  return *this;
}

Figure& Figure::set_xlabel(std::string label) {
  axes_.back().set_xlabel(std::move(label));
  return *this;
}

std::vector<AxesLayout> Figure::layout() const {
  std::vector<AxesLayout> layouts;
  for (auto& panel : detail::Access::compute(*this).panels) layouts.push_back(std::move(panel.layout));
  return layouts;
}

std::string Figure::to_string() const { return detail::Access::render(*this); }

void Figure::save(const std::string& path) const {
  const std::string svg = to_string();
  std::ofstream file(path, std::ios::binary | std::ios::trunc);
  if (!file) throw std::runtime_error(fmt::format("plot: cannot open '{}' for writing", path));
  file.write(svg.data(), static_cast<std::streamsize>(svg.size()));
  file.close();
  if (!file) throw std::runtime_error(fmt::format("plot: failed writing '{}'", path));
}

void Figure::save_png(const std::string& path, double scale) const {
  if (!(scale > 0.0) || !std::isfinite(scale)) {
    throw std::invalid_argument(fmt::format("Figure::save_png: scale must be > 0, got {}", scale));
  }
  const std::string convert = find_convert();
  if (convert.empty()) {
    throw std::runtime_error(fmt::format(
        "plot: cannot write '{}': ImageMagick's 'convert' was not found (neither /usr/bin/convert nor "
        "on PATH); install imagemagick or save() an SVG instead",
        path));
  }
  static std::atomic<unsigned> counter{0};
  const std::filesystem::path svg_path =
      std::filesystem::temp_directory_path() /
      fmt::format("ekfslam-plot-{}-{}.svg", ::getpid(), counter.fetch_add(1));
  save(svg_path.string());
  const std::string command =
      fmt::format("{} -density {} -background white svg:{} -flatten -depth 8 png:{} 2>&1", shell_quote(convert),
                  num(96.0 * scale), shell_quote(svg_path.string()), shell_quote(path));
  std::string output;
  int status = -1;
  if (FILE* pipe = ::popen(command.c_str(), "r")) {
    std::array<char, 512> buffer{};
    while (std::fgets(buffer.data(), static_cast<int>(buffer.size()), pipe)) output += buffer.data();
    status = ::pclose(pipe);
  }
  std::error_code ignored;
  std::filesystem::remove(svg_path, ignored);
  if (status != 0 || !std::filesystem::exists(path) || std::filesystem::file_size(path, ignored) == 0) {
    while (!output.empty() && (output.back() == '\n' || output.back() == '\r')) output.pop_back();
    throw std::runtime_error(fmt::format("plot: '{}' failed to write '{}' (status {}){}{}", convert, path,
                                         status, output.empty() ? "" : ": ", output));
  }
}

// ---------------------------------------------------------------------------------
// Convenience figures

Figure make_map_figure(const MapPlotData& data) {
  if (!data.landmark_covariances.empty() && data.landmark_covariances.size() != data.landmark_means.size()) {
    throw std::invalid_argument(fmt::format("make_map_figure: {} landmark covariances for {} means",
                                            data.landmark_covariances.size(), data.landmark_means.size()));
  }
  constexpr int kWidth = 1000;
  constexpr int kTrialHeight = 700;
  Figure figure(kWidth, kTrialHeight);
  figure.set_title(data.title);
  Axes& ax = figure.axes();
  ax.set_equal_aspect().set_xlabel(data.x_label).set_ylabel(data.y_label);
  ax.set_legend(LegendLocation::kOutsideRight);
  if (!data.true_path.empty()) {
    ax.line(data.true_path, Style{.color = Color{0x33, 0x33, 0x33}, .stroke_width = 1.4, .dash = "6,4",
                                  .label = data.true_path_label});
  }
  if (!data.estimated_path.empty()) {
    ax.line(data.estimated_path, Style{.color = tab10(0), .stroke_width = 1.8, .label = data.estimated_path_label});
  }
  if (!data.landmark_covariances.empty()) {
    ax.ellipses(data.landmark_means, data.landmark_covariances, data.n_sigma,
                Style{.color = tab10(3), .stroke_width = 1.0, .opacity = 0.75,
                      .label = fmt::format("{:g}\u03c3 ellipses", data.n_sigma), .fill_opacity = 0.06});
  }
  if (!data.true_landmarks.empty()) {
    ax.scatter(data.true_landmarks, Style{.color = Color{0, 0, 0}, .stroke_width = 1.2,
                                          .label = "true landmarks", .marker = Marker::kCircle,
                                          .marker_size = 9.0, .marker_filled = false});
  }
  if (!data.landmark_means.empty()) {
    ax.scatter(data.landmark_means, Style{.color = tab10(3), .stroke_width = 1.8, .label = "estimated landmarks",
                                          .marker = Marker::kCross, .marker_size = 7.0});
  }
  // Height so that the data's aspect fills the plot area (no blank bands).
  const AxesLayout trial = figure.layout().front();
  const auto [xr, yr] = detail::Access::auto_ranges(ax);
  const double wanted = trial.width * (yr.second - yr.first) / (xr.second - xr.first);
  const double chrome = kTrialHeight - trial.height;
  figure.set_size(kWidth, static_cast<int>(std::lround(std::clamp(wanted + chrome, 450.0, 1100.0))));
  return figure;
}

void save_map_plot(const MapPlotData& data, const std::string& path) { save_as(make_map_figure(data), path); }

namespace {

void fill_time_series_axes(Axes& ax, const TimeSeriesPlotData& data) {
  for (const auto& [label, values] : data.series) {
    if (values.size() != data.t.size()) {
      throw std::invalid_argument(fmt::format("time series '{}': {} values for {} times", label, values.size(),
                                              data.t.size()));
    }
  }
  ax.set_ylabel(data.y_label).set_log_y(data.log_y).set_legend(LegendLocation::kOutsideRight);
  const bool lower = std::isfinite(data.band_lower);
  const bool upper = std::isfinite(data.band_upper);
  const Style band_style{.color = Color{0x2c, 0xa0, 0x2c}, .stroke_width = 1.0, .dash = "5,3", .opacity = 0.9,
                         .label = data.band_label.empty()
                                      ? (lower && upper ? fmt::format("band [{:.3g}, {:.3g}]", data.band_lower,
                                                                      data.band_upper)
                                                        : std::string("bound"))
                                      : data.band_label,
                         .fill_opacity = 0.15};
  if (lower && upper) {
    ax.hband(data.band_lower, data.band_upper, band_style);
  } else if (lower || upper) {
    ax.hline(lower ? data.band_lower : data.band_upper, band_style);
  }
  for (const auto& [label, values] : data.series) {
    ax.line(data.t, values, Style{.stroke_width = 1.3, .label = label});
  }
}

}  // namespace

Figure make_time_series_figure(const TimeSeriesPlotData& data) {
  Figure figure(1000, 450);
  figure.set_title(data.title);
  fill_time_series_axes(figure.axes(), data);
  figure.set_xlabel(data.x_label);
  return figure;
}

void save_time_series_plot(const TimeSeriesPlotData& data, const std::string& path) {
  save_as(make_time_series_figure(data), path);
}

Figure make_stacked_time_series_figure(const std::vector<TimeSeriesPlotData>& panels, const std::string& title) {
  if (panels.empty()) throw std::invalid_argument("make_stacked_time_series_figure: no panels");
  const std::size_t n = panels.size();
  const int height = static_cast<int>(std::clamp(80.0 + 210.0 * static_cast<double>(n), 300.0, 2400.0));
  Figure figure(1000, height, n);
  figure.set_title(title);
  for (std::size_t i = 0; i < n; ++i) {
    Axes& ax = figure.axes(i);
    ax.set_title(panels[i].title);
    fill_time_series_axes(ax, panels[i]);
  }
  figure.set_xlabel(panels.back().x_label);
  return figure;
}

void save_stacked_time_series_plot(const std::vector<TimeSeriesPlotData>& panels, const std::string& title,
                                   const std::string& path) {
  save_as(make_stacked_time_series_figure(panels, title), path);
}

}  // namespace ekfslam::plot
