// Pinhole camera with radial-tangential distortion: Jacobians against numerical
// derivatives, distortion round trip, agreement with cv::projectPoints and
// cv::undistortPoints; stereo rectification geometry (synthetic and EuRoC).

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <opencv2/calib3d.hpp>
#include <random>
#include <stdexcept>

#include "ekfslam/core/numerical_jacobian.hpp"
#include "ekfslam/io/euroc.hpp"
#include "ekfslam/vision/evaluation/stereo_datasets.hpp"
#include "ekfslam/vision/evaluation/stereo_evaluation.hpp"
#include "ekfslam/vision/pinhole_camera.hpp"
#include "ekfslam/vision/stereo_rig.hpp"

namespace ekfslam::vision {
namespace {

// EuRoC V1_01 cam0 (sensor.yaml) with a small k3 added so every term is exercised
// (positive: a negative k3 here would fold the radial map back inside the image
// corners, where no inverse exists).
PinholeCamera distorted_camera() {
  RadTanDistortion d;
  d.k1 = -0.28340811;
  d.k2 = 0.07395907;
  d.p1 = 0.00019359;
  d.p2 = 1.76187114e-05;
  d.k3 = 0.005;
  return {458.654, 457.296, 367.215, 248.375, 752, 480, d};
}

std::vector<Eigen::Vector3d> points_in_view(const PinholeCamera& camera, int count, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.0, camera.width() - 1.0);
  std::uniform_real_distribution<double> v(0.0, camera.height() - 1.0);
  std::uniform_real_distribution<double> depth(0.5, 10.0);
  std::vector<Eigen::Vector3d> points;
  for (int i = 0; i < count; ++i) {
    const Eigen::Vector3d ray = camera.unproject({u(rng), v(rng)});
    points.push_back(ray * depth(rng));
  }
  return points;
}

TEST(PinholeCamera, ProjectionJacobiansMatchNumericalDerivatives) {
  const PinholeCamera camera = distorted_camera();
  double worst_point = 0.0;
  double worst_intrinsics = 0.0;
  for (const Eigen::Vector3d& point : points_in_view(camera, 200, 1)) {
    Eigen::Matrix<double, 2, 3> J_point;
    Eigen::Matrix<double, 2, kCameraIntrinsicsDim> J_intrinsics;
    camera.project(point, &J_point, &J_intrinsics);
    const Eigen::MatrixXd numerical_point = numerical_jacobian(
        [&](const Eigen::VectorXd& p) -> Eigen::VectorXd {
          return camera.project(Eigen::Vector3d(p));
        },
        point);
    const Eigen::MatrixXd numerical_intrinsics = numerical_jacobian(
        [&](const Eigen::VectorXd& k) -> Eigen::VectorXd {
          const RadTanDistortion d{k(4), k(5), k(6), k(7), k(8)};
          return PinholeCamera(k(0), k(1), k(2), k(3), 752, 480, d).project(point);
        },
        (Eigen::VectorXd(9) << camera.fx(), camera.fy(), camera.cx(), camera.cy(),
         camera.distortion().k1, camera.distortion().k2, camera.distortion().p1,
         camera.distortion().p2, camera.distortion().k3)
            .finished());
    worst_point = std::max(worst_point, jacobian_error(J_point, numerical_point));
    worst_intrinsics =
        std::max(worst_intrinsics, jacobian_error(J_intrinsics, numerical_intrinsics));
  }
  // Central differences with h = 1e-6: truncation ~1e-12 |f'''|, rounding ~1e-10 |f|
  // for |f| ~ 500 px; 1e-6 leaves a wide margin and still catches any wrong term.
  EXPECT_LT(worst_point, 1e-6);
  EXPECT_LT(worst_intrinsics, 1e-6);
}

TEST(PinholeCamera, DistortionJacobianMatchesNumericalDerivative) {
  const PinholeCamera camera = distorted_camera();
  std::mt19937 rng(2);
  std::uniform_real_distribution<double> coordinate(-0.8, 0.8);
  for (int i = 0; i < 100; ++i) {
    const Eigen::Vector2d x(coordinate(rng), coordinate(rng));
    Eigen::Matrix2d J;
    camera.distort(x, &J);
    const Eigen::MatrixXd numerical = numerical_jacobian(
        [&](const Eigen::VectorXd& p) -> Eigen::VectorXd {
          return camera.distort(Eigen::Vector2d(p));
        },
        x);
    EXPECT_LT(jacobian_error(J, numerical), 1e-8);
  }
}

TEST(PinholeCamera, UndistortInvertsDistortOverTheWholeImage) {
  const PinholeCamera camera = distorted_camera();
  double worst_pixel = 0.0;
  for (int v = 0; v < camera.height(); v += 8) {
    for (int u = 0; u < camera.width(); u += 8) {
      const Eigen::Vector2d pixel(u, v);
      const Eigen::Vector3d ray = camera.unproject(pixel);
      worst_pixel = std::max(worst_pixel, (camera.project(ray) - pixel).norm());
    }
  }
  // Newton converges quadratically: the corners of EuRoC's strongly distorted
  // (k1 = -0.28) image come back to machine precision.
  EXPECT_LT(worst_pixel, 1e-9);
}

TEST(PinholeCamera, AgreesWithOpenCvProjectPointsAndUndistortPoints) {
  const PinholeCamera camera = distorted_camera();
  const std::vector<Eigen::Vector3d> points = points_in_view(camera, 300, 3);
  std::vector<cv::Point3d> object;
  for (const Eigen::Vector3d& p : points) object.emplace_back(p.x(), p.y(), p.z());
  std::vector<cv::Point2d> projected;
  cv::projectPoints(object, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), camera.cv_camera_matrix(),
                    camera.cv_distortion(), projected);
  double worst_projection = 0.0;
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector2d ours = camera.project(points[i]);
    worst_projection =
        std::max(worst_projection, (ours - Eigen::Vector2d(projected[i].x, projected[i].y)).norm());
  }
  EXPECT_LT(worst_projection, 1e-9);  // the same closed form: rounding only

  std::vector<cv::Point2d> undistorted;
  cv::undistortPoints(
      projected, undistorted, camera.cv_camera_matrix(), camera.cv_distortion(), cv::noArray(),
      cv::noArray(), cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 200, 1e-15));
  double worst_undistortion = 0.0;
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3d ray = camera.unproject({projected[i].x, projected[i].y});
    worst_undistortion =
        std::max(worst_undistortion,
                 (ray.head<2>() - Eigen::Vector2d(undistorted[i].x, undistorted[i].y)).norm());
  }
  // OpenCV iterates a fixed point (slower convergence at the image corners than our
  // Newton steps); 200 iterations bring it within 1e-8 (0.005 px at f = 458).
  EXPECT_LT(worst_undistortion * camera.fx(), 5e-3);
}

