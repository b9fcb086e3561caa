#include "ekfslam/plot/svg_figure.hpp"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <numbers>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

using ekfslam::plot::AxesLayout;
using ekfslam::plot::Color;
using ekfslam::plot::Figure;
using ekfslam::plot::LegendLocation;
using ekfslam::plot::Marker;
using ekfslam::plot::Style;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

// ---------------------------------------------------------------------------------
// A minimal XML parser: enough to check well-formedness (one root, balanced and
// properly nested tags, quoted attributes without raw '<', no duplicate attributes,
// only the five predefined entities or character references, nothing after the root)
// and to read the tree back.

struct XmlNode {
  std::string name;
  std::map<std::string, std::string> attributes;
  std::vector<XmlNode> children;
  std::string text;  // concatenated character data, entities decoded

  std::string attr(const std::string& key) const {
    const auto it = attributes.find(key);
    if (it == attributes.end()) throw std::runtime_error("no attribute " + key + " on <" + name + ">");
    return it->second;
  }
  bool has(const std::string& key) const { return attributes.count(key) != 0; }
};

class XmlParser {
 public:
  explicit XmlParser(std::string_view text) : s_(text) {}

  XmlNode parse_document() {
    skip_space();
    if (starts_with("<?xml")) {
      const auto end = s_.find("?>", pos_);
      if (end == std::string_view::npos) fail("unterminated XML declaration");
      pos_ = end + 2;
    }
    skip_misc();
    XmlNode root = parse_element();
    skip_misc();
    if (pos_ != s_.size()) fail("content after the root element");
    return root;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw std::runtime_error("XML error at offset " + std::to_string(pos_) + ": " + what);
  }
  bool starts_with(std::string_view prefix) const { return s_.substr(pos_, prefix.size()) == prefix; }
  void skip_space() {
    while (pos_ < s_.size() && (s_[pos_] == ' ' || s_[pos_] == '\n' || s_[pos_] == '\t' || s_[pos_] == '\r')) {
      ++pos_;
    }
  }
  void skip_misc() {
    for (;;) {
      skip_space();
      if (starts_with("<!--")) {
        const auto end = s_.find("-->", pos_);
        if (end == std::string_view::npos) fail("unterminated comment");
        pos_ = end + 3;
      } else {
        return;
      }
    }
  }
  static bool name_start(char c) { return std::isalpha(static_cast<unsigned char>(c)) || c == '_' || c == ':'; }
  static bool name_char(char c) {
    return name_start(c) || std::isdigit(static_cast<unsigned char>(c)) || c == '-' || c == '.';
  }
  std::string parse_name() {
    if (pos_ >= s_.size() || !name_start(s_[pos_])) fail("expected a name");
    const std::size_t start = pos_;
    while (pos_ < s_.size() && name_char(s_[pos_])) ++pos_;
    return std::string(s_.substr(start, pos_ - start));
  }
  void decode_entity(std::string& out) {
    const auto end = s_.find(';', pos_);
    if (end == std::string_view::npos || end - pos_ > 10) fail("bad entity");
    const std::string_view entity = s_.substr(pos_ + 1, end - pos_ - 1);
    if (entity == "amp") {
      out += '&';
    } else if (entity == "lt") {
      out += '<';
    } else if (entity == "gt") {
      out += '>';
    } else if (entity == "quot") {
      out += '"';
    } else if (entity == "apos") {
      out += '\'';
    } else if (!entity.empty() && entity[0] == '#') {
      out += '?';  // character reference: accepted, not decoded
    } else {
      fail("unknown entity &" + std::string(entity) + ";");
    }
    pos_ = end + 1;
  }
  static void check_char(unsigned char c, const XmlParser& p) {
    if (c < 0x20 && c != '\t' && c != '\n' && c != '\r') p.fail("control character");
  }
  XmlNode parse_element() {
    if (pos_ >= s_.size() || s_[pos_] != '<') fail("expected '<'");
    ++pos_;
    XmlNode node;
    node.name = parse_name();
    for (;;) {
      skip_space();
      if (pos_ >= s_.size()) fail("unterminated start tag");
      if (starts_with("/>")) {
        pos_ += 2;
        return node;
      }
      if (s_[pos_] == '>') {
        ++pos_;
        break;
      }
      const std::string key = parse_name();
      skip_space();
      if (pos_ >= s_.size() || s_[pos_] != '=') fail("expected '=' after " + key);
      ++pos_;
      skip_space();
      if (pos_ >= s_.size() || (s_[pos_] != '"' && s_[pos_] != '\'')) fail("unquoted attribute " + key);
      const char quote = s_[pos_++];
      std::string value;
      while (pos_ < s_.size() && s_[pos_] != quote) {
        const char c = s_[pos_];
        if (c == '<') fail("'<' in attribute " + key);
        check_char(static_cast<unsigned char>(c), *this);
        if (c == '&') {
          decode_entity(value);
        } else {
          value += c;
          ++pos_;
        }
      }
      if (pos_ >= s_.size()) fail("unterminated attribute " + key);
      ++pos_;
      if (!node.attributes.emplace(key, value).second) fail("duplicate attribute " + key);
    }
    // Content.
    for (;;) {
      if (pos_ >= s_.size()) fail("unterminated element <" + node.name + ">");
      if (starts_with("</")) {
        pos_ += 2;
        const std::string closing = parse_name();
        if (closing != node.name) fail("</" + closing + "> closes <" + node.name + ">");
        skip_space();
        if (pos_ >= s_.size() || s_[pos_] != '>') fail("bad end tag");
        ++pos_;
        return node;
      }
      if (starts_with("<!--")) {
        skip_misc();
        continue;
      }
      if (s_[pos_] == '<') {
        node.children.push_back(parse_element());
        continue;
      }
      const char c = s_[pos_];
      check_char(static_cast<unsigned char>(c), *this);
      if (c == '&') {
        decode_entity(node.text);
      } else if (c == '>') {
        fail("raw '>' in text");  // legal XML, but our writer always escapes it
      } else {
        node.text += c;
        ++pos_;
      }
    }
  }

  std::string_view s_;
  std::size_t pos_ = 0;
};

XmlNode parse_svg(const std::string& svg) { return XmlParser(svg).parse_document(); }

void collect(const XmlNode& node, const std::function<bool(const XmlNode&)>& pred,
             std::vector<const XmlNode*>& out) {
  if (pred(node)) out.push_back(&node);
  for (const auto& child : node.children) collect(child, pred, out);
}

std::vector<const XmlNode*> find_all(const XmlNode& root, const std::string& element, const std::string& cls) {
  std::vector<const XmlNode*> out;
  collect(
      root,
      [&](const XmlNode& n) {
        return n.name == element && (cls.empty() || (n.has("class") && n.attr("class") == cls));
      },
      out);
  return out;
}

// The numbers in an attribute such as "translate(12.5 -3) rotate(-30)" or a path.
std::vector<double> numbers_in(const std::string& text) {
  std::vector<double> values;
  std::size_t i = 0;
  while (i < text.size()) {
    const char c = text[i];
    if (std::isdigit(static_cast<unsigned char>(c)) || c == '-' || c == '.') {
      std::size_t used = 0;
      values.push_back(std::stod(text.substr(i), &used));
      i += used;
    } else {
      ++i;
    }
  }
  return values;
}

std::size_t count_char(const std::string& text, char c) {
  return static_cast<std::size_t>(std::count(text.begin(), text.end(), c));
}

