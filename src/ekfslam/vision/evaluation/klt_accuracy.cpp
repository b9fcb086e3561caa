#include "ekfslam/vision/evaluation/klt_accuracy.hpp"

#include <fmt/format.h>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <algorithm>
#include <array>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <limits>
#include <numbers>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>
#include <random>
#include <stdexcept>

namespace ekfslam::vision {
namespace {

double cpu_ms() {
  timespec now{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &now);
  return static_cast<double>(now.tv_sec) * 1e3 + static_cast<double>(now.tv_nsec) * 1e-6;
}

double keys_cubic(double x) {
  // Keys (1981) kernel, a = -0.5.
  constexpr double a = -0.5;
  x = std::abs(x);
  if (x < 1.0) return ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0;
  if (x < 2.0) return ((a * x - 5.0 * a) * x + 8.0 * a) * x - 4.0 * a;
  return 0.0;
}

double percentile(std::vector<double> values, double p) {
  if (values.empty()) return std::numeric_limits<double>::quiet_NaN();
  const auto k = static_cast<std::size_t>(std::min<double>(
      static_cast<double>(values.size() - 1), std::floor(p * static_cast<double>(values.size()))));
  std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(k), values.end());
  return values[k];
}

double median(const std::vector<double>& values) {
  if (values.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::vector<double> v = values;
  const std::size_t n = v.size();
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(n / 2), v.end());
  const double upper = v[n / 2];
  if (n % 2 == 1) return upper;
  return 0.5 *
         (upper + *std::max_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(n / 2)));
}

cv::Mat read_grey(const std::filesystem::path& path) {
  cv::Mat image = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
  if (image.empty()) {
    throw std::runtime_error(fmt::format("KLT evaluation: cannot read image {}", path.string()));
  }
  return image;
}

Eigen::Matrix3d read_homography(const std::filesystem::path& path) {
  cv::FileStorage storage(path.string(), cv::FileStorage::READ);
  if (!storage.isOpened()) {
    throw std::runtime_error(fmt::format("KLT evaluation: cannot read {}", path.string()));
  }
  cv::Mat H;
  storage["H13"] >> H;
  if (H.rows != 3 || H.cols != 3) {
    throw std::runtime_error(
        fmt::format("KLT evaluation: {} holds no 3x3 matrix H13", path.string()));
  }
  H.convertTo(H, CV_64F);
  Eigen::Matrix3d result;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) result(r, c) = H.at<double>(r, c);
  }
  return result;
}

void add_noise(cv::Mat& image, double sigma, std::mt19937& random) {
  if (!(sigma > 0.0)) return;
  std::normal_distribution<double> noise(0.0, sigma);
  for (int y = 0; y < image.rows; ++y) {
    auto* row = image.ptr<unsigned char>(y);
    for (int x = 0; x < image.cols; ++x) {
      row[x] = cv::saturate_cast<unsigned char>(row[x] + noise(random));
    }
  }
}

std::vector<cv::Point2f> shi_tomasi_points(const cv::Mat& grey, const KltAccuracyOptions& options) {
  std::vector<cv::Point2f> points;
  cv::goodFeaturesToTrack(grey, points, options.max_points, options.quality_level,
                          options.min_distance, cv::noArray(), 3, false);
  return points;
}

bool inside(const Eigen::Vector2d& p, const cv::Size& size, int margin) {
  return p.x() >= margin && p.y() >= margin && p.x() <= size.width - 1 - margin &&
         p.y() <= size.height - 1 - margin;
}

