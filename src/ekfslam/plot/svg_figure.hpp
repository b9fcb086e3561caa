#pragma once
// Dependency-free plotting: figures written as SVG a person can open in a browser
// (and, optionally, turned into PNG through ImageMagick's `convert`).
//
// A Figure holds one axes, or a vertical stack of N axes that share the x range and
// the x label (tick labels only under the bottom axes). Series are kept in data units
// and mapped to pixels when the figure is written, so ranges, ticks and the legend are
// decided only then:
//   * automatic ranges: the data (and ellipse extents, reference lines, bands) plus a
//     4 % margin on each side; set_xlim / set_ylim override it;
//   * ticks on 1-2-5 steps (decades on a log axis), as many as fit without the
//     labels overlapping; labels in plain decimals, or 2.5e6 style for very large or
//     very small numbers;
//   * equal_aspect (maps): one data unit is the same number of pixels on both axes;
//     the range that is too short is widened, the plot box keeps its size;
//   * polylines are decimated in screen space (a point closer than 0.5 px to the last
//     kept one is dropped; the ends of every segment are kept), so a 100k-point path
//     makes a file of tens of kB (its length in px decides, not its point count);
//     NaN / inf (and y <= 0 on a log axis) break a polyline into separate segments;
//   * everything is clipped to the plot area geometrically (polylines, band and
//     ellipse polygons are cut at the frame, markers outside it are dropped), so
//     set_xlim / set_ylim zooms work in every renderer;
//   * ellipse(): the n-sigma contour of a 2x2 covariance. The covariance is
//     symmetrised; a non-finite one, or one with an eigenvalue below
//     -1e-9 * |largest eigenvalue| (not PSD), or an all-zero one, is SKIPPED (nothing
//     is drawn, ellipse() returns false). Slightly negative eigenvalues within that
//     tolerance are clamped to 0; a rank-1 covariance is drawn as a flat ellipse
//     whose minor semi-axis is clamped to 0.5 px so it shows as a thin line. With
//     different x and y scales the contour is mapped exactly (the screen ellipse is
//     the eigen-decomposition of S cov S, S = diag(px per x unit, -px per y unit)).
//
// Output: one element per series with a class attribute naming it (class="line",
// "scatter", "band", "hband", "ellipse", "hline", "vline", "annotation", "legend",
// "tick-label", ...) so tools and tests can find it. A whole ellipse is a
// <path class="ellipse" d="M x0 y0 A rx ry angle 1 0 x1 y1 A ... Z"> (two arcs between
// the ends of the major axis; angle in degrees, clockwise on screen); one cut by the
// frame is a polygon path. The SVG is written for browsers and for ImageMagick's own
// renderer alike: translucency as rgba() colours (ImageMagick ignores fill-opacity),
// explicit stroke="none" (it strokes text and rects by default), no clipPath and no
// transform attributes on shapes (it mishandles both), a dashed series with several
// segments as a <g class="line"> of one <path> per segment.

#include <Eigen/Core>

#include <cstddef>
#include <cstdint>
#include <limits>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace ekfslam::plot {

// ---------------------------------------------------------------------------------
// Colours and styles

struct Color {
  std::uint8_t r = 0;
  std::uint8_t g = 0;
  std::uint8_t b = 0;

  /// Parses "#rrggbb" or "rrggbb"; throws std::invalid_argument otherwise.
  static Color from_hex(std::string_view hex);
  /// "#rrggbb".
  std::string hex() const;

  friend bool operator==(const Color&, const Color&) = default;
};

/// The matplotlib "tab10" palette (blue, orange, green, red, purple, brown, pink,
/// grey, olive, cyan); the index is taken modulo 10. This is the default colour cycle.
Color tab10(std::size_t index);

enum class Marker { kCircle, kCross, kPlus, kSquare, kTriangle };

