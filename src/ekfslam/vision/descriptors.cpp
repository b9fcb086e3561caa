#include "ekfslam/vision/descriptors.hpp"

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif
// An AVX2 sample loop, chosen at run time (the build stays portable).
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#define EKFSLAM_DESCRIPTORS_AVX2 1
#else
#define EKFSLAM_DESCRIPTORS_AVX2 0
#endif

namespace ekfslam::vision {
namespace {

// Lowe's (and OpenCV's) descriptor constants.
constexpr int kCells = 4;            // d: cells per side
constexpr int kOrientationBins = 8;  // n: orientation bins per cell
constexpr int kDescriptorLength = kCells * kCells * kOrientationBins;
constexpr float kCellWidthPerSigma = 3.0f;
constexpr float kMagnitudeClip = 0.2f;
constexpr int kOrientationHistogramBins = 36;
constexpr float kOrientationSigmaPerSigma = 1.5f;
constexpr float kOrientationRadiusPerSigma = 3.0f * kOrientationSigmaPerSigma;

// The descriptor histogram: the padded (d + 2)^2 cells (rows and columns -1 .. d) of
// n orientation bins hold, per bin o, the pair (sum of the lower-bin weights of the
// samples in bin o, sum of their upper-bin weights, which belong to bin o + 1). So
// every sample adds one aligned pair per cell, and the adds of neighbouring samples
// hit either the same 8 bytes or disjoint ones, never half of a previous store (which
// defeats store-to-load forwarding).
constexpr int kCellStride = 2 * kOrientationBins;
constexpr int kHistogramLength = (kCells + 2) * (kCells + 2) * kCellStride;
// Cells (r0, c0), (r0, c0 + 1), (r0 + 1, c0), (r0 + 1, c0 + 1) from (r0, c0).
constexpr std::array<int, 4> kCellOffset{0, kCellStride, (kCells + 2) * kCellStride,
                                         (kCells + 3) * kCellStride};
constexpr float kBinsPerDegree = kOrientationBins / 360.0f;
static_assert((kOrientationBins & (kOrientationBins - 1)) == 0, "orientation bins wrap by a mask");

// The samples of one row of a descriptor's support, columns first .. last relative
// to the keypoint.
struct SampleRow {
  const float* magnitude;  // at column 0
  const float* angle_deg;
  const float* weight;  // Gaussian weights
  int first;
  int last;
  // Sample position in cell units: rbin_0 + j sin_t, cbin_0 + j cos_t.
  float rbin_0;
  float cbin_0;
  float sin_t;
  float cos_t;
  float orientation;  // degrees
  // Samples of even and odd columns go to two histograms, so that two neighbours (often
  // in the same bins) never wait on each other's adds; `first` goes to the first.
  float* histogram_of_first;
  float* histogram_of_second;
};

// Samples first + k .. last, one at a time.
[[maybe_unused]] void add_samples_scalar(const SampleRow& row, int k) {
  constexpr int d = kCells;
  constexpr int n = kOrientationBins;
  for (int j = row.first + k; j <= row.last; ++j, ++k) {
    const auto fj = static_cast<float>(j);
    float rbin = row.rbin_0 + fj * row.sin_t;
    float cbin = row.cbin_0 + fj * row.cos_t;
    // The padded histogram holds (-1, d) only; a sample outside gets weight 0.
    const bool inside = rbin > -1.0f && rbin < d && cbin > -1.0f && cbin < d;
    rbin = inside ? rbin : 0.0f;
    cbin = inside ? cbin : 0.0f;
    const float magnitude = inside ? row.magnitude[j] * row.weight[j] : 0.0f;
    // in (0, 2n): the angle difference plus one turn
    float obin = (row.angle_deg[j] - row.orientation) * kBinsPerDegree + static_cast<float>(n);
    // floor by truncation of positive values (std::floor is a call without SSE4.1);
    // rbin + 1 may round up to d + 1 just below d: clamp.
    const int r0 = std::min(static_cast<int>(rbin + 1.0f), d) - 1;
    const int c0 = std::min(static_cast<int>(cbin + 1.0f), d) - 1;
    const int o_turn = static_cast<int>(obin);
    rbin -= static_cast<float>(r0);
    cbin -= static_cast<float>(c0);
    obin -= static_cast<float>(o_turn);
    const int o0 = o_turn & (n - 1);
    const float v_r1 = magnitude * rbin;
    const float v_r0 = magnitude - v_r1;
    const float v_rc11 = v_r1 * cbin;
    const float v_rc10 = v_r1 - v_rc11;
    const float v_rc01 = v_r0 * cbin;
    const float v_rc00 = v_r0 - v_rc01;
    const std::array<float, 4> spatial{v_rc00, v_rc01, v_rc10, v_rc11};
    float* const histogram = (k & 1) == 0 ? row.histogram_of_first : row.histogram_of_second;
    float* const bins_0 = histogram + ((r0 + 1) * (d + 2) + c0 + 1) * kCellStride + 2 * o0;
    for (std::size_t q = 0; q < 4; ++q) {
      float* const bins = bins_0 + kCellOffset[q];
      const float upper = spatial[q] * obin;
      bins[0] += spatial[q] - upper;
      bins[1] += upper;
    }
  }
}

#if defined(__SSE2__)

// Adds the bin pairs of two samples (the low and high halves of `pairs`) at `a` and
// `b`, which lie in different histograms.
inline void add_pairs_sse2(float* a, float* b, __m128 pairs) {
  __m128 bins = _mm_loadl_pi(_mm_setzero_ps(), reinterpret_cast<const __m64*>(a));
  bins = _mm_add_ps(_mm_loadh_pi(bins, reinterpret_cast<const __m64*>(b)), pairs);
  _mm_storel_pi(reinterpret_cast<__m64*>(a), bins);
  _mm_storeh_pi(reinterpret_cast<__m64*>(b), bins);
}

// Four samples at a time, the same arithmetic as add_samples_scalar. The last group
// runs past `last` by up to 3 columns (masked out): see describe().
void add_samples_sse2(const SampleRow& row) {
  constexpr int d = kCells;
  constexpr int n = kOrientationBins;
  const __m128 minus_one = _mm_set1_ps(-1.0f);
  const __m128 cells = _mm_set1_ps(static_cast<float>(d));
  const __m128 one = _mm_set1_ps(1.0f);
  const __m128i last_cell = _mm_set1_epi32(d);
  const __m128i one_i = _mm_set1_epi32(1);
  const __m128i bin_mask = _mm_set1_epi32(n - 1);
  const __m128 turn = _mm_set1_ps(static_cast<float>(n));
  const __m128 v_orientation = _mm_set1_ps(row.orientation);
  const __m128 v_bins_per_degree = _mm_set1_ps(kBinsPerDegree);
  const __m128 v_sin = _mm_set1_ps(row.sin_t);
  const __m128 v_cos = _mm_set1_ps(row.cos_t);
  const __m128 v_rbin_0 = _mm_set1_ps(row.rbin_0);
  const __m128 v_cbin_0 = _mm_set1_ps(row.cbin_0);
  const __m128 v_last = _mm_set1_ps(static_cast<float>(row.last) + 0.5f);
  // min for 32-bit ints in SSE2 (pminsd is SSE4.1)
  const auto min_epi32 = [](__m128i a, __m128i b) {
    const __m128i a_greater = _mm_cmpgt_epi32(a, b);
    return _mm_or_si128(_mm_and_si128(a_greater, b), _mm_andnot_si128(a_greater, a));
  };
  for (int j = row.first; j <= row.last; j += 4) {
    const __m128 fj = _mm_cvtepi32_ps(_mm_setr_epi32(j, j + 1, j + 2, j + 3));
    __m128 rbin = _mm_add_ps(v_rbin_0, _mm_mul_ps(fj, v_sin));
    __m128 cbin = _mm_add_ps(v_cbin_0, _mm_mul_ps(fj, v_cos));
    const __m128 inside =
        _mm_and_ps(_mm_and_ps(_mm_and_ps(_mm_cmpgt_ps(rbin, minus_one), _mm_cmplt_ps(rbin, cells)),
                              _mm_and_ps(_mm_cmpgt_ps(cbin, minus_one), _mm_cmplt_ps(cbin, cells))),
                   _mm_cmplt_ps(fj, v_last));
    rbin = _mm_and_ps(rbin, inside);
    cbin = _mm_and_ps(cbin, inside);
    const __m128 magnitude = _mm_and_ps(
        _mm_mul_ps(_mm_loadu_ps(row.magnitude + j), _mm_loadu_ps(row.weight + j)), inside);
    __m128 obin = _mm_add_ps(
        _mm_mul_ps(_mm_sub_ps(_mm_loadu_ps(row.angle_deg + j), v_orientation), v_bins_per_degree),
        turn);
    const __m128i r0 =
        _mm_sub_epi32(min_epi32(_mm_cvttps_epi32(_mm_add_ps(rbin, one)), last_cell), one_i);
    const __m128i c0 =
        _mm_sub_epi32(min_epi32(_mm_cvttps_epi32(_mm_add_ps(cbin, one)), last_cell), one_i);
    const __m128i o_turn = _mm_cvttps_epi32(obin);
    rbin = _mm_sub_ps(rbin, _mm_cvtepi32_ps(r0));
    cbin = _mm_sub_ps(cbin, _mm_cvtepi32_ps(c0));
    obin = _mm_sub_ps(obin, _mm_cvtepi32_ps(o_turn));
    const __m128i o0 = _mm_and_si128(o_turn, bin_mask);
    // index = ((r0 + 1) (d + 2) + c0 + 1) 2 n + 2 o0, with small constant factors
    const __m128i cell = _mm_add_epi32(
        _mm_add_epi32(_mm_mullo_epi16(_mm_add_epi32(r0, one_i), _mm_set1_epi32(d + 2)), c0), one_i);
    alignas(16) std::array<int, 4> index;
    _mm_store_si128(
        reinterpret_cast<__m128i*>(index.data()),
        _mm_add_epi32(_mm_mullo_epi16(cell, _mm_set1_epi32(kCellStride)), _mm_add_epi32(o0, o0)));
    const __m128 v_r1 = _mm_mul_ps(magnitude, rbin);
    const __m128 v_r0 = _mm_sub_ps(magnitude, v_r1);
    const __m128 v_rc11 = _mm_mul_ps(v_r1, cbin);
    const __m128 v_rc10 = _mm_sub_ps(v_r1, v_rc11);
    const __m128 v_rc01 = _mm_mul_ps(v_r0, cbin);
    const __m128 v_rc00 = _mm_sub_ps(v_r0, v_rc01);
    const __m128 spatial[4] = {v_rc00, v_rc01, v_rc10, v_rc11};
    // (lower, upper) bin weights of cell q: samples 0, 1 and samples 2, 3
    __m128 pairs_01[4];
    __m128 pairs_23[4];
    for (std::size_t q = 0; q < 4; ++q) {
      const __m128 upper = _mm_mul_ps(spatial[q], obin);
      const __m128 lower = _mm_sub_ps(spatial[q], upper);
      pairs_01[q] = _mm_unpacklo_ps(lower, upper);
      pairs_23[q] = _mm_unpackhi_ps(lower, upper);
    }
    float* const bins_0 = row.histogram_of_first + index[0];
    float* const bins_1 = row.histogram_of_second + index[1];
    for (std::size_t q = 0; q < 4; ++q) {
      add_pairs_sse2(bins_0 + kCellOffset[q], bins_1 + kCellOffset[q], pairs_01[q]);
    }
    if (j + 2 > row.last) break;  // lanes 2 and 3 past `last` would only add zeros
    float* const bins_2 = row.histogram_of_first + index[2];
    float* const bins_3 = row.histogram_of_second + index[3];
    for (std::size_t q = 0; q < 4; ++q) {
      add_pairs_sse2(bins_2 + kCellOffset[q], bins_3 + kCellOffset[q], pairs_23[q]);
    }
  }
}

#endif  // __SSE2__

#if EKFSLAM_DESCRIPTORS_AVX2

__attribute__((target("avx2"))) inline void add_pairs_avx2(float* a, float* b, __m128 pairs) {
  __m128 bins = _mm_loadl_pi(_mm_setzero_ps(), reinterpret_cast<const __m64*>(a));
  bins = _mm_add_ps(_mm_loadh_pi(bins, reinterpret_cast<const __m64*>(b)), pairs);
  _mm_storel_pi(reinterpret_cast<__m64*>(a), bins);
  _mm_storeh_pi(reinterpret_cast<__m64*>(b), bins);
}

// add_samples_sse2 eight samples at a time (no FMA: the same roundings, the same
// order of the adds into each bin, so the same descriptors). The last group runs past
// `last` by up to 7 columns (masked out).
__attribute__((target("avx2"))) void add_samples_avx2(const SampleRow& row) {
  constexpr int d = kCells;
  constexpr int n = kOrientationBins;
  const __m256 minus_one = _mm256_set1_ps(-1.0f);
  const __m256 cells = _mm256_set1_ps(static_cast<float>(d));
  const __m256 one = _mm256_set1_ps(1.0f);
  const __m256i last_cell = _mm256_set1_epi32(d);
  const __m256i one_i = _mm256_set1_epi32(1);
  const __m256i bin_mask = _mm256_set1_epi32(n - 1);
  const __m256 turn = _mm256_set1_ps(static_cast<float>(n));
  const __m256 v_orientation = _mm256_set1_ps(row.orientation);
  const __m256 v_bins_per_degree = _mm256_set1_ps(kBinsPerDegree);
  const __m256 v_sin = _mm256_set1_ps(row.sin_t);
  const __m256 v_cos = _mm256_set1_ps(row.cos_t);
  const __m256 v_rbin_0 = _mm256_set1_ps(row.rbin_0);
  const __m256 v_cbin_0 = _mm256_set1_ps(row.cbin_0);
  const __m256 v_last = _mm256_set1_ps(static_cast<float>(row.last) + 0.5f);
  const __m256i lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  for (int j = row.first; j <= row.last; j += 8) {
    const __m256 fj = _mm256_cvtepi32_ps(_mm256_add_epi32(_mm256_set1_epi32(j), lanes));
    __m256 rbin = _mm256_add_ps(v_rbin_0, _mm256_mul_ps(fj, v_sin));
    __m256 cbin = _mm256_add_ps(v_cbin_0, _mm256_mul_ps(fj, v_cos));
    const __m256 inside =
        _mm256_and_ps(_mm256_and_ps(_mm256_and_ps(_mm256_cmp_ps(rbin, minus_one, _CMP_GT_OS),
                                                  _mm256_cmp_ps(rbin, cells, _CMP_LT_OS)),
                                    _mm256_and_ps(_mm256_cmp_ps(cbin, minus_one, _CMP_GT_OS),
                                                  _mm256_cmp_ps(cbin, cells, _CMP_LT_OS))),
                      _mm256_cmp_ps(fj, v_last, _CMP_LT_OS));
    rbin = _mm256_and_ps(rbin, inside);
    cbin = _mm256_and_ps(cbin, inside);
    const __m256 magnitude = _mm256_and_ps(
        _mm256_mul_ps(_mm256_loadu_ps(row.magnitude + j), _mm256_loadu_ps(row.weight + j)), inside);
    __m256 obin = _mm256_add_ps(
        _mm256_mul_ps(_mm256_sub_ps(_mm256_loadu_ps(row.angle_deg + j), v_orientation),
                      v_bins_per_degree),
        turn);
    const __m256i r0 = _mm256_sub_epi32(
        _mm256_min_epi32(_mm256_cvttps_epi32(_mm256_add_ps(rbin, one)), last_cell), one_i);
    const __m256i c0 = _mm256_sub_epi32(
        _mm256_min_epi32(_mm256_cvttps_epi32(_mm256_add_ps(cbin, one)), last_cell), one_i);
    const __m256i o_turn = _mm256_cvttps_epi32(obin);
    rbin = _mm256_sub_ps(rbin, _mm256_cvtepi32_ps(r0));
    cbin = _mm256_sub_ps(cbin, _mm256_cvtepi32_ps(c0));
    obin = _mm256_sub_ps(obin, _mm256_cvtepi32_ps(o_turn));
    const __m256i o0 = _mm256_and_si256(o_turn, bin_mask);
    const __m256i cell = _mm256_add_epi32(
        _mm256_add_epi32(_mm256_mullo_epi16(_mm256_add_epi32(r0, one_i), _mm256_set1_epi32(d + 2)),
                         c0),
        one_i);
    alignas(32) std::array<int, 8> index;
    _mm256_store_si256(reinterpret_cast<__m256i*>(index.data()),
                       _mm256_add_epi32(_mm256_mullo_epi16(cell, _mm256_set1_epi32(kCellStride)),
                                        _mm256_add_epi32(o0, o0)));
    const __m256 v_r1 = _mm256_mul_ps(magnitude, rbin);
    const __m256 v_r0 = _mm256_sub_ps(magnitude, v_r1);
    const __m256 v_rc11 = _mm256_mul_ps(v_r1, cbin);
    const __m256 v_rc10 = _mm256_sub_ps(v_r1, v_rc11);
    const __m256 v_rc01 = _mm256_mul_ps(v_r0, cbin);
    const __m256 v_rc00 = _mm256_sub_ps(v_r0, v_rc01);
    const __m256 spatial[4] = {v_rc00, v_rc01, v_rc10, v_rc11};
    // (lower, upper) bin weights of cell q for samples (0, 1), (2, 3), (4, 5), (6, 7)
    __m128 pairs[4][4];
    for (std::size_t q = 0; q < 4; ++q) {
      const __m256 upper = _mm256_mul_ps(spatial[q], obin);
      const __m256 lower = _mm256_sub_ps(spatial[q], upper);
      const __m256 low = _mm256_unpacklo_ps(lower, upper);   // samples 0, 1 | 4, 5
      const __m256 high = _mm256_unpackhi_ps(lower, upper);  // samples 2, 3 | 6, 7
      pairs[0][q] = _mm256_castps256_ps128(low);
      pairs[1][q] = _mm256_castps256_ps128(high);
      pairs[2][q] = _mm256_extractf128_ps(low, 1);
      pairs[3][q] = _mm256_extractf128_ps(high, 1);
    }
    // Pairs of lanes wholly past `last` would only add zeros.
    const auto pairs_used = static_cast<std::size_t>(std::min(4, (row.last - j) / 2 + 1));
    for (std::size_t p = 0; p < pairs_used; ++p) {
      float* const bins_a = row.histogram_of_first + index[2 * p];
      float* const bins_b = row.histogram_of_second + index[2 * p + 1];
      for (std::size_t q = 0; q < 4; ++q) {
        add_pairs_avx2(bins_a + kCellOffset[q], bins_b + kCellOffset[q], pairs[p][q]);
      }
    }
  }
}

// The orientation histogram's bins and weighted magnitudes of eight pixels of a row
// (the same arithmetic as dominant_orientation's scalar loop). Reads 8 floats at each
// pointer.
__attribute__((target("avx2"))) void orientation_samples_avx2(const float* magnitude,
                                                              const float* angle_deg,
                                                              const float* weight, int* bins,
                                                              float* weighted) {
  constexpr int n = kOrientationHistogramBins;
  const __m256 bins_per_degree = _mm256_set1_ps(n / 360.0f);
  __m256i bin = _mm256_cvttps_epi32(_mm256_add_ps(
      _mm256_mul_ps(bins_per_degree, _mm256_loadu_ps(angle_deg)), _mm256_set1_ps(0.5f)));
  // bin >= n: bin - n
  const __m256i turn = _mm256_set1_epi32(n);
  bin = _mm256_sub_epi32(bin, _mm256_andnot_si256(_mm256_cmpgt_epi32(turn, bin), turn));
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(bins), bin);
  _mm256_storeu_ps(weighted, _mm256_mul_ps(_mm256_loadu_ps(weight), _mm256_loadu_ps(magnitude)));
}

// Central differences of one row of the smoothed image (y pointing up: up - down) as
// magnitude and angle in degrees, [0, 360] (360 only just below the x axis, as
// cv::cartToPolar). One pass instead of two cv::Sobel and cv::cartToPolar, with the
// same arithmetic as OpenCV's AVX2 code: magnitude sqrt(fma(dx, dx, dy dy)),
// fastAtan2's polynomial (~0.01 degree) with FMA. Columns 0 and cols - 1 (zero dx
// under OpenCV's reflect-101 border) in scalar code; cols >= 10.
__attribute__((target("avx2,fma"))) void gradient_polar_row_avx2(const float* up, const float* row,
                                                                 const float* down, int cols,
                                                                 float* magnitude,
                                                                 float* angle_deg) {
  // OpenCV's fastAtan2 coefficients (degrees).
  constexpr auto to_degrees = static_cast<float>(180.0 / std::numbers::pi);
  const __m256 p1 = _mm256_set1_ps(0.9997878412794807f * to_degrees);
  const __m256 p3 = _mm256_set1_ps(-0.3258083974640975f * to_degrees);
  const __m256 p5 = _mm256_set1_ps(0.1555786518463281f * to_degrees);
  const __m256 p7 = _mm256_set1_ps(-0.04432655554792128f * to_degrees);
  const __m256 eps = _mm256_set1_ps(static_cast<float>(std::numeric_limits<double>::epsilon()));
  const __m256 abs_mask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff));
  const __m256 zero = _mm256_setzero_ps();
  const __m256 deg_90 = _mm256_set1_ps(90.0f);
  const __m256 deg_180 = _mm256_set1_ps(180.0f);
  const __m256 deg_360 = _mm256_set1_ps(360.0f);
  const auto polar = [&](__m256 dx, __m256 dy, float* m, float* a)
      __attribute__((target("avx2,fma"))) {
    _mm256_storeu_ps(m, _mm256_sqrt_ps(_mm256_fmadd_ps(dx, dx, _mm256_mul_ps(dy, dy))));
    const __m256 ax = _mm256_and_ps(dx, abs_mask);
    const __m256 ay = _mm256_and_ps(dy, abs_mask);
    const __m256 c =
        _mm256_div_ps(_mm256_min_ps(ax, ay), _mm256_add_ps(_mm256_max_ps(ax, ay), eps));
    const __m256 cc = _mm256_mul_ps(c, c);
    __m256 angle = _mm256_mul_ps(
        _mm256_fmadd_ps(_mm256_fmadd_ps(_mm256_fmadd_ps(cc, p7, p5), cc, p3), cc, p1), c);
    angle =
        _mm256_blendv_ps(_mm256_sub_ps(deg_90, angle), angle, _mm256_cmp_ps(ax, ay, _CMP_GE_OQ));
    angle =
        _mm256_blendv_ps(angle, _mm256_sub_ps(deg_180, angle), _mm256_cmp_ps(dx, zero, _CMP_LT_OQ));
    angle =
        _mm256_blendv_ps(angle, _mm256_sub_ps(deg_360, angle), _mm256_cmp_ps(dy, zero, _CMP_LT_OQ));
    _mm256_storeu_ps(a, angle);
  };
  // Columns 1 .. cols - 2, the last group moved back to end at cols - 2.
  for (int x = 1;; x += 8) {
    x = std::min(x, cols - 9);
    polar(_mm256_sub_ps(_mm256_loadu_ps(row + x + 1), _mm256_loadu_ps(row + x - 1)),
          _mm256_sub_ps(_mm256_loadu_ps(up + x), _mm256_loadu_ps(down + x)), magnitude + x,
          angle_deg + x);
    if (x == cols - 9) break;
  }
  for (const int x : {0, cols - 1}) {
    // dx = 0: the angle is 90 or 270 degrees, or 0 where dy is 0 too.
    const float dy = up[x] - down[x];
    magnitude[x] = std::sqrt(dy * dy);
    angle_deg[x] = dy > 0.0f ? 90.0f : dy < 0.0f ? 270.0f : 0.0f;
  }
}