TEST(PinholeCamera, RejectsInvalidParameters) {
  EXPECT_THROW(PinholeCamera(0.0, 1.0, 0.0, 0.0, 10, 10), std::invalid_argument);
  EXPECT_THROW(PinholeCamera(1.0, -1.0, 0.0, 0.0, 10, 10), std::invalid_argument);
  EXPECT_THROW(PinholeCamera(1.0, 1.0, std::nan(""), 0.0, 10, 10), std::invalid_argument);
  EXPECT_THROW(PinholeCamera(1.0, 1.0, 0.0, 0.0, 0, 10), std::invalid_argument);
  RadTanDistortion d;
  d.k2 = std::numeric_limits<double>::infinity();
  EXPECT_THROW(PinholeCamera(1.0, 1.0, 0.0, 0.0, 10, 10, d), std::invalid_argument);
  EXPECT_TRUE(std::isnan(distorted_camera().project({0.0, 0.0, -1.0}).x()));
}

// A rig like EuRoC's: distorted cameras, a small relative rotation, 11 cm baseline.
StereoRig synthetic_rig() {
  StereoRig rig;
  rig.left = distorted_camera();
  RadTanDistortion d;
  d.k1 = -0.2837;
  d.k2 = 0.0745;
  d.p1 = -0.0001;
  d.p2 = -3.6e-5;
  rig.right = PinholeCamera(457.587, 456.134, 379.999, 255.238, 752, 480, d);
  rig.R_right_left =
      Eigen::AngleAxisd(0.004, Eigen::Vector3d(0.3, 1.0, 0.2).normalized()).toRotationMatrix();
  rig.t_right_left = Eigen::Vector3d(-0.110, 0.0004, -0.0006);
  return rig;
}