// Vertices of a path made of "M x y L x y x y ..." runs.
std::vector<std::vector<Eigen::Vector2d>> path_runs(const std::string& d) {
  std::vector<std::vector<Eigen::Vector2d>> runs;
  std::size_t i = 0;
  while ((i = d.find('M', i)) != std::string::npos) {
    const std::size_t next = d.find('M', i + 1);
    const auto nums = numbers_in(d.substr(i, next == std::string::npos ? std::string::npos : next - i));
    std::vector<Eigen::Vector2d> run;
    for (std::size_t k = 0; k + 1 < nums.size(); k += 2) run.emplace_back(nums[k], nums[k + 1]);
    runs.push_back(run);
    i = next == std::string::npos ? d.size() : next;
  }
  return runs;
}

// A whole ellipse is written as two arcs between the ends of its major axis:
// "M x0 y0 A rx ry angle 1 0 x1 y1 A rx ry angle 1 0 x0 y0 Z".
struct SvgEllipse {
  double cx, cy, rx, ry, angle_deg;
};
SvgEllipse read_ellipse(const XmlNode& path) {
  const std::string d = path.attr("d");
  if (d.find('A') == std::string::npos) throw std::runtime_error("not an arc ellipse: " + d);
  const auto v = numbers_in(d);
  if (v.size() != 16) throw std::runtime_error("unexpected ellipse path: " + d);
  EXPECT_EQ(v[2], v[9]);
  EXPECT_EQ(v[3], v[10]);
  EXPECT_EQ(v[4], v[11]);
  EXPECT_EQ(v[0], v[14]);
  EXPECT_EQ(v[1], v[15]);
  const SvgEllipse e{0.5 * (v[0] + v[7]), 0.5 * (v[1] + v[8]), v[2], v[3], v[4]};
  // The two ends are the major axis: 2 rx apart, along the rotation angle.
  EXPECT_NEAR(std::hypot(v[0] - v[7], v[1] - v[8]), 2.0 * e.rx, 0.02);
  if (e.rx > 1.0) {
    EXPECT_NEAR(std::atan2(v[1] - v[8], v[0] - v[7]) * 180.0 / std::numbers::pi, e.angle_deg, 0.5);
  }
  return e;
}

Eigen::Matrix2d rotated_covariance(double sxx, double syy, double angle) {
  const Eigen::Matrix2d R = Eigen::Rotation2Dd(angle).toRotationMatrix();
  return R * Eigen::Vector2d(sxx, syy).asDiagonal() * R.transpose();
}

bool is_one_two_five(double step) {
  const double exponent = std::floor(std::log10(step) + 1e-9);
  const double mantissa = step / std::pow(10.0, exponent);
  return std::abs(mantissa - 1) < 1e-9 || std::abs(mantissa - 2) < 1e-9 || std::abs(mantissa - 5) < 1e-9;
}

std::string temp_path(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() / "ekfslam_test_plot";
  std::filesystem::create_directories(dir);
  return (dir / name).string();
}

// ---------------------------------------------------------------------------------

TEST(XmlChecker, RejectsBrokenDocuments) {
  EXPECT_NO_THROW(parse_svg("<a x=\"1\"><b/>t &amp; u</a>"));
  EXPECT_THROW(parse_svg("<a><b></a></b>"), std::runtime_error);
  EXPECT_THROW(parse_svg("<a><b></a>"), std::runtime_error);
  EXPECT_THROW(parse_svg("<a x=1/>"), std::runtime_error);
  EXPECT_THROW(parse_svg("<a x=\"<\"/>"), std::runtime_error);
  EXPECT_THROW(parse_svg("<a>x & y</a>"), std::runtime_error);
  EXPECT_THROW(parse_svg("<a x=\"1\" x=\"2\"/>"), std::runtime_error);
  EXPECT_THROW(parse_svg("<a/><b/>"), std::runtime_error);
}

TEST(SvgFigure, EveryKindOfElementGivesWellFormedSvg) {
  Figure fig(640, 480);
  fig.set_title("All & <everything> \"quoted\"");
  auto& ax = fig.axes();
  ax.set_xlabel("x [m]").set_ylabel("y [m]").set_title("panel 'one'");
  const std::vector<double> xs{0, 1, 2, 3, 4};
  const std::vector<double> ys{0, 1, 4, 9, 16};
  ax.line(xs, ys, {.label = "a < b"});
  ax.scatter(xs, ys, {.label = "points", .marker = Marker::kTriangle});
  ax.band(xs, std::vector<double>{-1, 0, 3, 8, 15}, std::vector<double>{1, 2, 5, 10, 17}, {.label = "band"});
  ax.ellipse({2, 4}, Eigen::Matrix2d::Identity(), 3.0, {.label = "3 sigma"});
  ax.hline(5.0, {.dash = "4,2", .label = "ref"});
  ax.vline(1.5);
  ax.hband(10, 12, {.label = "strip"});
  ax.text(1, 1, "note & <stuff>");
  const std::string svg = fig.to_string();
  const XmlNode root = parse_svg(svg);
  EXPECT_EQ(root.name, "svg");
  EXPECT_EQ(root.attr("width"), "640");
  EXPECT_EQ(root.attr("height"), "480");
  EXPECT_EQ(root.attr("xmlns"), "http://www.w3.org/2000/svg");
  EXPECT_EQ(find_all(root, "path", "line").size(), 1U);
  EXPECT_EQ(find_all(root, "path", "scatter").size(), 1U);
  EXPECT_EQ(find_all(root, "path", "band").size(), 1U);
  EXPECT_EQ(find_all(root, "path", "ellipse").size(), 1U);
  EXPECT_EQ(find_all(root, "path", "hline").size(), 1U);
  EXPECT_EQ(find_all(root, "path", "vline").size(), 1U);
  EXPECT_EQ(find_all(root, "rect", "hband").size(), 1U);
  EXPECT_EQ(find_all(root, "g", "legend").size(), 1U);
  // Legend: one label per labelled series, in insertion order.
  const auto labels = find_all(root, "text", "legend-label");
  ASSERT_EQ(labels.size(), 6U);
  EXPECT_EQ(labels[0]->text, "a < b");
  EXPECT_EQ(labels[5]->text, "strip");
  const auto title = find_all(root, "text", "title");
  ASSERT_EQ(title.size(), 1U);
  EXPECT_EQ(title[0]->text, "All & <everything> \"quoted\"");
  const auto notes = find_all(root, "text", "annotation");
  ASSERT_EQ(notes.size(), 1U);
  EXPECT_EQ(notes[0]->text, "note & <stuff>");
  EXPECT_EQ(find_all(root, "text", "axes-title").at(0)->text, "panel 'one'");
  EXPECT_EQ(svg.find("nan"), std::string::npos);
  EXPECT_EQ(svg.find("inf"), std::string::npos);
}