#endif  // EKFSLAM_DESCRIPTORS_AVX2

}  // namespace

SiftDescriptorExtractor::SiftDescriptorExtractor(const SiftDescriptorOptions& options)
    : options_(options) {
#if EKFSLAM_DESCRIPTORS_AVX2
  use_avx2_ = options_.allow_avx2 && __builtin_cpu_supports("avx2");
#endif
  if (!(options_.scale > 0.0) || !std::isfinite(options_.scale) || options_.scale > 64.0) {
    throw std::invalid_argument("SiftDescriptorExtractor: scale must be in (0, 64] px");
  }
  const auto sigma = static_cast<float>(options_.scale);
  const float cell_width = kCellWidthPerSigma * sigma;
  // The circle that holds the (d+1)-cell square at any rotation (OpenCV's radius).
  descriptor_radius_ = static_cast<int>(
      std::lround(cell_width * std::numbers::sqrt2_v<float> * (kCells + 1) * 0.5f));
  orientation_radius_ = static_cast<int>(std::lround(kOrientationRadiusPerSigma * sigma));

  // Weights depend on the distance from the centre only: tabulate by i^2 + j^2.
  // Descriptor: Gaussian of sigma = d/2 cells; orientation: of sigma = 1.5 scale.
  const float descriptor_exp_scale = -1.0f / (kCells * kCells * 0.5f * cell_width * cell_width);
  // Descriptor weights as a (2R+1)^2 table, contiguous along rows for the sample loop.
  const int descriptor_side = 2 * descriptor_radius_ + 1;
  // Padded by a group of eight samples: describe()'s vector loops read past the last row.
  descriptor_weight_.assign(static_cast<std::size_t>(descriptor_side * descriptor_side + 8), 0.0f);
  for (int i = -descriptor_radius_; i <= descriptor_radius_; ++i) {
    for (int j = -descriptor_radius_; j <= descriptor_radius_; ++j) {
      descriptor_weight_[static_cast<std::size_t>((i + descriptor_radius_) * descriptor_side + j +
                                                  descriptor_radius_)] =
          std::exp(static_cast<float>(i * i + j * j) * descriptor_exp_scale);
    }
  }
  const float orientation_sigma = kOrientationSigmaPerSigma * sigma;
  const float orientation_exp_scale = -1.0f / (2.0f * orientation_sigma * orientation_sigma);
  // As a (2R+1)^2 table like the descriptor's, padded by a group of eight pixels.
  const int orientation_side = 2 * orientation_radius_ + 1;
  orientation_weight_.assign(static_cast<std::size_t>(orientation_side * orientation_side + 8),
                             0.0f);
  for (int i = -orientation_radius_; i <= orientation_radius_; ++i) {
    for (int j = -orientation_radius_; j <= orientation_radius_; ++j) {
      orientation_weight_[static_cast<std::size_t>((i + orientation_radius_) * orientation_side +
                                                   j + orientation_radius_)] =
          std::exp(static_cast<float>(i * i + j * j) * orientation_exp_scale);
    }
  }
}

