#include "ekfslam/pipelines/koala/koala_sources.hpp"

#include <fmt/format.h>

#include <chrono>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <sstream>
#include <stdexcept>

namespace ekfslam::pipelines {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::mt19937_64 view_rng(std::uint64_t seed, std::size_t step, std::size_t view, int camera) {
  std::seed_seq seq{seed, static_cast<std::uint64_t>(step), static_cast<std::uint64_t>(view),
                    static_cast<std::uint64_t>(camera), std::uint64_t{0x6b6f616c61}};
  return std::mt19937_64(seq);
}

std::vector<std::string> split_csv(const std::string& line) {
  std::vector<std::string> fields;
  std::stringstream stream(line);
  std::string field;
  while (std::getline(stream, field, ',')) fields.push_back(field);
  if (!line.empty() && line.back() == ',') fields.emplace_back();
  return fields;
}

double parse_number(const std::string& text, const fs::path& file, std::size_t line) {
  try {
    std::size_t used = 0;
    const double value = std::stod(text, &used);
    if (used != text.size() || !std::isfinite(value)) throw std::invalid_argument(text);
    return value;
  } catch (const std::exception&) {
    throw std::runtime_error(
        fmt::format("{}:{}: not a finite number: '{}'", file.string(), line, text));
  }
}

// Rows of a CSV with the expected header; each row's fields and line number.
std::vector<std::pair<std::size_t, std::vector<std::string>>> read_csv(const fs::path& file,
                                                                       const std::string& header,
                                                                       std::size_t columns) {
  std::ifstream in(file);
  if (!in) throw std::runtime_error(fmt::format("{}: cannot open", file.string()));
  std::string line;
  std::size_t number = 0;
  if (!std::getline(in, line) || line != header) {
    throw std::runtime_error(fmt::format("{}:1: expected header '{}'", file.string(), header));
  }
  ++number;
  std::vector<std::pair<std::size_t, std::vector<std::string>>> rows;
  while (std::getline(in, line)) {
    ++number;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    std::vector<std::string> fields = split_csv(line);
    if (fields.size() != columns) {
      throw std::runtime_error(fmt::format("{}:{}: expected {} fields, got {}", file.string(),
                                           number, columns, fields.size()));
    }
    rows.emplace_back(number, std::move(fields));
  }
  return rows;
}

double json_number(const json& j, const char* key, const fs::path& file) {
  if (!j.contains(key) || !j.at(key).is_number()) {
    throw std::runtime_error(fmt::format("{}: missing number '{}'", file.string(), key));
  }
  return j.at(key).get<double>();
}

}  // namespace

KoalaSimSource::KoalaSimSource(const KoalaSimConfig& config)
    : config_(config),
      arena_(sim::KoalaArena::generate([&] {
        sim::KoalaArenaConfig a = config.arena;
        a.seed = config.seed;
        return a;
      }())),
      head_(config.head.head()),
      pans_(config.head.pan_positions()),
      motions_(sim::plan_koala_motion(config.arena.initial_pose, arena_.waypoints(), config.robot,
                                      config.seed + 1000)) {
  if (config.max_steps > 0 && motions_.size() > config.max_steps) motions_.resize(config.max_steps);
}

KoalaStepInput KoalaSimSource::step(std::size_t k) {
  const auto start = std::chrono::steady_clock::now();
  const sim::KoalaMotion& motion = motions_.at(k);
  KoalaStepInput input;
  input.odometry_arc = motion.odometry_arc;
  input.duration = motion.duration;
  const vision::PinholeCamera camera = config_.head.camera();
  for (std::size_t v = 0; v < pans_.size(); ++v) {
    KoalaView view;
    view.angles = pans_[v];
    for (const int side : {0, 1}) {
      const auto which = side == 0 ? vision::HeadCamera::kLeft : vision::HeadCamera::kRight;
      std::mt19937_64 rng = view_rng(config_.seed, k, v, side);
      const vision::CameraPose pose =
          sim::world_camera_pose(motion.true_pose, head_.camera_pose(which, view.angles));
      cv::Mat image = sim::render_koala_image(arena_, camera, pose, config_.head.image_noise_sigma,
                                              config_.head.supersample, rng);
      (side == 0 ? view.left : view.right) = image;
    }
    input.views.push_back(std::move(view));
  }
  render_seconds_ +=
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return input;
}

std::optional<Eigen::Vector3d> KoalaSimSource::true_pose(std::size_t k) const {
  if (k >= motions_.size()) return std::nullopt;
  return motions_[k].true_pose;
}