TEST(SvgFigure, OnePathPerSeriesAndOneEllipsePerValidCovariance) {
  Figure fig;
  auto& ax = fig.axes();
  for (int k = 0; k < 3; ++k) {
    ax.line(std::vector<double>{0, 1, 2}, std::vector<double>{0.0 + k, 1.0 + k, 0.5 + k});
  }
  ax.scatter(std::vector<double>{0, 1}, std::vector<double>{2, 3}, {.marker = Marker::kCross});
  std::vector<Eigen::Vector2d> centers;
  std::vector<Eigen::Matrix2d> covs;
  for (int i = 0; i < 7; ++i) {
    centers.emplace_back(i, 0.5 * i);
    covs.push_back(rotated_covariance(0.1 + 0.01 * i, 0.05, 0.3 * i));
  }
  covs[2] = Eigen::Matrix2d::Constant(kNaN);                 // skipped
  covs[4] << -1.0, 0.0, 0.0, 0.5;                            // not PSD: skipped
  covs[5] = Eigen::Matrix2d::Zero();                         // nothing to draw: skipped
  covs[6] << 1.0, 1.0, 1.0, 1.0;                             // rank 1: drawn flat
  EXPECT_EQ(ax.ellipses(centers, covs, 3.0, {.label = "landmarks"}), 4U);
  const XmlNode root = parse_svg(fig.to_string());
  EXPECT_EQ(find_all(root, "path", "line").size(), 3U);
  EXPECT_EQ(find_all(root, "path", "scatter").size(), 1U);
  const auto ellipses = find_all(root, "path", "ellipse");
  ASSERT_EQ(ellipses.size(), 4U);
  // The rank-1 one is a line 3*sqrt(2)*sqrt(2) = 6 units long, 0.5 px thin, at 45 deg.
  const AxesLayout l = fig.layout().at(0);
  const double sx = l.width / (l.x_max - l.x_min);
  const double sy = l.height / (l.y_max - l.y_min);
  const SvgEllipse flat = read_ellipse(*ellipses[3]);
  EXPECT_DOUBLE_EQ(flat.ry, 0.5);
  EXPECT_NEAR(flat.rx, 3.0 * std::hypot(sx, sy), 0.01);
  EXPECT_NEAR(flat.angle_deg, -std::atan2(sy, sx) * 180 / std::numbers::pi, 0.01);
  // A single ellipse() reports whether it drew.
  EXPECT_FALSE(ax.ellipse({0, 0}, Eigen::Matrix2d::Constant(kInf), 3.0));
  EXPECT_TRUE(ax.ellipse({0, 0}, Eigen::Matrix2d::Identity() * 0.01, 3.0));
  EXPECT_THROW(ax.ellipse({0, 0}, Eigen::Matrix2d::Identity(), 0.0), std::invalid_argument);
  EXPECT_THROW(ax.line(std::vector<double>{1, 2}, std::vector<double>{1}), std::invalid_argument);
}

TEST(CovarianceEllipse, AxesAndRotationOfAKnownCovariance) {
  const Eigen::Matrix2d cov = rotated_covariance(4.0, 1.0, 30.0 * std::numbers::pi / 180.0);
  const auto g = ekfslam::plot::covariance_ellipse(cov, 3.0);
  ASSERT_TRUE(g.has_value());
  EXPECT_NEAR(g->semi_major, 6.0, 1e-12);
  EXPECT_NEAR(g->semi_minor, 3.0, 1e-12);
  EXPECT_NEAR(g->angle * 180.0 / std::numbers::pi, 30.0, 1e-10);
  // The angle is folded into (-90, 90]: a major axis at 120 deg is reported at -60.
  const auto g2 = ekfslam::plot::covariance_ellipse(rotated_covariance(4.0, 1.0, 2.0 * std::numbers::pi / 3.0), 1.0);
  ASSERT_TRUE(g2.has_value());
  EXPECT_NEAR(g2->angle * 180.0 / std::numbers::pi, -60.0, 1e-10);
  // Degenerate covariances.
  Eigen::Matrix2d tiny_negative;
  tiny_negative << 1.0, 0.0, 0.0, -1e-12;  // within tolerance: clamped to a flat ellipse
  const auto g3 = ekfslam::plot::covariance_ellipse(tiny_negative, 2.0);
  ASSERT_TRUE(g3.has_value());
  EXPECT_NEAR(g3->semi_major, 2.0, 1e-12);
  EXPECT_EQ(g3->semi_minor, 0.0);
  Eigen::Matrix2d indefinite;
  indefinite << 1.0, 2.0, 2.0, 1.0;  // eigenvalues 3 and -1
  EXPECT_FALSE(ekfslam::plot::covariance_ellipse(indefinite, 3.0).has_value());
  EXPECT_FALSE(ekfslam::plot::covariance_ellipse(Eigen::Matrix2d::Zero(), 3.0).has_value());
  EXPECT_FALSE(ekfslam::plot::covariance_ellipse(Eigen::Matrix2d::Constant(kNaN), 3.0).has_value());
  // An asymmetric matrix is symmetrised: [[4, 2], [0, 1]] -> [[4, 1], [1, 1]].
  Eigen::Matrix2d asymmetric;
  asymmetric << 4.0, 2.0, 0.0, 1.0;
  const auto g4 = ekfslam::plot::covariance_ellipse(asymmetric, 1.0);
  ASSERT_TRUE(g4.has_value());
  const double mean = 2.5, radius = std::sqrt(1.5 * 1.5 + 1.0);
  EXPECT_NEAR(g4->semi_major, std::sqrt(mean + radius), 1e-12);
  EXPECT_NEAR(g4->semi_minor, std::sqrt(mean - radius), 1e-12);
}

TEST(SvgFigure, EllipseOnAnEqualAspectMapHasTheRightPixelAxesAndRotation) {
  Figure fig(800, 600);
  auto& ax = fig.axes();
  ax.set_equal_aspect();
  ax.scatter(std::vector<double>{-10, 10}, std::vector<double>{-5, 5});
  const Eigen::Vector2d center(1.0, 2.0);
  ASSERT_TRUE(ax.ellipse(center, rotated_covariance(4.0, 1.0, 30.0 * std::numbers::pi / 180.0), 3.0));
  const AxesLayout l = fig.layout().at(0);
  const double sx = l.width / (l.x_max - l.x_min);
  const double sy = l.height / (l.y_max - l.y_min);
  ASSERT_NEAR(sx, sy, 1e-9 * sx);  // equal aspect
  const XmlNode root = parse_svg(fig.to_string());
  const auto ellipses = find_all(root, "path", "ellipse");
  ASSERT_EQ(ellipses.size(), 1U);
  const SvgEllipse e = read_ellipse(*ellipses[0]);
  EXPECT_NEAR(e.rx, 6.0 * sx, 0.006);
  EXPECT_NEAR(e.ry, 3.0 * sx, 0.006);
  const Eigen::Vector2d c = l.to_pixel(center);
  EXPECT_NEAR(e.cx, c.x(), 0.006);
  EXPECT_NEAR(e.cy, c.y(), 0.006);
  EXPECT_NEAR(e.angle_deg, -30.0, 0.006);  // counter-clockwise on a y-up map = negative SVG angle
}