cv::KeyPoint SiftDescriptorExtractor::keypoint(const cv::Point2f& point, float angle_deg) const {
  cv::KeyPoint kp(point, static_cast<float>(2.0 * options_.scale), angle_deg);
  kp.octave = 0;
  return kp;
}

void SiftDescriptorExtractor::prepare(const cv::Mat& grey) {
  if (grey.empty() || grey.type() != CV_8UC1) {
    throw std::invalid_argument("SiftDescriptorExtractor: expected a non-empty CV_8UC1 image");
  }
  cv::Mat grey_float;
  grey.convertTo(grey_float, CV_32F);
  const double blur = std::sqrt(std::max(
      options_.scale * options_.scale - options_.assumed_camera_blur * options_.assumed_camera_blur,
      0.01));
  cv::GaussianBlur(grey_float, smoothed_, cv::Size(), blur, blur);
  // Central differences, y pointing up (OpenCV's SIFT convention).
#if EKFSLAM_DESCRIPTORS_AVX2
  if (use_avx2_ && smoothed_.cols >= 10 && smoothed_.rows >= 2) {
    magnitude_.create(smoothed_.size(), CV_32F);
    angle_deg_.create(smoothed_.size(), CV_32F);
    const int rows = smoothed_.rows;
    for (int y = 0; y < rows; ++y) {
      // OpenCV's default border, reflect-101: row -1 is row 1, row `rows` is rows - 2.
      gradient_polar_row_avx2(smoothed_.ptr<float>(y == 0 ? 1 : y - 1), smoothed_.ptr<float>(y),
                              smoothed_.ptr<float>(y == rows - 1 ? rows - 2 : y + 1),
                              smoothed_.cols, magnitude_.ptr<float>(y), angle_deg_.ptr<float>(y));
    }
    CV_Assert(magnitude_.isContinuous() && angle_deg_.isContinuous());
    return;
  }
#endif
  cv::Mat dx;
  cv::Mat dy;
  cv::Sobel(smoothed_, dx, CV_32F, 1, 0, 1);
  cv::Sobel(smoothed_, dy, CV_32F, 0, 1, 1, -1.0);
  cv::cartToPolar(dx, dy, magnitude_, angle_deg_, true);
  // describe() reads a few floats past a row's end into the next row.
  CV_Assert(magnitude_.isContinuous() && angle_deg_.isContinuous());
}