std::optional<Eigen::Vector3d> KoalaSimSource::surface_point(std::size_t k, std::size_t view,
                                                             const Eigen::Vector2d& pixel) const {
  if (k >= motions_.size() || view >= pans_.size()) return std::nullopt;
  const vision::CameraPose pose = sim::world_camera_pose(
      motions_[k].true_pose, head_.camera_pose(vision::HeadCamera::kLeft, pans_[view]));
  return sim::koala_surface_point(arena_, config_.head.camera(), pose, pixel);
}

KoalaSequenceSource::Calibration KoalaSequenceSource::read_calibration(const fs::path& file) {
  std::ifstream in(file);
  if (!in) throw std::runtime_error(fmt::format("{}: cannot open", file.string()));
  json j;
  try {
    in >> j;
  } catch (const json::exception& e) {
    throw std::runtime_error(fmt::format("{}: not valid JSON: {}", file.string(), e.what()));
  }
  Calibration c;
  const int width = static_cast<int>(json_number(j, "image_width", file));
  const int height = static_cast<int>(json_number(j, "image_height", file));
  try {
    c.camera = vision::PinholeCamera(json_number(j, "fx", file), json_number(j, "fy", file),
                                     json_number(j, "cx", file), json_number(j, "cy", file), width,
                                     height);
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error(fmt::format("{}: bad intrinsics: {}", file.string(), e.what()));
  }
  if (!j.contains("head") || !j.at("head").is_object()) {
    throw std::runtime_error(fmt::format("{}: missing object 'head'", file.string()));
  }
  c.geometry = {json_number(j.at("head"), "H", file), json_number(j.at("head"), "I", file),
                json_number(j.at("head"), "c", file)};
  c.wheels = {json_number(j, "wheel_radius", file), json_number(j, "wheel_base", file)};
  if (!j.contains("initial_pose") || !j.at("initial_pose").is_array() ||
      j.at("initial_pose").size() != 3) {
    throw std::runtime_error(fmt::format("{}: 'initial_pose' must be [x, y, phi]", file.string()));
  }
  for (int i = 0; i < 3; ++i) c.initial_pose(i) = j.at("initial_pose").at(i).get<double>();
  if (j.contains("waypoints")) {
    for (const json& w : j.at("waypoints")) {
      if (!w.is_array() || w.size() != 2) {
        throw std::runtime_error(fmt::format("{}: waypoints must be [x, y] pairs", file.string()));
      }
      c.waypoints.emplace_back(w.at(0).get<double>(), w.at(1).get<double>());
    }
  }
  return c;
}

KoalaSequenceSource::KoalaSequenceSource(const fs::path& folder)
    : folder_(folder),
      calibration_(read_calibration(folder / "calibration.json")),
      initial_pose_(calibration_.initial_pose),
      waypoints_(calibration_.waypoints),
      wheels_(calibration_.wheels),
      head_(calibration_.geometry, calibration_.camera, calibration_.camera) {
  const fs::path odometry = folder / "odometry.csv";
  for (const auto& [line, f] :
       read_csv(odometry, "step,left_wheel_rad,right_wheel_rad,duration_s", 4)) {
    const double step = parse_number(f[0], odometry, line);
    if (step != static_cast<double>(moves_.size())) {
      throw std::runtime_error(fmt::format("{}:{}: steps must count 0, 1, 2, ... (expected {})",
                                           odometry.string(), line, moves_.size()));
    }
    Move move;
    move.wheel_rotations =
        Eigen::Vector2d(parse_number(f[1], odometry, line), parse_number(f[2], odometry, line));
    move.duration = parse_number(f[3], odometry, line);
    moves_.push_back(move);
  }
  if (moves_.empty()) throw std::runtime_error(fmt::format("{}: no moves", odometry.string()));
  const fs::path views = folder / "views.csv";
  for (const auto& [line, f] :
       read_csv(views, "step,view,pan,tilt,left_vergence,right_vergence,left,right", 8)) {
    const double step = parse_number(f[0], views, line);
    if (step < 0 || step >= static_cast<double>(moves_.size()) || step != std::floor(step)) {
      throw std::runtime_error(
          fmt::format("{}:{}: step {} is not in odometry.csv", views.string(), line, f[0]));
    }
    Move::View view;
    view.angles = {parse_number(f[2], views, line), parse_number(f[3], views, line),
                   parse_number(f[4], views, line), parse_number(f[5], views, line)};
    view.left = f[6];
    view.right = f[7];
    moves_[static_cast<std::size_t>(step)].views.push_back(view);
  }
  const fs::path truth = folder / "groundtruth.csv";
  if (fs::exists(truth)) {
    for (const auto& [line, f] : read_csv(truth, "step,x,y,phi", 4)) {
      if (parse_number(f[0], truth, line) != static_cast<double>(truth_.size())) {
        throw std::runtime_error(
            fmt::format("{}:{}: steps must count 0, 1, 2, ...", truth.string(), line));
      }
      truth_.emplace_back(parse_number(f[1], truth, line), parse_number(f[2], truth, line),
                          parse_number(f[3], truth, line));
    }
    if (truth_.size() != moves_.size()) {
      throw std::runtime_error(
          fmt::format("{}: {} poses for {} moves", truth.string(), truth_.size(), moves_.size()));
    }
  }
}