/// Figures of one tracker from its output positions and statuses.
TrackerFigures figures(const std::string& name, const std::vector<Eigen::Vector2d>& truth,
                       const std::vector<cv::Point2f>& positions, const std::vector<int>& status,
                       double elapsed_ms, std::vector<double>& errors_by_point) {
  // status: 0 kept, 1 dropped by dissimilarity, 2 other failure.
  TrackerFigures f;
  f.tracker = name;
  f.points = static_cast<int>(truth.size());
  f.cpu_ms = elapsed_ms;
  std::vector<double> errors;
  errors_by_point.assign(truth.size(), std::numeric_limits<double>::quiet_NaN());
  int gross = 0;
  for (std::size_t k = 0; k < truth.size(); ++k) {
    if (status[k] == 1) ++f.dropped_dissimilar;
    if (status[k] == 2) ++f.lost_other;
    if (status[k] != 0) continue;
    const double error = std::hypot(static_cast<double>(positions[k].x) - truth[k].x(),
                                    static_cast<double>(positions[k].y) - truth[k].y());
    errors.push_back(error);
    errors_by_point[k] = error;
    if (error > 1.0) ++gross;
  }
  f.tracked = static_cast<int>(errors.size());
  f.median_error = median(errors);
  f.p90_error = percentile(errors, 0.9);
  f.gross_share =
      errors.empty() ? 0.0 : static_cast<double>(gross) / static_cast<double>(errors.size());
  return f;
}

/// Runs the three trackers; `guesses` and `affine_guesses` may be empty.
KltScenario run_trackers(const cv::Mat& first, const cv::Mat& second,
                         const std::vector<cv::Point2f>& points,
                         const std::vector<Eigen::Vector2d>& truth,
                         const std::vector<cv::Point2f>& guesses,
                         const std::vector<Eigen::Matrix2d>& affine_guesses,
                         const KltAccuracyOptions& options) {
  KltScenario scenario;
  scenario.points = static_cast<int>(points.size());
  std::vector<std::vector<double>> errors(3);

  for (int mode = 0; mode < 2; ++mode) {
    KltOptions klt = options.klt;
    klt.affine = mode == 0;
    const KltTracker tracker(klt);
    const double start = cpu_ms();
    const KltPyramid first_pyramid = tracker.make_pyramid(first);
    const KltPyramid second_pyramid = tracker.make_pyramid(second);
    const std::vector<Track> tracks =
        tracker.track(first_pyramid, second_pyramid, points, guesses.empty() ? nullptr : &guesses,
                      affine_guesses.empty() || mode == 1 ? nullptr : &affine_guesses);
    const double elapsed = cpu_ms() - start;
    std::vector<cv::Point2f> positions;
    std::vector<int> status;
    std::vector<double> dissimilarities;
    for (const Track& t : tracks) {
      positions.push_back(t.point);
      status.push_back(t.ok() ? 0 : (t.status == TrackStatus::kDissimilar ? 1 : 2));
      if (std::isfinite(t.dissimilarity)) dissimilarities.push_back(t.dissimilarity);
    }
    scenario.trackers.push_back(figures(mode == 0 ? "affine" : "translation", truth, positions,
                                        status, elapsed, errors[mode]));
    scenario.trackers.back().median_dissimilarity = median(dissimilarities);
  }

  // OpenCV on the same points, window, levels and stopping rule.
  std::vector<cv::Point2f> next = guesses.empty() ? points : guesses;
  std::vector<unsigned char> found;
  std::vector<float> error;
  const int side = 2 * options.klt.half_window + 1;
  const double start = cpu_ms();
  cv::calcOpticalFlowPyrLK(first, second, points, next, found, error, cv::Size(side, side),
                           options.klt.pyramid_levels,
                           cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS,
                                            options.klt.max_iterations, options.klt.epsilon),
                           guesses.empty() ? 0 : cv::OPTFLOW_USE_INITIAL_FLOW);
  const double elapsed = cpu_ms() - start;
  std::vector<int> status;
  for (unsigned char f : found) status.push_back(f ? 0 : 2);
  scenario.trackers.push_back(figures("opencv", truth, next, status, elapsed, errors[2]));
  scenario.trackers.back().median_dissimilarity = std::numeric_limits<double>::quiet_NaN();

  std::vector<std::vector<double>> common(3);
  for (std::size_t k = 0; k < points.size(); ++k) {
    if (std::isnan(errors[0][k]) || std::isnan(errors[1][k]) || std::isnan(errors[2][k])) continue;
    for (int t = 0; t < 3; ++t) common[t].push_back(errors[t][k]);
  }
  scenario.common_points = static_cast<int>(common[0].size());
  for (int t = 0; t < 3; ++t) scenario.common_median_error.push_back(median(common[t]));
  return scenario;
}

}  // namespace