float SiftDescriptorExtractor::dominant_orientation(int x, int y) const {
  constexpr int n = kOrientationHistogramBins;
  std::array<float, n + 4> raw{};  // two guard bins each side for the smoothing
  float* histogram = raw.data() + 2;
  // Neighbouring pixels mostly fall into one bin: alternate columns add into two
  // histograms so that consecutive updates do not wait on each other.
  std::array<std::array<float, n>, 2> partial{};
  const int radius = orientation_radius_;
  // Skip the outermost pixels, whose central differences read outside the image.
  const int i_begin = std::max(-radius, 1 - y);
  const int i_end = std::min(radius, magnitude_.rows - 2 - y);
  const int j_begin = std::max(-radius, 1 - x);
  const int j_end = std::min(radius, magnitude_.cols - 2 - x);
  constexpr float bins_per_degree = n / 360.0f;
#if EKFSLAM_DESCRIPTORS_AVX2
  // Reads up to 7 floats past a row's last pixel, as describe() does.
  const bool avx2 = use_avx2_ && magnitude_.cols >= 8;
#endif
  for (int i = i_begin; i <= i_end; ++i) {
    const float* magnitude_row = magnitude_.ptr<float>(y + i) + x;
    const float* angle_row = angle_deg_.ptr<float>(y + i) + x;
    const float* weight_row = orientation_weight_.data() + (i + radius) * (2 * radius + 1) + radius;
    int j = j_begin;
#if EKFSLAM_DESCRIPTORS_AVX2
    if (avx2) {
      // Bins and weights eight at a time; the adds stay scalar (a scatter).
      for (; j <= j_end; j += 8) {
        alignas(32) std::array<int, 8> bins;
        alignas(32) std::array<float, 8> weighted;
        orientation_samples_avx2(magnitude_row + j, angle_row + j, weight_row + j, bins.data(),
                                 weighted.data());
        const int lanes = std::min(8, j_end - j + 1);
        for (int lane = 0; lane < lanes; ++lane) {
          partial[(j + lane) & 1][bins[lane]] += weighted[lane];
        }
      }
    }
#endif
    for (; j <= j_end; ++j) {
      // Round half up by truncation: angles are in [0, 360).
      int bin = static_cast<int>(bins_per_degree * angle_row[j] + 0.5f);
      if (bin >= n) bin -= n;
      partial[j & 1][bin] += weight_row[j] * magnitude_row[j];
    }
  }
  for (int k = 0; k < n; ++k) histogram[k] = partial[0][k] + partial[1][k];
  histogram[-1] = histogram[n - 1];
  histogram[-2] = histogram[n - 2];
  histogram[n] = histogram[0];
  histogram[n + 1] = histogram[1];
  std::array<float, n> smoothed{};
  for (int k = 0; k < n; ++k) {
    smoothed[k] = (histogram[k - 2] + histogram[k + 2]) * (1.0f / 16.0f) +
                  (histogram[k - 1] + histogram[k + 1]) * (4.0f / 16.0f) +
                  histogram[k] * (6.0f / 16.0f);
  }
  const int peak =
      static_cast<int>(std::max_element(smoothed.begin(), smoothed.end()) - smoothed.begin());
  const float left = smoothed[(peak + n - 1) % n];
  const float right = smoothed[(peak + 1) % n];
  const float curvature = left - 2.0f * smoothed[peak] + right;
  float bin = static_cast<float>(peak);
  if (curvature < 0.0f) bin += 0.5f * (left - right) / curvature;
  if (bin < 0.0f) bin += n;
  if (bin >= n) bin -= n;
  float angle = 360.0f - (360.0f / n) * bin;
  if (angle >= 360.0f - std::numeric_limits<float>::epsilon() * 360.0f) angle = 0.0f;
  return angle;
}