struct Style {
  /// Unset: lines, scatters, bands and ellipses take the next colour of the axes'
  /// cycle (tab10); reference lines and horizontal bands default to dark grey.
  std::optional<Color> color{};
  double stroke_width = 1.5;  ///< px
  std::string dash{};         ///< SVG stroke-dasharray in px, e.g. "6,3"; empty = solid
  double opacity = 1.0;       ///< stroke and marker opacity, [0, 1]
  std::string label{};        ///< legend entry; empty = not in the legend
  Marker marker = Marker::kCircle;  ///< scatter only
  double marker_size = 7.0;         ///< scatter only: full width of a marker in px
  bool marker_filled = true;        ///< circle / square / triangle: filled or hollow
  /// Fill opacity of bands (default 0.25) and ellipses (default: not filled).
  std::optional<double> fill_opacity{};
};

enum class Anchor { kStart, kMiddle, kEnd };

struct TextStyle {
  double font_size = 12.0;  ///< px
  Color color{0, 0, 0};
  Anchor anchor = Anchor::kStart;
  double dx = 0.0;  ///< offset from the anchor point in px (right)
  double dy = 0.0;  ///< offset from the anchor point in px (down)
  bool bold = false;
};

enum class LegendLocation {
  kBest,  ///< the corner (or top / bottom centre) covering the fewest data points
  kUpperRight,
  kUpperLeft,
  kLowerLeft,
  kLowerRight,
  kOutsideRight,  ///< right of the plot area, top-aligned; the plot area narrows to make room
  kNone,          ///< no legend
};

// ---------------------------------------------------------------------------------
// Building blocks, public so they can be tested and reused.

struct Ticks {
  std::vector<double> values;
  std::vector<std::string> labels;
  double step = 0.0;  ///< 1, 2 or 5 times a power of ten (0 for log-axis ticks)
};

/// Ticks at multiples of a 1-2-5 step inside [lo, hi]: the smallest such step that
/// gives at most `max_ticks` ticks (but at least 2 ticks when any smaller step can).
/// Requires lo < hi (finite) and max_ticks >= 1, else std::invalid_argument.
Ticks nice_ticks(double lo, double hi, int max_ticks);

/// Labels for ticks at multiples of `step`: as many decimals as the step needs
/// ("0.25" is never asked for; "0.2", "0.4" for step 0.2; "-5", "0", "5" for step 5),
/// or "2.5e6" style for the whole axis when |values| reach 1e6 or step < 1e-4.
/// Never "-0".
std::vector<std::string> format_ticks(const std::vector<double>& values, double step);

/// Log-axis ticks for data values in [lo, hi] (0 < lo < hi): decades (every k-th
/// decade when there are more than max_ticks of them), or 1-2-5 (then 1..9) multiples
/// when the range holds fewer than two decades. `minor` gets 2..9 x 10^k inside the
/// range when the major ticks are consecutive decades.
Ticks log_ticks(double lo, double hi, int max_ticks, std::vector<double>* minor = nullptr);

/// A label for a value on a log axis: "0.01", "1", "20", "1000", "1e5", "2e-6".
std::string format_log_tick(double value);

/// Drops every point closer than `min_distance` to the last kept one; the first and
/// the last point are always kept. Points are in screen units.
std::vector<Eigen::Vector2d> decimate_polyline(std::span<const Eigen::Vector2d> points,
                                               double min_distance);

/// The n-sigma contour of a 2x2 covariance in the same frame as the covariance:
/// semi-axes and the angle of the major axis from +x, counter-clockwise when y is up
/// (in (-pi/2, pi/2]). std::nullopt for covariances ellipse() skips (see above).
struct EllipseGeometry {
  double semi_major = 0.0;
  double semi_minor = 0.0;
  double angle = 0.0;  ///< radians
};
std::optional<EllipseGeometry> covariance_ellipse(const Eigen::Matrix2d& covariance,
                                                  double n_sigma);

/// Escapes &, <, >, " and ' for XML text and attributes, drops the control
/// characters XML 1.0 forbids (all below 0x20 except tab, newline, carriage return)
/// and replaces bytes that are not valid UTF-8 with U+FFFD, so any label keeps the
/// file well-formed.
std::string xml_escape(std::string_view text);

// ---------------------------------------------------------------------------------
// Axes and figures

