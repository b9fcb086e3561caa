// wrap_angle: its fast path for angles already in (-pi, pi] must give the same bits as
// the remainder formula for every input, including the boundaries, signed zeros,
// huge angles, infinities and NaN.

#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <random>
#include <vector>

#include "ekfslam/core/angles.hpp"

namespace ekfslam {
namespace {

// The formula wrap_angle used before it had a fast path.
double reference_wrap_angle(double angle) {
  constexpr double kTwoPi = 2.0 * std::numbers::pi;
  double wrapped = std::remainder(angle, kTwoPi);
  if (wrapped <= -std::numbers::pi) wrapped += kTwoPi;
  return wrapped;
}

// Same bits, or both NaN (the sign and payload of a NaN are not specified).
void expect_same_bits(double angle) {
  const double expected = reference_wrap_angle(angle);
  const double actual = wrap_angle(angle);
  if (std::isnan(expected)) {
    EXPECT_TRUE(std::isnan(actual)) << "angle " << angle;
  } else {
    EXPECT_EQ(std::bit_cast<std::uint64_t>(actual), std::bit_cast<std::uint64_t>(expected))
        << "angle " << angle << ": " << actual << " vs " << expected;
  }
}

std::vector<double> around(double x, int steps) {
  std::vector<double> values{x};
  double up = x, down = x;
  for (int i = 0; i < steps; ++i) {
    up = std::nextafter(up, std::numeric_limits<double>::infinity());
    down = std::nextafter(down, -std::numeric_limits<double>::infinity());
    values.push_back(up);
    values.push_back(down);
  }
  return values;
}

TEST(WrapAngle, BitIdenticalToRemainderFormulaAtBoundaries) {
  constexpr double kPi = std::numbers::pi;
  constexpr double kInf = std::numeric_limits<double>::infinity();
  std::vector<double> angles{0.0,
                             -0.0,
                             std::numeric_limits<double>::denorm_min(),
                             -std::numeric_limits<double>::denorm_min(),
                             std::numeric_limits<double>::min(),
                             1.0,
                             -1.0,
                             1e300,
                             -1e300,
                             std::numeric_limits<double>::max(),
                             std::numeric_limits<double>::lowest(),
                             kInf,
                             -kInf,
                             std::numeric_limits<double>::quiet_NaN(),
                             -std::numeric_limits<double>::quiet_NaN()};
  for (double centre : {kPi, -kPi, 2.0 * kPi, -2.0 * kPi, 3.0 * kPi, -3.0 * kPi, 0.0, 1e6 * kPi}) {
    for (double a : around(centre, 8)) angles.push_back(a);
  }
  for (double a : angles) expect_same_bits(a);

  // The boundaries themselves: pi stays pi, -pi becomes pi, -0 stays -0.
  EXPECT_EQ(std::bit_cast<std::uint64_t>(wrap_angle(kPi)), std::bit_cast<std::uint64_t>(kPi));
  EXPECT_EQ(std::bit_cast<std::uint64_t>(wrap_angle(-kPi)), std::bit_cast<std::uint64_t>(kPi));
  EXPECT_TRUE(std::signbit(wrap_angle(-0.0)));
  EXPECT_TRUE(std::isnan(wrap_angle(std::numeric_limits<double>::quiet_NaN())));
}

TEST(WrapAngle, BitIdenticalToRemainderFormulaOnRandomAngles) {
  std::mt19937_64 rng(20261217);
  std::uniform_real_distribution<double> near_turn(-4.0 * std::numbers::pi, 4.0 * std::numbers::pi);
  std::uniform_real_distribution<double> exponent(-30.0, 30.0);
  std::uniform_int_distribution<std::uint64_t> any_bits;
  for (int i = 0; i < 200000; ++i) {
    expect_same_bits(near_turn(rng));
    const double magnitude = std::exp2(exponent(rng));
    expect_same_bits(i % 2 == 0 ? magnitude : -magnitude);
    expect_same_bits(std::bit_cast<double>(any_bits(rng)));  // any double, NaNs included
  }
}

}  // namespace
}  // namespace ekfslam