void SiftDescriptorExtractor::describe(int x, int y, float angle_deg, float* out) const {
  constexpr int d = kCells;
  constexpr int n = kOrientationBins;
  // OpenCV rotates the sampling grid by 360 - KeyPoint::angle.
  float orientation = 360.0f - angle_deg;
  if (std::abs(orientation - 360.0f) < std::numeric_limits<float>::epsilon()) orientation = 0.0f;
  const float cell_width = kCellWidthPerSigma * static_cast<float>(options_.scale);
  const float radians = orientation * std::numbers::pi_v<float> / 180.0f;
  const float cos_t = std::cos(radians) / cell_width;
  const float sin_t = std::sin(radians) / cell_width;
  const float inverse_sin = std::abs(sin_t) < 1e-12f ? 0.0f : 1.0f / sin_t;
  const float inverse_cos = std::abs(cos_t) < 1e-12f ? 0.0f : 1.0f / cos_t;

  // Two histograms for alternate columns (see SampleRow), summed below.
  std::array<float, 2 * kHistogramLength> histograms{};
  const int radius = descriptor_radius_;
  const int i_begin = std::max(-radius, 1 - y);
  const int i_end = std::min(radius, magnitude_.rows - 2 - y);
  const int j_begin = std::max(-radius, 1 - x);
  const int j_end = std::min(radius, magnitude_.cols - 2 - x);
  // The vector loops run past a row's last sample by up to 7 columns (lanes masked
  // out): past the image border into the next row (the support's last row is at most
  // the image's last but one, and the AVX2 loop is used on images of >= 8 columns
  // only), and past the weight table's last row into its padding.
#if EKFSLAM_DESCRIPTORS_AVX2
  const bool avx2 = use_avx2_ && magnitude_.cols >= 8;
#endif
  for (int i = i_begin; i <= i_end; ++i) {
    // Sample position in cell units on the rotated grid (the 0.5 centres cells):
    // rbin = rbin_0 + j sin_t, cbin = cbin_0 + j cos_t, both linear in j, so the
    // columns inside the (d+1)-cell square are one interval per row.
    const auto fi = static_cast<float>(i);
    const float rbin_0 = fi * cos_t + d / 2 - 0.5f;
    const float cbin_0 = -fi * sin_t + d / 2 - 0.5f;
    int first = j_begin;
    int last = j_end;
    // A superset of the columns inside is enough, as the sample loop gives the others
    // weight 0: the interval is widened by 1e-4 column against the rounding of the
    // reciprocal slope, and ceil and floor are done by truncation (std::ceil and
    // std::floor are calls without SSE4.1).
    const auto clip = [&](float start, float slope, float inverse_slope) {
      if (std::abs(slope) < 1e-12f) {
        if (!(start > -1.0f && start < d)) last = first - 1;
        return;
      }
      float low = (-1.0f - start) * inverse_slope;
      float high = (static_cast<float>(d) - start) * inverse_slope;
      if (low > high) std::swap(low, high);
      // Clamp before converting: a shallow slope puts the ends far outside int.
      const auto bound = static_cast<float>(radius + 1);
      low = std::clamp(low - 1e-4f, -bound, bound);
      high = std::clamp(high + 1e-4f, -bound, bound);
      const int low_truncated = static_cast<int>(low);
      const int high_truncated = static_cast<int>(high);
      first = std::max(first, low_truncated + (static_cast<float>(low_truncated) < low ? 1 : 0));
      last = std::min(last, high_truncated - (static_cast<float>(high_truncated) > high ? 1 : 0));
    };
    clip(rbin_0, sin_t, inverse_sin);
    clip(cbin_0, cos_t, inverse_cos);
    if (last < first) continue;
    // Each sample's cell (r0, c0), orientation bin o0 and its eight trilinear weights,
    // added into cells (r0, c0), (r0, c0 + 1), (r0 + 1, c0), (r0 + 1, c0 + 1) of the
    // padded histogram, one (lower, upper) pair per cell.
    const SampleRow row{magnitude_.ptr<float>(y + i) + x,
                        angle_deg_.ptr<float>(y + i) + x,
                        descriptor_weight_.data() + (i + radius) * (2 * radius + 1) + radius,
                        first,
                        last,
                        rbin_0,
                        cbin_0,
                        sin_t,
                        cos_t,
                        orientation,
                        histograms.data() + (first & 1) * kHistogramLength,
                        histograms.data() + ((first + 1) & 1) * kHistogramLength};
#if EKFSLAM_DESCRIPTORS_AVX2
    if (avx2) {
      add_samples_avx2(row);
      continue;
    }
#endif
#if defined(__SSE2__)
    add_samples_sse2(row);
#else
    add_samples_scalar(row, 0);
#endif
  }
  float* histogram = histograms.data();
  for (int k = 0; k < kHistogramLength; ++k) histogram[k] += histogram[k + kHistogramLength];
  // Bin k: the lower weights of bin k and the upper weights of bin k - 1 (circular).
  for (int i = 0; i < d; ++i) {
    for (int j = 0; j < d; ++j) {
      const float* pairs = histogram + ((i + 1) * (d + 2) + (j + 1)) * kCellStride;
      for (int k = 0; k < n; ++k) {
        out[(i * d + j) * n + k] = pairs[2 * k] + pairs[2 * ((k + n - 1) % n) + 1];
      }
    }
  }
  // Unit length, clip large entries (illumination saturation), unit length again.
  // Squared norms in eight interleaved partial sums: one serial chain of 128 adds
  // costs more than the rest of this tail.
  const auto squared_norm = [](const float* v) {
    std::array<float, 8> partial{};
    for (int k = 0; k < kDescriptorLength; k += 8) {
      for (std::size_t lane = 0; lane < 8; ++lane) {
        partial[lane] +=
            v[static_cast<std::size_t>(k) + lane] * v[static_cast<std::size_t>(k) + lane];
      }
    }
    return ((partial[0] + partial[4]) + (partial[1] + partial[5])) +
           ((partial[2] + partial[6]) + (partial[3] + partial[7]));
  };
  static_assert(kDescriptorLength % 8 == 0);
  const float threshold = std::sqrt(squared_norm(out)) * kMagnitudeClip;
  for (int k = 0; k < kDescriptorLength; ++k) out[k] = std::min(out[k], threshold);
  const float norm2 = squared_norm(out);
  const float scale = 1.0f / std::max(std::sqrt(norm2), std::numeric_limits<float>::epsilon());
  for (int k = 0; k < kDescriptorLength; ++k) out[k] *= scale;
}