AffineWarp AffineWarp::about(const std::string& name, const Eigen::Vector2d& centre,
                             double rotation_deg, double scale, double shear,
                             const Eigen::Vector2d& shift) {
  const double angle = rotation_deg * std::numbers::pi / 180.0;
  Eigen::Matrix2d rotation;
  rotation << std::cos(angle), -std::sin(angle), std::sin(angle), std::cos(angle);
  Eigen::Matrix2d shear_matrix;
  shear_matrix << 1.0, shear, 0.0, 1.0;
  AffineWarp warp;
  warp.name = name;
  warp.A = scale * rotation * shear_matrix;
  warp.t = centre - warp.A * centre + shift;
  return warp;
}

cv::Mat warp_affine_exact(const cv::Mat& grey, const AffineWarp& warp) {
  if (grey.empty() || grey.type() != CV_8UC1) {
    throw std::invalid_argument("warp_affine_exact: expected a CV_8UC1 image");
  }
  const Eigen::Matrix2d A_inverse = warp.A.inverse();
  cv::Mat out(grey.size(), CV_8UC1);
  const int width = grey.cols;
  const int height = grey.rows;
  for (int y = 0; y < height; ++y) {
    auto* row = out.ptr<unsigned char>(y);
    for (int x = 0; x < width; ++x) {
      const Eigen::Vector2d source = A_inverse * (Eigen::Vector2d(x, y) - warp.t);
      const double fx = std::floor(source.x());
      const double fy = std::floor(source.y());
      const auto x0 = static_cast<int>(fx);
      const auto y0 = static_cast<int>(fy);
      std::array<double, 4> wx{};
      std::array<double, 4> wy{};
      for (int k = 0; k < 4; ++k) {
        wx[k] = keys_cubic(source.x() - (fx + k - 1));
        wy[k] = keys_cubic(source.y() - (fy + k - 1));
      }
      double value = 0.0;
      for (int j = 0; j < 4; ++j) {
        const int yy = std::clamp(y0 + j - 1, 0, height - 1);
        const auto* source_row = grey.ptr<unsigned char>(yy);
        double row_value = 0.0;
        for (int i = 0; i < 4; ++i) {
          row_value += wx[i] * source_row[std::clamp(x0 + i - 1, 0, width - 1)];
        }
        value += wy[j] * row_value;
      }
      row[x] = cv::saturate_cast<unsigned char>(value);
    }
  }
  return out;
}

KltScenario evaluate_klt_on_warp(const cv::Mat& grey, const std::string& image_name,
                                 const AffineWarp& warp, const KltAccuracyOptions& options) {
  cv::Mat source = grey;
  if (options.pre_blur_sigma > 0.0) {
    cv::GaussianBlur(grey, source, cv::Size(), options.pre_blur_sigma, options.pre_blur_sigma);
  }
  cv::Mat first = source.clone();
  cv::Mat second = warp_affine_exact(source, warp);
  std::mt19937 random(options.seed);
  add_noise(first, options.noise_sigma, random);
  add_noise(second, options.noise_sigma, random);

  std::vector<cv::Point2f> points;
  std::vector<Eigen::Vector2d> truth;
  for (const cv::Point2f& p : shi_tomasi_points(first, options)) {
    const Eigen::Vector2d moved = warp.apply(Eigen::Vector2d(p.x, p.y));
    if (!inside(Eigen::Vector2d(p.x, p.y), first.size(), options.border_margin) ||
        !inside(moved, first.size(), options.border_margin)) {
      continue;
    }
    points.push_back(p);
    truth.push_back(moved);
  }
  KltScenario scenario = run_trackers(first, second, points, truth, {}, {}, options);
  scenario.image = image_name;
  scenario.motion = warp.name;
  scenario.initialisation = "identity";
  return scenario;
}