TEST(StereoRectifier, RectifiedPixelsShareRowsAndGiveMetricDepth) {
  const StereoRig rig = synthetic_rig();
  const StereoRectifier rectifier(rig);
  const RectifiedStereo& rectified = rectifier.rectified();
  EXPECT_NEAR(rectified.baseline, rig.t_right_left.norm(), 1e-9);
  double worst_row = 0.0;
  double worst_depth = 0.0;
  for (const Eigen::Vector3d& p_left : points_in_view(rig.left, 300, 4)) {
    const Eigen::Vector3d p_right = rig.R_right_left * p_left + rig.t_right_left;
    if (!rig.right.contains(rig.right.project(p_right))) continue;
    const Eigen::Vector2d l = rectifier.rectify_left_pixel(rig.left.project(p_left));
    const Eigen::Vector2d r = rectifier.rectify_right_pixel(rig.right.project(p_right));
    worst_row = std::max(worst_row, std::abs(l.y() - r.y()));
    const double depth = rectified.f * rectified.baseline / (l.x() - r.x());
    const double true_depth = (rectifier.R_rect_left() * p_left).z();
    worst_depth = std::max(worst_depth, std::abs(depth - true_depth) / true_depth);
  }
  EXPECT_LT(worst_row, 1e-6);  // exact geometry: rounding and undistortion tolerance only
  EXPECT_LT(worst_depth, 1e-6);
}

TEST(StereoRectifier, PixelMappingAgreesWithOpenCvRemapMaps) {
  const StereoRig rig = synthetic_rig();
  const StereoRectifier rectifier(rig);
  // A synthetic image whose grey value encodes the raw column: after remapping, the
  // value at a rectified pixel tells which raw pixel OpenCV's map sampled.
  cv::Mat raw_columns(rig.left.height(), rig.left.width(), CV_32F);
  for (int v = 0; v < raw_columns.rows; ++v) {
    for (int u = 0; u < raw_columns.cols; ++u) raw_columns.at<float>(v, u) = static_cast<float>(u);
  }
  cv::Mat rectified_left, rectified_right;
  rectifier.rectify(raw_columns, raw_columns, rectified_left, rectified_right);
  double worst = 0.0;
  for (const Eigen::Vector2d& raw : {Eigen::Vector2d(100.0, 100.0), Eigen::Vector2d(376.0, 240.0),
                                     Eigen::Vector2d(650.0, 400.0)}) {
    const Eigen::Vector2d rect = rectifier.rectify_left_pixel(raw);
    const int u = static_cast<int>(std::lround(rect.x()));
    const int v = static_cast<int>(std::lround(rect.y()));
    // Back to raw through the exact inverse for the rounded rectified pixel.
    const Eigen::Vector3d ray((u - rectifier.rectified().cx) / rectifier.rectified().f,
                              (v - rectifier.rectified().cy) / rectifier.rectified().f, 1.0);
    const Eigen::Vector2d expected = rig.left.project(rectifier.R_rect_left().transpose() * ray);
    worst = std::max(worst,
                     std::abs(static_cast<double>(rectified_left.at<float>(v, u)) - expected.x()));
  }
  // cv::remap interpolates with 1/32-px weights (INTER_TAB_SIZE): up to 1/64 px off.
  EXPECT_LT(worst, 0.02);
}

TEST(StereoRectifier, EurocEpipolarErrorOfMatchedCornersIsBelowHalfAPixel) {
  const EurocStereoSequence euroc =
      read_euroc_stereo(shared_datasets_dir() / "euroc_V1_01_easy_micro");
  const StereoRectifier rectifier(euroc.rig);
  EXPECT_NEAR(rectifier.rectified().baseline, 0.110, 0.002);  // EuRoC's 11 cm rig
  const RectificationReport report =
      evaluate_rectification("euroc", rectifier, 5, [&euroc](std::size_t k) {
        return std::make_pair(read_gray_image(euroc.frames.at(k).left_image),
                              read_gray_image(euroc.frames.at(k).right_image));
      });
  EXPECT_GT(report.matches, 500u);
  // The target; the raw images are ~6-7 px apart in rows (cy differs by 7 px).
  EXPECT_LT(report.rms_row_error, 0.5);
  EXPECT_GT(report.rms_row_error_unrectified, 2.0);
}

}  // namespace
}  // namespace ekfslam::vision