KoalaStepInput KoalaSequenceSource::step(std::size_t k) {
  const Move& move = moves_.at(k);
  KoalaStepInput input;
  input.odometry_arc =
      models::arc_from_wheel_rotations(move.wheel_rotations(0), move.wheel_rotations(1), wheels_);
  input.duration = move.duration;
  for (const Move::View& v : move.views) {
    KoalaView view;
    view.angles = v.angles;
    view.left = cv::imread((folder_ / v.left).string(), cv::IMREAD_GRAYSCALE);
    view.right = cv::imread((folder_ / v.right).string(), cv::IMREAD_GRAYSCALE);
    if (view.left.empty() || view.right.empty()) {
      throw std::runtime_error(fmt::format("{}: cannot read image {} or {}",
                                           (folder_ / "views.csv").string(), v.left, v.right));
    }
    input.views.push_back(std::move(view));
  }
  return input;
}

std::optional<Eigen::Vector3d> KoalaSequenceSource::true_pose(std::size_t k) const {
  if (k >= truth_.size()) return std::nullopt;
  return truth_[k];
}

void write_koala_sequence(KoalaSimSource& source, const fs::path& folder) {
  fs::create_directories(folder / "images");
  const KoalaSimConfig& config = source.config();
  const vision::PinholeCamera camera = config.head.camera();
  json calibration = {
      {"image_width", camera.width()},
      {"image_height", camera.height()},
      {"fx", camera.fx()},
      {"fy", camera.fy()},
      {"cx", camera.cx()},
      {"cy", camera.cy()},
      {"head",
       {{"H", config.head.geometry.H},
        {"I", config.head.geometry.I},
        {"c", config.head.geometry.c}}},
      {"wheel_radius", config.robot.wheels.wheel_radius},
      {"wheel_base", config.robot.wheels.wheel_base},
      {"initial_pose",
       {source.initial_pose()(0), source.initial_pose()(1), source.initial_pose()(2)}}};
  json waypoints = json::array();
  for (const Eigen::Vector2d& w : source.waypoints()) waypoints.push_back({w.x(), w.y()});
  calibration["waypoints"] = waypoints;
  std::ofstream(folder / "calibration.json") << calibration.dump(2) << "\n";
  std::ofstream odometry(folder / "odometry.csv");
  std::ofstream views(folder / "views.csv");
  std::ofstream truth(folder / "groundtruth.csv");
  if (!odometry || !views || !truth) {
    throw std::runtime_error(fmt::format("{}: cannot write the sequence", folder.string()));
  }
  odometry << "step,left_wheel_rad,right_wheel_rad,duration_s\n";
  views << "step,view,pan,tilt,left_vergence,right_vergence,left,right\n";
  truth << "step,x,y,phi\n";
  for (std::size_t k = 0; k < source.step_count(); ++k) {
    const sim::KoalaMotion& m = source.motions()[k];
    odometry << fmt::format("{},{:.17g},{:.17g},{:.17g}\n", k, m.wheel_rotations(0),
                            m.wheel_rotations(1), m.duration);
    truth << fmt::format("{},{:.17g},{:.17g},{:.17g}\n", k, m.true_pose(0), m.true_pose(1),
                         m.true_pose(2));
    const KoalaStepInput input = source.step(k);
    for (std::size_t v = 0; v < input.views.size(); ++v) {
      const std::string left = fmt::format("images/{:04d}_{}_left.png", k, v);
      const std::string right = fmt::format("images/{:04d}_{}_right.png", k, v);
      if (!cv::imwrite((folder / left).string(), input.views[v].left) ||
          !cv::imwrite((folder / right).string(), input.views[v].right)) {
        throw std::runtime_error(fmt::format("{}: cannot write images", folder.string()));
      }
      const vision::HeadAngles& a = input.views[v].angles;
      views << fmt::format("{},{},{:.17g},{:.17g},{:.17g},{:.17g},{},{}\n", k, v, a.pan, a.tilt,
                           a.left_vergence, a.right_vergence, left, right);
    }
  }
}

}  // namespace ekfslam::pipelines