namespace detail {
enum class ItemKind { kLine, kScatter, kBand, kHBand, kEllipses, kHLine, kVLine, kText };
struct Item {
  ItemKind kind = ItemKind::kLine;
  std::vector<double> x, y, y2;  // kBand: y = lower, y2 = upper; kHBand: y = {y0, y1}
  std::vector<Eigen::Matrix2d> covariances;  // kEllipses: centres in x, y
  double n_sigma = 3.0;
  Style style;
  Color color;
  TextStyle text_style;
  std::string text;
};
struct Access;  // the renderer in svg_figure.cpp
}  // namespace detail

class Axes {
 public:
  /// A polyline. xs and ys must have the same size (std::invalid_argument).
  Axes& line(std::span<const double> xs, std::span<const double> ys, Style style = {});
  Axes& line(std::span<const Eigen::Vector2d> points, Style style = {});

  /// Markers at the points (one per 1 px cell: markers on top of a drawn one are dropped).
  Axes& scatter(std::span<const double> xs, std::span<const double> ys, Style style = {});
  Axes& scatter(std::span<const Eigen::Vector2d> points, Style style = {});

  /// The n_sigma contour of `covariance` around `center`. Returns false (and draws
  /// nothing) for covariances that are skipped, see the top of this file.
  /// n_sigma must be > 0 and finite (std::invalid_argument).
  bool ellipse(const Eigen::Vector2d& center, const Eigen::Matrix2d& covariance,
               double n_sigma, Style style = {});
  /// Many ellipses with one style, colour and legend entry; returns how many are drawn.
  /// Sizes must match (std::invalid_argument).
  std::size_t ellipses(std::span<const Eigen::Vector2d> centers,
                       std::span<const Eigen::Matrix2d> covariances, double n_sigma,
                       Style style = {});

  /// Filled area between lower(x) and upper(x); non-finite values break it.
  Axes& band(std::span<const double> xs, std::span<const double> lower,
             std::span<const double> upper, Style style = {});
  /// Filled horizontal strip y0 <= y <= y1 across the whole x range, with its two
  /// edges drawn as lines of style.stroke_width (0: no edges).
  Axes& hband(double y0, double y1, Style style = {});

  /// Reference lines across the whole axes.
  Axes& hline(double y, Style style = {});
  Axes& vline(double x, Style style = {});

  /// Text at a point in data coordinates.
  Axes& text(double x, double y, std::string text, TextStyle style = {});

  Axes& set_title(std::string title);
  Axes& set_xlabel(std::string label);
  Axes& set_ylabel(std::string label);
  Axes& set_equal_aspect(bool on = true);  ///< ignored on a log axis
  Axes& set_log_y(bool on = true);         ///< data y <= 0 are left out
  Axes& set_xlim(double lo, double hi);    ///< lo < hi, finite (std::invalid_argument)
  Axes& set_ylim(double lo, double hi);    ///< and lo > 0 on a log axis when drawn
  Axes& set_grid(bool on);
  Axes& set_legend(LegendLocation location);

  std::size_t item_count() const { return items_.size(); }

 private:
  friend struct detail::Access;
  Color next_color(const Style& style);

  std::vector<detail::Item> items_;
  std::size_t color_index_ = 0;
  std::string title_, xlabel_, ylabel_;
  bool equal_aspect_ = false;
  bool log_y_ = false;
  bool grid_ = true;
  LegendLocation legend_ = LegendLocation::kBest;
  std::optional<std::pair<double, double>> xlim_, ylim_;
};

/// Where an axes ended up on the page, and its visible ranges: what a test or a
/// caller needs to map data to pixels.
struct AxesLayout {
  double left = 0.0, top = 0.0, width = 0.0, height = 0.0;  ///< plot area, px
  double x_min = 0.0, x_max = 1.0, y_min = 0.0, y_max = 1.0;  ///< data units
  bool log_y = false;
  Ticks x_ticks, y_ticks;
  bool x_tick_labels_shown = true;

