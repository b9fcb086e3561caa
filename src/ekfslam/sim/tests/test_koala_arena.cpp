#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "ekfslam/sim/koala_arena.hpp"
#include "ekfslam/vision/corners.hpp"

namespace ekfslam::sim {
namespace {

TEST(KoalaArena, DeterministicFromTheSeedAndClearOfThePath) {
  const KoalaArenaConfig config;
  const KoalaArena a = KoalaArena::generate(config);
  const KoalaArena b = KoalaArena::generate(config);
  ASSERT_EQ(a.boxes().size(), 7U);
  ASSERT_EQ(a.posters().size(), 12U);
  for (std::size_t i = 0; i < a.boxes().size(); ++i) {
    EXPECT_EQ(a.boxes()[i].centre, b.boxes()[i].centre);
    EXPECT_LE(a.boxes()[i].centre.cwiseAbs().maxCoeff(), config.grid_half_extent);
  }
  KoalaArenaConfig other = config;
  other.seed = 2;
  EXPECT_NE(KoalaArena::generate(other).boxes()[0].centre, a.boxes()[0].centre);
}

TEST(KoalaArena, RaysHitTheFloorGridBoxesAndWalls) {
  KoalaArenaConfig config;
  config.box_count = 0;
  KoalaArena arena = KoalaArena::generate(config);
  // Straight down onto a grid crossing: dark line; between lines: the light floor.
  auto hit = arena.cast(Eigen::Vector3d(0.2, 0.4, 1.0), Eigen::Vector3d(0, 0, -1));
  ASSERT_TRUE(hit);
  EXPECT_NEAR(hit->distance, 1.0, 1e-12);
  EXPECT_LT(hit->intensity, 60.0F);
  hit = arena.cast(Eigen::Vector3d(0.1, 0.3, 1.0), Eigen::Vector3d(0, 0, -2));
  ASSERT_TRUE(hit);
  EXPECT_GT(hit->intensity, 120.0F);
  // Horizontally at 0.3 m: the +x wall at 1.5 m; above the walls: nothing.
  hit = arena.cast(Eigen::Vector3d(0.0, 0.0, 0.3), Eigen::Vector3d(1, 0, 0));
  ASSERT_TRUE(hit);
  EXPECT_NEAR(hit->point.x(), 1.5, 1e-12);
  EXPECT_FALSE(arena.cast(Eigen::Vector3d(0.0, 0.0, 0.3), Eigen::Vector3d(1, 0, 1)));
  // A box in the way: its near face.
  config.box_count = 7;
  arena = KoalaArena::generate(config);
  const ArenaBox& box = arena.boxes().front();
  const Eigen::Vector3d origin(box.centre.x(), box.centre.y(), 2.0);
  hit = arena.cast(origin, Eigen::Vector3d(0, 0, -1));
  ASSERT_TRUE(hit);
  EXPECT_NEAR(hit->point.z(), box.size.z(), 1e-12);
}

TEST(KoalaArena, MotionRotatesThenTranslatesThroughTheWaypoints) {
  const KoalaArenaConfig config;
  const KoalaRobotConfig robot;
  const auto waypoints = default_koala_waypoints();
  const std::vector<KoalaMotion> motions =
      plan_koala_motion(config.initial_pose, waypoints, robot, 5);
  ASSERT_GT(motions.size(), 40U);
  for (const KoalaMotion& m : motions) {
    EXPECT_TRUE(m.true_arc(0) == 0.0 || m.true_arc(1) == 0.0);  // never both at once
    EXPECT_LE(m.true_arc(0), robot.translation_step + 1e-12);
    EXPECT_GT(m.duration, 0.0);
  }
  EXPECT_LT((motions.back().true_pose.head<2>() - waypoints.back()).norm(), 1e-9);
  // Encoder noise is of the configured size: 2 % of 10 cm = 2 mm per move.
  double sum_squared = 0.0;
  int translations = 0;
  for (const KoalaMotion& m : motions) {
    if (m.true_arc(0) == robot.translation_step) {
      sum_squared += std::pow((m.odometry_arc(0) - m.true_arc(0)) / m.true_arc(0), 2);
      ++translations;
    }
  }
  EXPECT_NEAR(std::sqrt(sum_squared / translations), 0.02, 0.008);
}

TEST(KoalaArena, RenderedViewsAreTexturedAndTheSurfacePointProjectsBack) {
  const KoalaArena arena = KoalaArena::generate({});
  const KoalaHeadConfig head_config;
  const vision::ActiveHead head = head_config.head();
  const vision::PinholeCamera camera = head_config.camera();
  const Eigen::Vector3d pose(-1.0, 0.0, 0.0);
  std::mt19937_64 rng(1);
  for (const vision::HeadAngles& angles : head_config.pan_positions()) {
    const vision::CameraPose world =
        world_camera_pose(pose, head.camera_pose(vision::HeadCamera::kLeft, angles));
    const cv::Mat image = render_koala_image(arena, camera, world, 1.0, 1, rng);
    ASSERT_EQ(image.cols, 640);
    const auto corners = vision::detect_shi_tomasi(image);
    EXPECT_GT(corners.size(), 50U) << "pan " << angles.pan;
    for (const Eigen::Vector2d& pixel :
         {Eigen::Vector2d(320.0, 400.0), Eigen::Vector2d(100.5, 300.25)}) {
      const auto point = koala_surface_point(arena, camera, world, pixel);
      ASSERT_TRUE(point);
      const Eigen::Vector3d in_camera = world.rotation.transpose() * (*point - world.centre);
      EXPECT_LT((camera.project(in_camera) - pixel).norm(), 1e-9);
    }
  }
}

}  // namespace
}  // namespace ekfslam::sim