TEST(SvgFigure, EllipseWithUnequalAxisScalesStillTracesTheNSigmaContour) {
  Figure fig(900, 400);
  auto& ax = fig.axes();
  ax.scatter(std::vector<double>{0, 100}, std::vector<double>{0, 3});  // very different scales
  const Eigen::Vector2d center(50.0, 1.5);
  const Eigen::Matrix2d cov = (Eigen::Matrix2d() << 25.0, 0.4, 0.4, 0.01).finished();
  ASSERT_TRUE(ax.ellipse(center, cov, 2.0));
  const AxesLayout l = fig.layout().at(0);
  const XmlNode root = parse_svg(fig.to_string());
  const SvgEllipse e = read_ellipse(*find_all(root, "path", "ellipse").at(0));
  const double rx = e.rx, ry = e.ry;
  const std::vector<double> t{e.cx, e.cy};
  const double a = e.angle_deg * std::numbers::pi / 180.0;
  const double sx = l.width / (l.x_max - l.x_min);
  const double sy = l.height / (l.y_max - l.y_min);
  const Eigen::Matrix2d info = cov.inverse();
  for (int k = 0; k < 16; ++k) {
    const double u = 2.0 * std::numbers::pi * k / 16.0;
    // A point of the SVG ellipse in pixels, then back to data units.
    const Eigen::Vector2d px(t[0] + rx * std::cos(u) * std::cos(a) - ry * std::sin(u) * std::sin(a),
                             t[1] + rx * std::cos(u) * std::sin(a) + ry * std::sin(u) * std::cos(a));
    const Eigen::Vector2d data(l.x_min + (px.x() - l.left) / sx, l.y_max - (px.y() - l.top) / sy);
    const Eigen::Vector2d d = data - center;
    EXPECT_NEAR(d.dot(info * d), 4.0, 0.02) << "k=" << k;
  }
}

TEST(Ticks, NiceStepsThatCoverTheRange) {
  auto t = ekfslam::plot::nice_ticks(0.0, 10.0, 6);
  EXPECT_DOUBLE_EQ(t.step, 2.0);
  EXPECT_EQ(t.values, (std::vector<double>{0, 2, 4, 6, 8, 10}));
  EXPECT_EQ(t.labels, (std::vector<std::string>{"0", "2", "4", "6", "8", "10"}));

  t = ekfslam::plot::nice_ticks(-0.37, 1.23, 5);
  EXPECT_DOUBLE_EQ(t.step, 0.5);
  EXPECT_EQ(t.labels, (std::vector<std::string>{"0.0", "0.5", "1.0"}));

  t = ekfslam::plot::nice_ticks(-0.73, 0.71, 8);
  EXPECT_DOUBLE_EQ(t.step, 0.2);
  EXPECT_EQ(t.labels, (std::vector<std::string>{"-0.6", "-0.4", "-0.2", "0.0", "0.2", "0.4", "0.6"}));
  EXPECT_EQ(t.values[3], 0.0);
  EXPECT_FALSE(std::signbit(t.values[3]));

  t = ekfslam::plot::nice_ticks(1234.0, 1789.0, 6);
  EXPECT_DOUBLE_EQ(t.step, 100.0);
  EXPECT_EQ(t.labels.front(), "1300");
  EXPECT_EQ(t.labels.back(), "1700");

  t = ekfslam::plot::nice_ticks(0.0, 3.0e6, 4);
  EXPECT_DOUBLE_EQ(t.step, 1.0e6);
  EXPECT_EQ(t.labels, (std::vector<std::string>{"0", "1e6", "2e6", "3e6"}));

  t = ekfslam::plot::nice_ticks(0.0, 2.5e6, 6);
  EXPECT_EQ(t.labels, (std::vector<std::string>{"0", "5e5", "1e6", "1.5e6", "2e6", "2.5e6"}));

  t = ekfslam::plot::nice_ticks(0.0, 3.0e-5, 4);
  EXPECT_EQ(t.labels, (std::vector<std::string>{"0", "1e-5", "2e-5", "3e-5"}));

  // A narrow range still gets at least two ticks.
  t = ekfslam::plot::nice_ticks(0.03, 0.97, 2);
  EXPECT_GE(t.values.size(), 2U);

  EXPECT_THROW(ekfslam::plot::nice_ticks(1.0, 1.0, 5), std::invalid_argument);
  EXPECT_THROW(ekfslam::plot::nice_ticks(0.0, kNaN, 5), std::invalid_argument);

  // Random ranges: 1-2-5 steps, ticks inside the range, at most max_ticks (or 2 when
  // forced), every point of the range within one step of a tick, distinct labels.
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> exponent(-6.0, 8.0);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  for (int trial = 0; trial < 2000; ++trial) {
    const double scale = std::pow(10.0, exponent(rng));
    const double lo = unit(rng) * scale;
    const double hi = lo + (0.01 + std::abs(unit(rng))) * scale;
    const int max_ticks = 2 + trial % 9;
    t = ekfslam::plot::nice_ticks(lo, hi, max_ticks);
    ASSERT_TRUE(is_one_two_five(t.step)) << t.step;
    ASSERT_GE(t.values.size(), 2U) << lo << " " << hi;
    ASSERT_LE(static_cast<int>(t.values.size()), std::max(max_ticks, 2) + 3);
    ASSERT_GE(t.values.front(), lo - 1e-9 * t.step);
    ASSERT_LE(t.values.back(), hi + 1e-9 * t.step);
    ASSERT_LE(t.values.front(), lo + t.step * (1 + 1e-9));
    ASSERT_GE(t.values.back(), hi - t.step * (1 + 1e-9));
    for (std::size_t i = 1; i < t.labels.size(); ++i) ASSERT_NE(t.labels[i], t.labels[i - 1]) << lo << " " << hi;
    for (const auto& label : t.labels) ASSERT_NE(label.rfind("-0", 0) == 0 && std::stod(label) == 0.0, true);
  }
}

TEST(Ticks, LogAxisDecades) {
  std::vector<double> minor;
  auto t = ekfslam::plot::log_ticks(0.5, 2000.0, 10, &minor);
  EXPECT_EQ(t.labels, (std::vector<std::string>{"1", "10", "100", "1000"}));
  ASSERT_EQ(t.values.size(), 4U);
  EXPECT_DOUBLE_EQ(t.values[2], 100.0);
  // 0.5 .. 2000: minor ticks 0.5..0.9, 2..9 in each decade from 1 to 1000, and 2000.
  EXPECT_EQ(minor.size(), 5U + 3U * 8U + 1U);
  EXPECT_DOUBLE_EQ(minor.front(), 0.5);
  EXPECT_DOUBLE_EQ(minor.back(), 2000.0);

  t = ekfslam::plot::log_ticks(1e-6, 1e6, 5, &minor);
  EXPECT_EQ(t.labels, (std::vector<std::string>{"1e-6", "0.001", "1", "1000", "1e6"}));
  EXPECT_TRUE(minor.empty());

  t = ekfslam::plot::log_ticks(1.5, 12.0, 8);  // under two decades: 1-2-5 multiples
  EXPECT_EQ(t.labels, (std::vector<std::string>{"2", "5", "10"}));

  EXPECT_EQ(ekfslam::plot::format_log_tick(0.01), "0.01");
  EXPECT_EQ(ekfslam::plot::format_log_tick(20000.0), "20000");
  EXPECT_EQ(ekfslam::plot::format_log_tick(1e5), "1e5");
  EXPECT_EQ(ekfslam::plot::format_log_tick(2e-6), "2e-6");
  EXPECT_THROW(ekfslam::plot::log_ticks(0.0, 10.0, 5), std::invalid_argument);
}