SiftDescriptors SiftDescriptorExtractor::compute(const cv::Mat& grey,
                                                 const std::vector<cv::Point2f>& points) {
  prepare(grey);
  SiftDescriptors result;
  result.descriptors.create(static_cast<int>(points.size()), kDescriptorLength, CV_32F);
  result.angles_deg.resize(points.size());
  for (std::size_t k = 0; k < points.size(); ++k) {
    const int x = static_cast<int>(std::lround(points[k].x));
    const int y = static_cast<int>(std::lround(points[k].y));
    const float angle = options_.orientation == DescriptorOrientation::kDominantGradient
                            ? dominant_orientation(x, y)
                            : 0.0f;
    result.angles_deg[k] = angle;
    describe(x, y, angle, result.descriptors.ptr<float>(static_cast<int>(k)));
  }
  return result;
}

SiftDescriptors SiftDescriptorExtractor::compute(const cv::Mat& grey,
                                                 const std::vector<cv::Point2f>& points,
                                                 const std::vector<float>& angles_deg) {
  if (angles_deg.size() != points.size()) {
    throw std::invalid_argument("SiftDescriptorExtractor: one angle per point expected");
  }
  prepare(grey);
  SiftDescriptors result;
  result.descriptors.create(static_cast<int>(points.size()), kDescriptorLength, CV_32F);
  result.angles_deg = angles_deg;
  for (std::size_t k = 0; k < points.size(); ++k) {
    const int x = static_cast<int>(std::lround(points[k].x));
    const int y = static_cast<int>(std::lround(points[k].y));
    describe(x, y, angles_deg[k], result.descriptors.ptr<float>(static_cast<int>(k)));
  }
  return result;
}