KltScenario evaluate_klt_on_homography(const cv::Mat& first, const cv::Mat& second,
                                       const std::string& image_name, const Eigen::Matrix3d& H,
                                       double perturbation_px, bool initial_affine_from_homography,
                                       const KltAccuracyOptions& options) {
  const auto map = [&H](const Eigen::Vector2d& p) {
    const Eigen::Vector3d q = H * p.homogeneous();
    return Eigen::Vector2d(q.head<2>() / q.z());
  };
  std::mt19937 random(options.seed);
  std::uniform_real_distribution<double> offset(-perturbation_px, perturbation_px);
  std::vector<cv::Point2f> points;
  std::vector<Eigen::Vector2d> truth;
  std::vector<cv::Point2f> guesses;
  std::vector<Eigen::Matrix2d> affine_guesses;
  for (const cv::Point2f& p : shi_tomasi_points(first, options)) {
    const Eigen::Vector2d x(p.x, p.y);
    const Eigen::Vector2d moved = map(x);
    if (!inside(x, first.size(), options.border_margin) ||
        !inside(moved, second.size(), options.border_margin)) {
      continue;
    }
    points.push_back(p);
    truth.push_back(moved);
    if (perturbation_px >= 0.0) {
      guesses.emplace_back(static_cast<float>(moved.x() + offset(random)),
                           static_cast<float>(moved.y() + offset(random)));
    }
    if (initial_affine_from_homography) {
      // d(H x)/dx of the projective map at x.
      const Eigen::Vector3d q = H * x.homogeneous();
      Eigen::Matrix2d J;
      for (int r = 0; r < 2; ++r) {
        for (int c = 0; c < 2; ++c) J(r, c) = (H(r, c) * q.z() - q(r) * H(2, c)) / (q.z() * q.z());
      }
      affine_guesses.push_back(J);
    }
  }
  KltScenario scenario =
      run_trackers(first, second, points, truth, guesses, affine_guesses, options);
  scenario.image = image_name;
  scenario.motion = "ground-truth homography";
  if (perturbation_px < 0.0) {
    scenario.initialisation = "identity";
  } else {
    scenario.initialisation = fmt::format("H(x) + U(+-{:g} px){}", perturbation_px,
                                          initial_affine_from_homography ? ", A = dH/dx" : "");
  }
  return scenario;
}

KltAccuracyReport evaluate_klt_accuracy(const std::string& datasets_dir,
                                        const KltAccuracyOptions& options) {
  const std::filesystem::path root(datasets_dir);
  const std::filesystem::path samples = root / "opencv_samples";
  const std::vector<std::pair<std::string, std::filesystem::path>> images = {
      {"rubberwhale1", samples / "optical_flow" / "rubberwhale1.png"},
      {"basketball1", samples / "optical_flow" / "basketball1.png"},
      {"graf1", samples / "homography" / "graf1.png"},
      {"box_in_scene", samples / "homography" / "box_in_scene.png"},
      {"euroc_cam0_0",
       root / "euroc_V1_01_easy_micro" / "mav0" / "cam0" / "data" / "1403715273262142976.png"},
  };
  KltAccuracyReport report;
  std::vector<std::vector<double>> medians(3);
  for (const auto& [name, path] : images) {
    const cv::Mat grey = read_grey(path);
    const Eigen::Vector2d centre(0.5 * (grey.cols - 1), 0.5 * (grey.rows - 1));
    const std::vector<AffineWarp> warps = {
        AffineWarp::about("rotation 5 deg, shift (2.3, -1.7)", centre, 5.0, 1.0, 0.0, {2.3, -1.7}),
        AffineWarp::about("scale 1.08, shift (1.4, 2.2)", centre, 0.0, 1.08, 0.0, {1.4, 2.2}),
        AffineWarp::about("shear 0.08, shift (-2.1, 1.3)", centre, 0.0, 1.0, 0.08, {-2.1, 1.3}),
        AffineWarp::about("rot -7 deg, scale 0.93, shear 0.05, shift (3.2, -2.4)", centre, -7.0,
                          0.93, 0.05, {3.2, -2.4}),
    };
    for (const AffineWarp& warp : warps) {
      KltScenario scenario = evaluate_klt_on_warp(grey, name, warp, options);
      for (int t = 0; t < 3; ++t) medians[t].push_back(scenario.trackers[t].median_error);
      report.worst_synthetic_affine_median =
          std::max(report.worst_synthetic_affine_median, scenario.trackers[0].median_error);
      report.scenarios.push_back(std::move(scenario));
    }
  }
  for (int t = 0; t < 3; ++t) report.synthetic_median_of_medians.push_back(median(medians[t]));

  const cv::Mat graf1 = read_grey(samples / "homography" / "graf1.png");
  const cv::Mat graf3 = read_grey(samples / "homography" / "graf3.png");
  const Eigen::Matrix3d H = read_homography(samples / "homography" / "H1to3p.xml");
  report.scenarios.push_back(
      evaluate_klt_on_homography(graf1, graf3, "graf1->graf3", H, -1.0, false, options));
  report.scenarios.push_back(
      evaluate_klt_on_homography(graf1, graf3, "graf1->graf3", H, 3.0, false, options));
  report.scenarios.push_back(
      evaluate_klt_on_homography(graf1, graf3, "graf1->graf3", H, 3.0, true, options));
  return report;
}