TEST(SvgFigure, LogYAxisDropsNonPositiveValuesAndUsesDecades) {
  Figure fig;
  auto& ax = fig.axes();
  ax.set_log_y();
  ax.line(std::vector<double>{0, 1, 2, 3, 4}, std::vector<double>{0.5, 5.0, -1.0, 50.0, 500.0});
  const AxesLayout l = fig.layout().at(0);
  EXPECT_TRUE(l.log_y);
  EXPECT_EQ(l.y_ticks.labels, (std::vector<std::string>{"1", "10", "100"}));
  EXPECT_LT(l.y_min, 0.5);
  EXPECT_GT(l.y_max, 500.0);
  // 10 and 100 one decade apart in pixels.
  const double p1 = l.to_pixel({0, 1}).y(), p10 = l.to_pixel({0, 10}).y(), p100 = l.to_pixel({0, 100}).y();
  EXPECT_NEAR(p1 - p10, p10 - p100, 1e-9);
  const XmlNode root = parse_svg(fig.to_string());
  const auto lines = find_all(root, "path", "line");
  ASSERT_EQ(lines.size(), 1U);
  EXPECT_EQ(count_char(lines[0]->attr("d"), 'M'), 2U);  // broken at y = -1
  EXPECT_FALSE(find_all(root, "path", "grid-minor").empty());
}

TEST(SvgFigure, NonFiniteValuesBreakThePolylineIntoSegments) {
  Figure fig;
  auto& ax = fig.axes();
  const std::vector<double> xs{0, 1, 2, 3, 4, 5, 6, 7, 8};
  const std::vector<double> ys{0, 1, kNaN, 3, 4, kInf, 6, -kInf, 8};
  ax.line(xs, ys);
  ax.line(std::vector<double>{kNaN, kNaN}, std::vector<double>{1, 2});  // nothing drawable
  ax.band(xs, std::vector<double>{0, 0, 0, kNaN, 0, 0, 0, 0, 0}, std::vector<double>{1, 1, 1, 1, 1, 1, 1, 1, 1});
  const std::string svg = fig.to_string();
  EXPECT_EQ(svg.find("nan"), std::string::npos);
  EXPECT_EQ(svg.find("inf"), std::string::npos);
  const XmlNode root = parse_svg(svg);
  const auto lines = find_all(root, "path", "line");
  ASSERT_EQ(lines.size(), 1U);  // the all-NaN series draws nothing
  const auto runs = path_runs(lines[0]->attr("d"));
  ASSERT_EQ(runs.size(), 4U);  // [0,1] [3,4] [6] [8]
  EXPECT_EQ(runs[0].size(), 2U);
  EXPECT_EQ(runs[1].size(), 2U);
  const AxesLayout l = fig.layout().at(0);
  EXPECT_NEAR(runs[1][0].x(), l.to_pixel({3, 3}).x(), 0.006);
  EXPECT_NEAR(runs[1][0].y(), l.to_pixel({3, 3}).y(), 0.006);
  // The ranges come from finite values only: x 0..8, y 0..8 plus margins.
  EXPECT_NEAR(l.x_min, -0.32, 1e-9);
  EXPECT_NEAR(l.y_max, 8.32, 1e-9);
  const auto bands = find_all(root, "path", "band");
  ASSERT_EQ(bands.size(), 1U);
  EXPECT_EQ(count_char(bands[0]->attr("d"), 'M'), 2U);
  EXPECT_EQ(count_char(bands[0]->attr("d"), 'Z'), 2U);
}

TEST(XmlEscape, EscapesMarkupAndDropsControlCharacters) {
  EXPECT_EQ(ekfslam::plot::xml_escape("a<b & \"c\" 'd' >e"), "a&lt;b &amp; &quot;c&quot; &apos;d&apos; &gt;e");
  EXPECT_EQ(ekfslam::plot::xml_escape(std::string("x\x01y\tz\n", 7)), "xy\tz\n");
  EXPECT_EQ(ekfslam::plot::xml_escape("\u03c3 ok"), "\u03c3 ok");  // UTF-8 passes through
  EXPECT_EQ(ekfslam::plot::xml_escape("a\xff b\xc3"), "a\ufffd b\ufffd");  // not UTF-8: U+FFFD
  EXPECT_EQ(ekfslam::plot::xml_escape("\xed\xa0\x80"), "\ufffd\ufffd\ufffd");  // a surrogate

  Figure fig;
  fig.axes().set_xlabel("<x> & \"y\"").line(std::vector<double>{0, 1}, std::vector<double>{0, 1},
                                            {.dash = "3\"/><script>", .label = "</text>"});
  const std::string svg = fig.to_string();
  EXPECT_EQ(svg.find("<script>"), std::string::npos);
  const XmlNode root = parse_svg(svg);
  EXPECT_EQ(find_all(root, "text", "x-label").at(0)->text, "<x> & \"y\"");
  EXPECT_EQ(find_all(root, "text", "legend-label").at(0)->text, "</text>");
  EXPECT_EQ(find_all(root, "path", "line").at(0)->attr("stroke-dasharray"), "3\"/><script>");
}

TEST(Decimation, KeepsEndpointsAndShrinksAStraightLine) {
  std::vector<Eigen::Vector2d> points;
  const int n = 100000;
  for (int i = 0; i < n; ++i) points.emplace_back(0.01 * i, 0.005 * i);  // ~1118 px long
  const auto kept = ekfslam::plot::decimate_polyline(points, 0.5);
  EXPECT_EQ(kept.front(), points.front());
  EXPECT_EQ(kept.back(), points.back());
  // Points are 0.01118 apart, so every 45th is kept (0, 45, ..., 99990: 2223 points)
  // and then the last one.
  EXPECT_EQ(kept.size(), 2224U);
  EXPECT_EQ(kept[1], points[45]);
  for (std::size_t i = 1; i + 1 < kept.size(); ++i) EXPECT_GE((kept[i] - kept[i - 1]).norm(), 0.5);
  // Short inputs are returned as they are.
  EXPECT_EQ(ekfslam::plot::decimate_polyline(std::vector<Eigen::Vector2d>{{0, 0}, {0, 0}}, 0.5).size(), 2U);
}

TEST(SvgFigure, HundredThousandPointPathMakesASmallFile) {
  const int n = 100000;
  std::vector<double> xs(n), ys(n);
  for (int i = 0; i < n; ++i) {
    xs[static_cast<std::size_t>(i)] = 1e-3 * i;
    ys[static_cast<std::size_t>(i)] = 2e-3 * i;
  }
  Figure fig(800, 600);
  fig.axes().line(xs, ys);
  const std::string svg = fig.to_string();
  EXPECT_LT(svg.size(), 40000U);  // unreduced it would be ~1.3 MB
  const XmlNode root = parse_svg(svg);
  const auto runs = path_runs(find_all(root, "path", "line").at(0)->attr("d"));
  ASSERT_EQ(runs.size(), 1U);
  EXPECT_GT(runs[0].size(), 100U);
  EXPECT_LT(runs[0].size(), 3000U);
  const AxesLayout l = fig.layout().at(0);
  const Eigen::Vector2d first = l.to_pixel({xs.front(), ys.front()});
  const Eigen::Vector2d last = l.to_pixel({xs.back(), ys.back()});
  EXPECT_NEAR((runs[0].front() - first).norm(), 0.0, 0.01);
  EXPECT_NEAR((runs[0].back() - last).norm(), 0.0, 0.01);
}