  /// Data -> SVG pixels (y down).
  Eigen::Vector2d to_pixel(const Eigen::Vector2d& data) const;
};

class Figure {
 public:
  /// A figure of width x height px (both >= 100) holding `rows` axes stacked
  /// vertically (rows >= 1); std::invalid_argument otherwise. With rows > 1 the axes share the x range; only
  /// the bottom one shows x tick labels and the x label.
  explicit Figure(int width = 800, int height = 600, std::size_t rows = 1);

  std::size_t rows() const { return axes_.size(); }
  /// The axes in row `row` (0 = top); std::out_of_range past the end.
  Axes& axes(std::size_t row = 0);
  const Axes& axes(std::size_t row = 0) const;

  Figure& set_title(std::string title);
  /// The shared x label (the bottom axes' x label).
  Figure& set_xlabel(std::string label);

  /// Changes the page size (same limits as the constructor).
  Figure& set_size(int width, int height);

  int width() const { return width_; }
  int height() const { return height_; }

  /// The layout the figure is drawn with, one entry per row.
  std::vector<AxesLayout> layout() const;

  std::string to_string() const;
  /// Writes the SVG; std::runtime_error naming the path when it cannot.
  void save(const std::string& path) const;
  /// Writes a PNG through ImageMagick's `convert` (/usr/bin/convert, else the first
  /// `convert` on PATH); std::runtime_error when it is missing or fails. `scale`
  /// multiplies the pixel size (2 gives a 2x PNG).
  void save_png(const std::string& path, double scale = 1.0) const;

 private:
  friend struct detail::Access;
  int width_;
  int height_;
  std::string title_;
  std::vector<Axes> axes_;
};

// ---------------------------------------------------------------------------------
// Convenience figures for the SLAM apps. The save_* functions write a PNG (through
// save_png) when the path ends in ".png", SVG otherwise.

/// A map figure: estimated path, optional ground-truth path, estimated landmarks with
/// n-sigma ellipses, optional true landmarks.
struct MapPlotData {
  std::vector<Eigen::Vector2d> estimated_path, true_path;  // true_path may be empty
  std::vector<Eigen::Vector2d> landmark_means;
  std::vector<Eigen::Matrix2d> landmark_covariances;  // same size as means, or empty
  std::vector<Eigen::Vector2d> true_landmarks;        // may be empty
  std::string title;
  double n_sigma = 3.0;
  std::string true_path_label = "ground truth";
  std::string estimated_path_label = "estimate";
  std::string x_label = "x [m]", y_label = "y [m]";
};
/// Equal aspect, legend right of the map; 1000 px wide, the height follows the data's
/// aspect (450..1100 px). std::invalid_argument when covariances are neither empty nor
/// as many as the means.
Figure make_map_figure(const MapPlotData& data);
void save_map_plot(const MapPlotData& data, const std::string& path);

/// A time series with an optional [lower, upper] band, e.g. NEES with its 95 %
/// chi-square band. Every series must have t.size() values (std::invalid_argument).
/// With only one of band_lower / band_upper finite a dashed reference line is drawn.
struct TimeSeriesPlotData {
  std::string title, x_label, y_label;
  std::vector<double> t;
  std::vector<std::pair<std::string, std::vector<double>>> series;  // (label, values)
  double band_lower = std::numeric_limits<double>::quiet_NaN();
  double band_upper = std::numeric_limits<double>::quiet_NaN();
  std::string band_label;
  bool log_y = false;
};
Figure make_time_series_figure(const TimeSeriesPlotData& data);
void save_time_series_plot(const TimeSeriesPlotData& data, const std::string& path);

/// Several time series stacked vertically with a shared x axis (e.g. x, y and heading
/// errors). Each panel's title, y label, band and log_y are its own; the x label is
/// the last panel's. `title` is the figure's title.
Figure make_stacked_time_series_figure(const std::vector<TimeSeriesPlotData>& panels,
                                       const std::string& title = {});
void save_stacked_time_series_plot(const std::vector<TimeSeriesPlotData>& panels,
                                   const std::string& title, const std::string& path);

}  // namespace ekfslam::plot
