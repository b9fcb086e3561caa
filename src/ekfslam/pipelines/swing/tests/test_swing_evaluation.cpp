#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <vector>

#include "ekfslam/pipelines/swing/swing_evaluation.hpp"

namespace ekfslam::pipelines::swing {
namespace {

std::vector<io::SwingTruthSample> truth_series() {
  // 0, 100, ..., 500 deg: the first |swing| >= 360 is frame 4 (400 deg).
  std::vector<io::SwingTruthSample> truth;
  for (int frame = 0; frame < 6; ++frame) {
    truth.push_back({frame, 0.05 * frame, 100.0 * frame});
  }
  return truth;
}

TEST(SwingEvaluation, SplitsErrorsAtTheFirstLoopClosure) {
  const std::vector<int> frames{0, 1, 2, 4, 5, 9};  // frame 3 missing, 9 not in truth
  const std::vector<double> estimate{0.0, 103.0, 195.0, 401.0, 499.5, 900.0};
  const SwingErrorSummary s = evaluate_swing(frames, estimate, truth_series());
  EXPECT_EQ(s.frames, 5);
  EXPECT_EQ(s.missing_frames, 1);
  EXPECT_EQ(s.first_loop_closure_frame, 4);
  EXPECT_EQ(s.frames_before, 3);
  EXPECT_EQ(s.frames_after, 2);
  EXPECT_DOUBLE_EQ(s.max_abs_error_before_deg, 5.0);
  EXPECT_DOUBLE_EQ(s.max_abs_error_after_deg, 1.0);
  EXPECT_NEAR(s.rms_error_deg, std::sqrt((9.0 + 25.0 + 1.0 + 0.25) / 5.0), 1e-12);
  EXPECT_DOUBLE_EQ(s.final_error_deg, -0.5);
  EXPECT_FALSE(s.has_axis);
}

TEST(SwingEvaluation, NegativeTurnsAndNoClosure) {
  std::vector<io::SwingTruthSample> truth{{0, 0.0, 0.0}, {1, 0.1, -200.0}, {2, 0.2, -360.0}};
  SwingErrorSummary s = evaluate_swing({0, 1, 2}, {0.0, -202.0, -359.0}, truth);
  EXPECT_EQ(s.first_loop_closure_frame, 2);
  EXPECT_DOUBLE_EQ(s.max_abs_error_before_deg, 2.0);
  EXPECT_DOUBLE_EQ(s.max_abs_error_after_deg, 1.0);
  truth.pop_back();
  s = evaluate_swing({0, 1}, {0.5, -200.0}, truth);
  EXPECT_EQ(s.first_loop_closure_frame, -1);
  EXPECT_EQ(s.frames_after, 0);
  EXPECT_DOUBLE_EQ(s.max_abs_error_before_deg, 0.5);
}

TEST(SwingEvaluation, AxisErrors) {
  io::SwingAxis true_axis{Eigen::Vector3d(0.0, 0.0, 5.0), Eigen::Vector3d(0.0, -1.0, 0.0)};
  // 1 deg tilt, and a point 2 cm off the line plus 3 m along it.
  const double tilt = std::numbers::pi / 180.0;
  io::SwingAxis estimated{Eigen::Vector3d(0.02, -3.0, 5.0),
                          Eigen::Vector3d(std::sin(tilt), -std::cos(tilt), 0.0)};
  SwingErrorSummary s = evaluate_swing({}, {}, truth_series(), true_axis, estimated);
  EXPECT_TRUE(s.has_axis);
  EXPECT_NEAR(s.axis_error_deg, 1.0, 1e-9);
  EXPECT_NEAR(s.centre_error_m, 0.02, 1e-12);
  EXPECT_EQ(s.frames, 0);
  EXPECT_EQ(s.missing_frames, 6);
  estimated.direction = -estimated.direction;  // a flipped axis is a 179 deg error
  s = evaluate_swing({}, {}, truth_series(), true_axis, estimated);
  EXPECT_NEAR(s.axis_error_deg, 179.0, 1e-9);
}

TEST(SwingEvaluation, BadInputThrows) {
  EXPECT_THROW(evaluate_swing({0, 1}, {0.0}, truth_series()), std::invalid_argument);
  EXPECT_THROW(evaluate_swing({1, 1}, {0.0, 0.0}, truth_series()), std::invalid_argument);
  EXPECT_THROW(evaluate_swing({0}, {std::nan("")}, truth_series()), std::invalid_argument);
}

}  // namespace
}  // namespace ekfslam::pipelines::swing