TEST(SvgFigure, ZoomedAxesClipEverythingToThePlotArea) {
  Figure fig(800, 600);
  auto& ax = fig.axes();
  ax.set_xlim(0, 10).set_ylim(0, 10);
  // A line from inside to far outside, one entirely outside, markers in and out, an
  // ellipse cut by the right edge, one outside, a band overflowing, lines outside.
  ax.line(std::vector<double>{5, 50}, std::vector<double>{5, 5});
  ax.line(std::vector<double>{20, 30}, std::vector<double>{20, 30});
  ax.scatter(std::vector<double>{1, 2, 20, -5}, std::vector<double>{1, 2, 1, 1});
  ASSERT_TRUE(ax.ellipse({10, 5}, Eigen::Matrix2d::Identity(), 2.0));
  ASSERT_TRUE(ax.ellipse({30, 30}, Eigen::Matrix2d::Identity(), 2.0));
  ax.band(std::vector<double>{-5, 15}, std::vector<double>{-5, -5}, std::vector<double>{5, 5});
  ax.hline(20.0);
  ax.vline(5.0);
  const AxesLayout l = fig.layout().at(0);
  const XmlNode root = parse_svg(fig.to_string());
  const auto lines = find_all(root, "path", "line");
  ASSERT_EQ(lines.size(), 1U);  // the one outside draws nothing
  const auto runs = path_runs(lines[0]->attr("d"));
  ASSERT_EQ(runs.size(), 1U);
  ASSERT_EQ(runs[0].size(), 2U);
  EXPECT_NEAR(runs[0][0].x(), l.to_pixel({5, 5}).x(), 0.006);
  EXPECT_NEAR(runs[0][1].x(), l.left + l.width, 0.006);  // cut at the right edge
  EXPECT_NEAR(runs[0][1].y(), l.to_pixel({5, 5}).y(), 0.006);
  EXPECT_EQ(count_char(find_all(root, "path", "scatter").at(0)->attr("d"), 'M'), 2U);
  const auto ellipses = find_all(root, "path", "ellipse");
  ASSERT_EQ(ellipses.size(), 1U);
  const std::string d = ellipses[0]->attr("d");
  EXPECT_EQ(d.find('A'), std::string::npos);  // cut: a polygon, not arcs
  const auto polygon = path_runs(d).at(0);
  EXPECT_GT(polygon.size(), 10U);
  for (const auto& p : polygon) {
    EXPECT_LE(p.x(), l.left + l.width + 0.006);
    EXPECT_GE(p.x(), l.to_pixel({8, 0}).x() - 0.01);  // 2-sigma circle of radius 2 around x = 10
  }
  const auto band = path_runs(find_all(root, "path", "band").at(0)->attr("d")).at(0);
  for (const auto& p : band) {
    EXPECT_GE(p.x(), l.left - 0.006);
    EXPECT_LE(p.x(), l.left + l.width + 0.006);
    EXPECT_LE(p.y(), l.top + l.height + 0.006);
  }
  EXPECT_TRUE(find_all(root, "path", "hline").empty());
  EXPECT_EQ(find_all(root, "path", "vline").size(), 1U);
}

TEST(SvgFigure, DashedSeriesWithGapsIsOneGroupOfSegments) {
  Figure fig;
  fig.axes().line(std::vector<double>{0, 1, 2, 3, 4}, std::vector<double>{0, 1, kNaN, 1, 0},
                  {.dash = "4,2", .label = "dashed"});
  const XmlNode root = parse_svg(fig.to_string());
  EXPECT_TRUE(find_all(root, "path", "line").empty());
  const auto groups = find_all(root, "g", "line");
  ASSERT_EQ(groups.size(), 1U);
  EXPECT_EQ(groups[0]->attr("stroke-dasharray"), "4,2");
  ASSERT_EQ(groups[0]->children.size(), 2U);
  for (const auto& child : groups[0]->children) EXPECT_EQ(count_char(child.attr("d"), 'M'), 1U);
}

TEST(SvgFigure, ScatterDropsCoincidentMarkers) {
  std::vector<double> xs, ys;
  for (int i = 0; i < 10000; ++i) {
    xs.push_back(i % 10);  // only ten distinct points
    ys.push_back((i % 10) * 2.0);
  }
  Figure fig;
  fig.axes().scatter(xs, ys, {.marker = Marker::kSquare});
  const XmlNode root = parse_svg(fig.to_string());
  EXPECT_EQ(count_char(find_all(root, "path", "scatter").at(0)->attr("d"), 'M'), 10U);
}

TEST(SvgFigure, SaveWritesTheFileAndThrowsNamingAnUnwritablePath) {
  Figure fig;
  fig.axes().line(std::vector<double>{0, 1}, std::vector<double>{1, 0});
  const std::string path = temp_path("save.svg");
  fig.save(path);
  std::ifstream in(path, std::ios::binary);
  std::stringstream content;
  content << in.rdbuf();
  EXPECT_EQ(content.str(), fig.to_string());

  const std::string bad = "/nonexistent-dir-ekfslam/sub/figure.svg";
  try {
    fig.save(bad);
    FAIL() << "save to an unwritable path did not throw";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(bad), std::string::npos) << e.what();
  }
  EXPECT_THROW(fig.save(std::filesystem::temp_directory_path().string()), std::runtime_error);  // a directory
}

TEST(SvgFigure, EqualAspectWidensTheShortRange) {
  Figure fig(800, 600);
  auto& ax = fig.axes();
  ax.set_equal_aspect();
  ax.line(std::vector<double>{0, 100}, std::vector<double>{0, 1});  // wide and flat
  const AxesLayout l = fig.layout().at(0);
  const double sx = l.width / (l.x_max - l.x_min);
  const double sy = l.height / (l.y_max - l.y_min);
  EXPECT_NEAR(sx, sy, 1e-9 * sx);
  EXPECT_NEAR(l.x_min, -4.0, 1e-9);  // x keeps its 4 % margins
  EXPECT_NEAR(l.x_max, 104.0, 1e-9);
  EXPECT_NEAR(0.5 * (l.y_min + l.y_max), 0.5, 1e-9);  // y widened around its centre
  EXPECT_GT(l.y_max - l.y_min, 50.0);
}

TEST(SvgFigure, RangesHaveSmallMarginsAndTicksFitTheAxis) {
  Figure fig(800, 600);
  fig.axes().scatter(std::vector<double>{2, 12}, std::vector<double>{-3, 7});
  const AxesLayout l = fig.layout().at(0);
  EXPECT_NEAR(l.x_min, 1.6, 1e-12);
  EXPECT_NEAR(l.x_max, 12.4, 1e-12);
  EXPECT_NEAR(l.y_min, -3.4, 1e-12);
  EXPECT_NEAR(l.y_max, 7.4, 1e-12);
  EXPECT_EQ(l.x_ticks.labels, (std::vector<std::string>{"2", "4", "6", "8", "10", "12"}));
  EXPECT_EQ(l.y_ticks.labels, (std::vector<std::string>{"-2", "0", "2", "4", "6"}));
  // Plot area inside the figure with room for the labels.
  EXPECT_GT(l.left, 20.0);
  EXPECT_LT(l.left + l.width, 800.0);
  EXPECT_LT(l.top + l.height, 600.0 - 20.0);
  // Manual limits win.
  fig.axes().set_xlim(0, 100).set_ylim(-1, 1);
  const AxesLayout m = fig.layout().at(0);
  EXPECT_EQ(m.x_min, 0.0);
  EXPECT_EQ(m.x_max, 100.0);
  EXPECT_EQ(m.y_ticks.labels.front(), "-1.0");
  EXPECT_THROW(fig.axes().set_xlim(1, 1), std::invalid_argument);
  // An empty figure still renders.
  EXPECT_NO_THROW(parse_svg(Figure().to_string()));
  // Constant data gets a non-empty range.
  Figure flat;
  flat.axes().line(std::vector<double>{0, 1, 2}, std::vector<double>{5, 5, 5});
  const AxesLayout f = flat.layout().at(0);
  EXPECT_LT(f.y_min, 5.0);
  EXPECT_GT(f.y_max, 5.0);
}