double descriptor_angle(const cv::Mat& a, const cv::Mat& b) {
  if (a.total() != b.total() || a.type() != CV_32F || b.type() != CV_32F) {
    throw std::invalid_argument("descriptor_angle: two CV_32F vectors of one length expected");
  }
  const double norms = cv::norm(a) * cv::norm(b);
  if (!(norms > 0.0)) return std::numbers::pi / 2.0;
  const double cosine = a.reshape(1, 1).dot(b.reshape(1, 1)) / norms;
  return std::acos(std::clamp(cosine, -1.0, 1.0));
}

namespace {

cv::Mat unit_rows(const cv::Mat& descriptors) {
  if (descriptors.type() != CV_32F || descriptors.dims != 2) {
    throw std::invalid_argument("descriptor matching: descriptors must be CV_32F rows");
  }
  cv::Mat unit(descriptors.size(), CV_32F);
  for (int r = 0; r < descriptors.rows; ++r) {
    const double norm = cv::norm(descriptors.row(r));
    descriptors.row(r).convertTo(unit.row(r), CV_32F, norm > 0.0 ? 1.0 / norm : 0.0);
  }
  return unit;
}

float angle_of(float cosine) { return std::acos(std::clamp(cosine, -1.0f, 1.0f)); }

bool passes(const DescriptorMatch& match, const RatioTestOptions& options) {
  return static_cast<double>(match.angle) <= options.max_angle &&
         static_cast<double>(match.angle) <
             options.max_ratio * static_cast<double>(match.second_angle);
}

}  // namespace