std::string format_klt_accuracy(const KltAccuracyReport& report) {
  std::string out;
  out +=
      "KLT accuracy (error = distance to the true position, px; dropped = share removed by "
      "the dissimilarity check)\n";
  for (const KltScenario& s : report.scenarios) {
    out += fmt::format("  {} | {} | start {} | {} points\n", s.image, s.motion, s.initialisation,
                       s.points);
    for (std::size_t t = 0; t < s.trackers.size(); ++t) {
      const TrackerFigures& f = s.trackers[t];
      out += fmt::format(
          "    {:<11} kept {:>4}  median {:7.4f}  p90 {:8.4f}  >1px {:5.1f} %  dropped {:5.1f} %  "
          "lost {:>3}  dissimilarity {:5.3f}  common-median {:7.4f}  cpu {:6.2f} ms\n",
          f.tracker, f.tracked, f.median_error, f.p90_error, 100.0 * f.gross_share,
          100.0 * f.share_dropped(), f.lost_other, f.median_dissimilarity,
          t < s.common_median_error.size() ? s.common_median_error[t] : 0.0, f.cpu_ms);
    }
  }
  if (report.synthetic_median_of_medians.size() == 3) {
    out += fmt::format(
        "  synthetic warps, median of the per-scenario medians: affine {:.4f}  translation {:.4f}  "
        "opencv {:.4f} px; worst affine median {:.4f} px (target <= 0.05)\n",
        report.synthetic_median_of_medians[0], report.synthetic_median_of_medians[1],
        report.synthetic_median_of_medians[2], report.worst_synthetic_affine_median);
  }
  return out;
}

nlohmann::json klt_accuracy_to_json(const KltAccuracyReport& report) {
  // NaN (no track kept) becomes null.
  const auto number = [](double value) -> nlohmann::json {
    return std::isfinite(value) ? nlohmann::json(value) : nlohmann::json(nullptr);
  };
  nlohmann::json out;
  out["scenarios"] = nlohmann::json::array();
  for (const KltScenario& s : report.scenarios) {
    nlohmann::json scenario;
    scenario["image"] = s.image;
    scenario["motion"] = s.motion;
    scenario["initialisation"] = s.initialisation;
    scenario["points"] = s.points;
    scenario["common_points"] = s.common_points;
    scenario["trackers"] = nlohmann::json::array();
    for (std::size_t t = 0; t < s.trackers.size(); ++t) {
      const TrackerFigures& f = s.trackers[t];
      scenario["trackers"].push_back({
          {"tracker", f.tracker},
          {"kept", f.tracked},
          {"median_error_px", number(f.median_error)},
          {"p90_error_px", number(f.p90_error)},
          {"gross_share", f.gross_share},
          {"dropped_by_dissimilarity_share", f.share_dropped()},
          {"lost_other", f.lost_other},
          {"median_dissimilarity", number(f.median_dissimilarity)},
          {"common_median_error_px",
           number(t < s.common_median_error.size() ? s.common_median_error[t]
                                                   : std::numeric_limits<double>::quiet_NaN())},
          {"cpu_ms", f.cpu_ms},
      });
    }
    out["scenarios"].push_back(scenario);
  }
  out["synthetic_median_of_medians_px"] = nlohmann::json::array();
  for (double m : report.synthetic_median_of_medians) {
    out["synthetic_median_of_medians_px"].push_back(number(m));
  }
  out["worst_synthetic_affine_median_px"] = report.worst_synthetic_affine_median;
  return out;
}

}  // namespace ekfslam::vision