TEST(SvgFigure, StackedAxesShareXAndOnlyTheBottomShowsXTickLabels) {
  Figure fig(800, 700, 3);
  for (std::size_t i = 0; i < 3; ++i) {
    const double end = 10.0 * static_cast<double>(i + 1);
    fig.axes(i).line(std::vector<double>{0, end}, std::vector<double>{0, 1}).set_ylabel("row " + std::to_string(i));
  }
  fig.set_xlabel("t [s]");
  const auto layouts = fig.layout();
  ASSERT_EQ(layouts.size(), 3U);
  for (const auto& l : layouts) {
    EXPECT_EQ(l.x_min, layouts[0].x_min);
    EXPECT_EQ(l.x_max, layouts[0].x_max);
    EXPECT_EQ(l.left, layouts[0].left);
    EXPECT_EQ(l.width, layouts[0].width);
  }
  EXPECT_NEAR(layouts[0].x_max, 31.2, 1e-9);
  EXPECT_FALSE(layouts[0].x_tick_labels_shown);
  EXPECT_TRUE(layouts[2].x_tick_labels_shown);
  EXPECT_LT(layouts[0].top + layouts[0].height, layouts[1].top);
  EXPECT_LT(layouts[1].top + layouts[1].height, layouts[2].top);
  const XmlNode root = parse_svg(fig.to_string());
  const auto axes = find_all(root, "g", "axes");
  ASSERT_EQ(axes.size(), 3U);
  EXPECT_EQ(find_all(*axes[0], "text", "x-label").size(), 0U);
  EXPECT_EQ(find_all(*axes[2], "text", "x-label").size(), 1U);
  const std::size_t y_tick_labels0 = layouts[0].y_ticks.values.size();
  EXPECT_EQ(find_all(*axes[0], "text", "tick-label").size(), y_tick_labels0);
  EXPECT_EQ(find_all(*axes[2], "text", "tick-label").size(),
            layouts[2].y_ticks.values.size() + layouts[2].x_ticks.values.size());
  EXPECT_EQ(find_all(root, "text", "y-label").size(), 3U);
  EXPECT_THROW(fig.axes(3), std::out_of_range);
  EXPECT_THROW(Figure(800, 600, 0), std::invalid_argument);
}

TEST(SvgFigure, XTickLabelsDoNotOverlap) {
  Figure fig(300, 300);  // narrow: long labels must thin out
  fig.axes().line(std::vector<double>{123456.0, 987654.0}, std::vector<double>{0, 1});
  const AxesLayout l = fig.layout().at(0);
  ASSERT_GE(l.x_ticks.values.size(), 2U);
  const double spacing = l.to_pixel({l.x_ticks.values[1], 0}).x() - l.to_pixel({l.x_ticks.values[0], 0}).x();
  // Six 12 px digits are ~46 px wide.
  EXPECT_GT(spacing, 50.0);
}

TEST(SvgFigure, LegendGoesWhereTheDataIsNot) {
  // A dense zigzag fills the upper fifth of the plot: the legend must go below.
  Figure fig;
  auto& ax = fig.axes();
  std::vector<double> xs, ys;
  for (int i = 0; i <= 200; ++i) {
    xs.push_back(0.5 * i);
    ys.push_back(i % 2 == 0 ? 80.0 : 100.0);
  }
  ax.line(xs, ys, {.label = "high"});
  ax.scatter(std::vector<double>{0, 100}, std::vector<double>{0, 0});  // sets the y range
  const AxesLayout l = fig.layout().at(0);
  const XmlNode root = parse_svg(fig.to_string());
  const auto box = find_all(root, "rect", "legend-box");
  ASSERT_EQ(box.size(), 1U);
  EXPECT_GT(std::stod(box[0]->attr("y")), l.top + 0.5 * l.height);
  // Explicit location and no legend.
  ax.set_legend(LegendLocation::kUpperLeft);
  const XmlNode root2 = parse_svg(fig.to_string());
  const auto box2 = find_all(root2, "rect", "legend-box");
  ASSERT_EQ(box2.size(), 1U);
  EXPECT_NEAR(std::stod(box2[0]->attr("x")), l.left + 8.0, 0.01);
  ax.set_legend(LegendLocation::kNone);
  EXPECT_TRUE(find_all(parse_svg(fig.to_string()), "g", "legend").empty());
}

TEST(SvgFigure, StyleAttributesAndColourCycle) {
  Figure fig;
  auto& ax = fig.axes();
  ax.line(std::vector<double>{0, 1}, std::vector<double>{0, 1});
  ax.line(std::vector<double>{0, 1}, std::vector<double>{1, 0}, {.color = Color::from_hex("#123456"),
                                                                 .stroke_width = 3.0, .dash = "5,2",
                                                                 .opacity = 0.5});
  ax.line(std::vector<double>{0, 1}, std::vector<double>{1, 1});
  const XmlNode root = parse_svg(fig.to_string());
  const auto lines = find_all(root, "path", "line");
  ASSERT_EQ(lines.size(), 3U);
  EXPECT_EQ(lines[0]->attr("stroke"), "#1f77b4");  // tab10 blue
  EXPECT_EQ(lines[1]->attr("stroke"), "rgba(18,52,86,0.5)");  // opacity folded into the colour
  EXPECT_EQ(lines[1]->attr("stroke-width"), "3");
  EXPECT_EQ(lines[1]->attr("stroke-dasharray"), "5,2");
  EXPECT_EQ(lines[2]->attr("stroke"), "#ff7f0e");  // explicit colours do not use up the cycle
  EXPECT_EQ(ekfslam::plot::tab10(12), ekfslam::plot::tab10(2));
  EXPECT_EQ(Color::from_hex("2ca02c"), (Color{0x2c, 0xa0, 0x2c}));
  EXPECT_THROW(Color::from_hex("#12345"), std::invalid_argument);
  EXPECT_THROW(Color::from_hex("#12345g"), std::invalid_argument);
}

ekfslam::plot::MapPlotData sample_map_data(int n_path, int n_landmarks) {
  ekfslam::plot::MapPlotData data;
  data.title = "EKF-SLAM: Victoria-like loop";
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 1.0);
  for (int i = 0; i < n_path; ++i) {
    const double s = 2.0 * std::numbers::pi * i / (n_path - 1);
    const Eigen::Vector2d truth(40.0 * std::cos(s), 25.0 * std::sin(2.0 * s) + 10.0 * std::sin(s));
    data.true_path.push_back(truth);
    data.estimated_path.push_back(truth + Eigen::Vector2d(0.8 * std::sin(3 * s) + 0.05 * noise(rng),
                                                          0.6 * std::cos(5 * s) + 0.05 * noise(rng)));
  }
  for (int j = 0; j < n_landmarks; ++j) {
    const double a = 2.0 * std::numbers::pi * j / n_landmarks;
    const Eigen::Vector2d truth((45.0 + 6.0 * std::sin(3 * a)) * std::cos(a), (30.0 + 5.0 * std::cos(2 * a)) * std::sin(a));
    data.true_landmarks.push_back(truth);
    const double sxx = 0.2 + 0.5 * (1 + std::sin(a)), syy = 0.1 + 0.3 * (1 + std::cos(2 * a));
    const Eigen::Matrix2d cov = rotated_covariance(sxx, syy, a);
    data.landmark_covariances.push_back(cov);
    data.landmark_means.push_back(truth + Eigen::Vector2d(0.3 * noise(rng), 0.3 * noise(rng)));
  }
  return data;
}