std::vector<DescriptorMatch> match_ratio_test(const cv::Mat& query, const cv::Mat& train,
                                              const RatioTestOptions& options) {
  std::vector<DescriptorMatch> matches;
  if (query.rows == 0 || train.rows == 0) return matches;
  if (query.cols != train.cols) {
    throw std::invalid_argument("match_ratio_test: descriptors of different lengths");
  }
  const cv::Mat query_unit = unit_rows(query);
  const cv::Mat train_unit = unit_rows(train);
  // All cosines in one product (Eigen's blocked GEMM: ~3x faster than cv::gemm, which
  // has no BLAS behind it in Debian's build).
  using RowMajor = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const Eigen::Map<const RowMajor> Q(query_unit.ptr<float>(), query_unit.rows, query_unit.cols);
  const Eigen::Map<const RowMajor> T(train_unit.ptr<float>(), train_unit.rows, train_unit.cols);
  cv::Mat cosines(query.rows, train.rows, CV_32F);  // query x train
  Eigen::Map<RowMajor> C(cosines.ptr<float>(), cosines.rows, cosines.cols);
  C.noalias() = Q * T.transpose();

  std::vector<int> best_query_of_train;
  if (options.mutual) {
    best_query_of_train.assign(train.rows, -1);
    std::vector<float> best(train.rows, -2.0f);
    for (int q = 0; q < cosines.rows; ++q) {
      const float* row = cosines.ptr<float>(q);
      for (int t = 0; t < cosines.cols; ++t) {
        if (row[t] > best[t]) {
          best[t] = row[t];
          best_query_of_train[t] = q;
        }
      }
    }
  }
  for (int q = 0; q < cosines.rows; ++q) {
    const float* row = cosines.ptr<float>(q);
    float first = -2.0f;
    float second = -2.0f;
    int first_index = -1;
    for (int t = 0; t < cosines.cols; ++t) {
      if (row[t] > first) {
        second = first;
        first = row[t];
        first_index = t;
      } else if (row[t] > second) {
        second = row[t];
      }
    }
    DescriptorMatch match;
    match.query = q;
    match.train = first_index;
    match.angle = angle_of(first);
    match.second_angle = second < -1.5f ? std::numbers::pi_v<float> : angle_of(second);
    if (!passes(match, options)) continue;
    if (options.mutual && best_query_of_train[first_index] != q) continue;
    matches.push_back(match);
  }
  return matches;
}

std::vector<DescriptorMatch> match_ratio_test_in_windows(
    const cv::Mat& query, const std::vector<cv::Point2f>& query_predicted_points,
    const cv::Mat& train, const std::vector<cv::Point2f>& train_points, double window_radius,
    const RatioTestOptions& options) {
  if (static_cast<int>(query_predicted_points.size()) != query.rows ||
      static_cast<int>(train_points.size()) != train.rows) {
    throw std::invalid_argument("match_ratio_test_in_windows: one point per descriptor expected");
  }
  if (query.rows > 0 && train.rows > 0 && query.cols != train.cols) {
    throw std::invalid_argument("match_ratio_test_in_windows: descriptors of different lengths");
  }
  std::vector<DescriptorMatch> matches;
  if (query.rows == 0 || train.rows == 0) return matches;
  const cv::Mat query_unit = unit_rows(query);
  const cv::Mat train_unit = unit_rows(train);
  const auto radius2 = static_cast<float>(window_radius * window_radius);
  const int length = query.cols;
  // For the mutual check: each train's best query among the queries whose window
  // holds it.
  std::vector<int> best_query_of_train(train.rows, -1);
  std::vector<float> best_cosine_of_train(train.rows, -2.0f);
  std::vector<DescriptorMatch> candidates;
  for (int q = 0; q < query.rows; ++q) {
    const float* qd = query_unit.ptr<float>(q);
    float first = -2.0f;
    float second = -2.0f;
    int first_index = -1;
    for (int t = 0; t < train.rows; ++t) {
      const cv::Point2f offset = train_points[t] - query_predicted_points[q];
      if (offset.dot(offset) > radius2) continue;
      const float* td = train_unit.ptr<float>(t);
      float cosine = 0.0f;
      for (int k = 0; k < length; ++k) cosine += qd[k] * td[k];
      if (cosine > best_cosine_of_train[t]) {
        best_cosine_of_train[t] = cosine;
        best_query_of_train[t] = q;
      }
      if (cosine > first) {
        second = first;
        first = cosine;
        first_index = t;
      } else if (cosine > second) {
        second = cosine;
      }
    }
    if (first_index < 0) continue;
    DescriptorMatch match;
    match.query = q;
    match.train = first_index;
    match.angle = angle_of(first);
    match.second_angle = second < -1.5f ? std::numbers::pi_v<float> : angle_of(second);
    if (passes(match, options)) candidates.push_back(match);
  }
  for (const DescriptorMatch& match : candidates) {
    if (options.mutual && best_query_of_train[match.train] != match.query) continue;
    matches.push_back(match);
  }
  return matches;
}

}  // namespace ekfslam::vision