TEST(Convenience, MapPlotHasPathsLandmarksAndEllipses) {
  const auto data = sample_map_data(5000, 24);
  const Figure fig = ekfslam::plot::make_map_figure(data);
  const XmlNode root = parse_svg(fig.to_string());
  EXPECT_EQ(find_all(root, "path", "line").size(), 2U);
  EXPECT_EQ(find_all(root, "path", "scatter").size(), 2U);
  EXPECT_EQ(find_all(root, "path", "ellipse").size(), 24U);
  const auto labels = find_all(root, "text", "legend-label");
  ASSERT_EQ(labels.size(), 5U);
  EXPECT_EQ(labels[0]->text, "ground truth");
  EXPECT_EQ(labels[2]->text, "3\u03c3 ellipses");
  const AxesLayout l = fig.layout().at(0);
  EXPECT_NEAR(l.width / (l.x_max - l.x_min), l.height / (l.y_max - l.y_min), 1e-9);
  EXPECT_EQ(fig.width(), 1000);
  // The legend sits right of the map, and the height was chosen so that neither range
  // needed much widening: the x range is the data's (-45.x .. 50.x) plus ~4 % margins.
  const auto box = find_all(root, "rect", "legend-box");
  ASSERT_EQ(box.size(), 1U);
  EXPECT_GT(std::stod(box[0]->attr("x")), l.left + l.width);
  EXPECT_LT(std::stod(box[0]->attr("x")) + std::stod(box[0]->attr("width")), 1000.0);
  double x_lo = 1e9, x_hi = -1e9, y_lo = 1e9, y_hi = -1e9;
  for (const auto* points : {&data.true_path, &data.estimated_path, &data.landmark_means, &data.true_landmarks}) {
    for (const auto& p : *points) {
      x_lo = std::min(x_lo, p.x());
      x_hi = std::max(x_hi, p.x());
      y_lo = std::min(y_lo, p.y());
      y_hi = std::max(y_hi, p.y());
    }
  }
  EXPECT_LT(l.x_max - l.x_min, 1.15 * (x_hi - x_lo));
  EXPECT_LT(l.y_max - l.y_min, 1.15 * (y_hi - y_lo));

  auto bad = data;
  bad.landmark_covariances.pop_back();
  EXPECT_THROW(ekfslam::plot::make_map_figure(bad), std::invalid_argument);
  // Only an estimated path: still a valid figure.
  ekfslam::plot::MapPlotData minimal;
  minimal.estimated_path = {{0, 0}, {1, 1}};
  const XmlNode r2 = parse_svg(ekfslam::plot::make_map_figure(minimal).to_string());
  EXPECT_EQ(find_all(r2, "path", "line").size(), 1U);
  EXPECT_TRUE(find_all(r2, "path", "ellipse").empty());
  const std::string path = temp_path("map.svg");
  ekfslam::plot::save_map_plot(data, path);
  EXPECT_GT(std::filesystem::file_size(path), 1000U);
}

ekfslam::plot::TimeSeriesPlotData sample_nees_data(int n, bool log_y) {
  ekfslam::plot::TimeSeriesPlotData data;
  data.title = "NEES (3 DoF) over time";
  data.x_label = "t [s]";
  data.y_label = "NEES";
  data.band_lower = 0.216;  // 95 % two-sided band of a chi-square with 3 dof
  data.band_upper = 9.348;
  data.band_label = "95% \u03c7\u00b2 band";
  data.log_y = log_y;
  std::mt19937 rng(11);
  std::chi_squared_distribution<double> chi2(3.0);
  std::vector<double> nees, drift;
  for (int i = 0; i < n; ++i) {
    data.t.push_back(0.1 * i);
    nees.push_back(chi2(rng));
    drift.push_back(chi2(rng) * (1.0 + 0.002 * i));
  }
  data.series = {{"consistent filter", nees}, {"overconfident filter", drift}};
  return data;
}

TEST(Convenience, TimeSeriesPlotHasBandAndOneLinePerSeries) {
  auto data = sample_nees_data(2000, true);
  const Figure fig = ekfslam::plot::make_time_series_figure(data);
  const XmlNode root = parse_svg(fig.to_string());
  EXPECT_EQ(find_all(root, "rect", "hband").size(), 1U);
  EXPECT_EQ(find_all(root, "path", "line").size(), 2U);
  const auto labels = find_all(root, "text", "legend-label");
  ASSERT_EQ(labels.size(), 3U);
  EXPECT_EQ(labels[0]->text, "95% \u03c7\u00b2 band");
  EXPECT_TRUE(fig.layout().at(0).log_y);
  // The band edges sit at the band values.
  const AxesLayout l = fig.layout().at(0);
  const auto band = find_all(root, "rect", "hband").at(0);
  EXPECT_NEAR(std::stod(band->attr("y")), l.to_pixel({0, 9.348}).y(), 0.006);
  EXPECT_NEAR(std::stod(band->attr("y")) + std::stod(band->attr("height")), l.to_pixel({0, 0.216}).y(), 0.012);

  data.series[1].second.pop_back();
  EXPECT_THROW(ekfslam::plot::make_time_series_figure(data), std::invalid_argument);

  // One bound only: a reference line instead of a band.
  auto one_sided = sample_nees_data(100, false);
  one_sided.band_lower = kNaN;
  const XmlNode r2 = parse_svg(ekfslam::plot::make_time_series_figure(one_sided).to_string());
  EXPECT_TRUE(find_all(r2, "rect", "hband").empty());
  EXPECT_EQ(find_all(r2, "path", "hline").size(), 1U);

  std::vector<ekfslam::plot::TimeSeriesPlotData> panels(3, sample_nees_data(300, false));
  const Figure stacked = ekfslam::plot::make_stacked_time_series_figure(panels, "errors");
  EXPECT_EQ(stacked.rows(), 3U);
  EXPECT_EQ(find_all(parse_svg(stacked.to_string()), "path", "line").size(), 6U);
}

TEST(Png, ConvertsThroughImageMagickWhenPresent) {
  if (!std::filesystem::exists("/usr/bin/convert")) GTEST_SKIP() << "no /usr/bin/convert";
  Figure fig(320, 240);
  fig.axes().line(std::vector<double>{0, 1, 2}, std::vector<double>{0, 1, 0}, {.label = "tent"});
  const std::string path = temp_path("figure.png");
  std::filesystem::remove(path);
  fig.save_png(path);
  std::ifstream in(path, std::ios::binary);
  std::vector<unsigned char> header(24);
  in.read(reinterpret_cast<char*>(header.data()), 24);
  ASSERT_TRUE(in);
  EXPECT_EQ(header[1], 'P');
  EXPECT_EQ(header[2], 'N');
  EXPECT_EQ(header[3], 'G');
  const auto be32 = [&](std::size_t at) {
    return (static_cast<unsigned>(header[at]) << 24U) | (static_cast<unsigned>(header[at + 1]) << 16U) |
           (static_cast<unsigned>(header[at + 2]) << 8U) | static_cast<unsigned>(header[at + 3]);
  };
  EXPECT_EQ(be32(16), 320U);  // IHDR width
  EXPECT_EQ(be32(20), 240U);  // IHDR height
  EXPECT_THROW(fig.save_png("/nonexistent-dir-ekfslam/figure.png"), std::runtime_error);
}

}  // namespace
