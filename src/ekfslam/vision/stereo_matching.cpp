#include "ekfslam/vision/stereo_matching.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <stdexcept>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif
// An AVX2 cross-term loop, chosen at run time (the build stays portable).
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#define EKFSLAM_STEREO_AVX2 1
#else
#define EKFSLAM_STEREO_AVX2 0
#endif

namespace ekfslam::vision {
namespace {

constexpr int kMaxHalfWindow = 7;
constexpr int kMaxPatch = (2 * kMaxHalfWindow + 1) * (2 * kMaxHalfWindow + 1);

// A reference patch with its mean removed, and its norm: NCC against a candidate
// patch b is  sum(a' b) / (|a'| · sqrt(sum b² - (sum b)²/n)), a' = a - mean(a).
struct ReferencePatch {
  std::array<float, kMaxPatch> centred{};
  float norm = 0.0F;
  float stddev = 0.0F;
};

ReferencePatch make_patch(const cv::Mat& image, int u, int v, int half) {
  ReferencePatch patch;
  const int side = 2 * half + 1;
  const int n = side * side;
  float sum = 0.0F;
  int i = 0;
  for (int dy = -half; dy <= half; ++dy) {
    const std::uint8_t* row = image.ptr<std::uint8_t>(v + dy);
    for (int dx = -half; dx <= half; ++dx) {
      patch.centred[static_cast<std::size_t>(i++)] = row[u + dx];
      sum += row[u + dx];
    }
  }
  const float mean = sum / static_cast<float>(n);
  float sum_sq = 0.0F;
  for (int k = 0; k < n; ++k) {
    float& value = patch.centred[static_cast<std::size_t>(k)];
    value -= mean;
    sum_sq += value * value;
  }
  patch.norm = std::sqrt(sum_sq);
  patch.stddev = std::sqrt(sum_sq / static_cast<float>(n));
  return patch;
}

#if EKFSLAM_STEREO_AVX2
// score_row's cross terms of candidates [0, count - count % 8) (the SSE2 loop's
// arithmetic, 16 or 8 candidates per block: the same sums, no FMA). Returns the
// number done.
__attribute__((target("avx2"))) std::size_t cross_terms_avx2(const float* const* pixel_row,
                                                             const float* weights, int n,
                                                             std::size_t candidates, float* cross) {
  std::size_t k = 0;
  for (; k + 16 <= candidates; k += 16) {
    __m256 low = _mm256_setzero_ps();
    __m256 high = _mm256_setzero_ps();
    for (int i = 0; i < n; ++i) {
      const __m256 weight = _mm256_set1_ps(weights[i]);
      const float* shifted = pixel_row[i] + k;
      low = _mm256_add_ps(low, _mm256_mul_ps(weight, _mm256_loadu_ps(shifted)));
      high = _mm256_add_ps(high, _mm256_mul_ps(weight, _mm256_loadu_ps(shifted + 8)));
    }
    _mm256_storeu_ps(cross + k, low);
    _mm256_storeu_ps(cross + k + 8, high);
  }
  for (; k + 8 <= candidates; k += 8) {
    __m256 sum = _mm256_setzero_ps();
    for (int i = 0; i < n; ++i) {
      sum = _mm256_add_ps(
          sum, _mm256_mul_ps(_mm256_set1_ps(weights[i]), _mm256_loadu_ps(pixel_row[i] + k)));
    }
    _mm256_storeu_ps(cross + k, sum);
  }
  return k;
}

const bool kHasAvx2 = __builtin_cpu_supports("avx2");
#endif

// NCC of `patch` against every patch centred on row v of `image` at columns
// [first_column, last_column]: the band of 2·half+1 rows converted to float once,
// column sums over it, then sliding sums for the candidate's mean and variance. The
// cross term runs with the candidate innermost (one multiply-add per patch pixel over
// a contiguous run of candidates, which the compiler vectorises); each candidate still
// sums its n products in patch order, so the scores are those of the plain loop.
//
// Compiled twice (score_row_default, score_row_avx2 below): the AVX2 copy is the same
// code vectorised 8 wide, with the same exact integer sums and IEEE operations.
inline __attribute__((always_inline)) void score_row_body(const cv::Mat& image, int v,
                                                          int first_column, int last_column,
                                                          int half, const ReferencePatch& patch,
                                                          std::vector<float>& scores, bool avx2) {
  const int side = 2 * half + 1;
  const int n = side * side;
  const int band_first = first_column - half;
  const int band_width = last_column - first_column + side;
  const auto width = static_cast<std::size_t>(band_width);
  thread_local std::vector<float> band, column_sum, column_sum_sq;
  band.resize(static_cast<std::size_t>(side) * width);
  column_sum.assign(width, 0.0F);
  column_sum_sq.assign(width, 0.0F);
  for (int dy = 0; dy < side; ++dy) {
    const std::uint8_t* row = image.ptr<std::uint8_t>(v - half + dy) + band_first;
    float* band_row = band.data() + static_cast<std::size_t>(dy) * width;
    for (std::size_t c = 0; c < width; ++c) {
      const float value = row[c];
      band_row[c] = value;
      column_sum[c] += value;
      column_sum_sq[c] += value * value;
    }
  }
  const int count = last_column - first_column + 1;
  const auto candidates = static_cast<std::size_t>(count);
  scores.resize(candidates);
  float* cross = scores.data();  // the cross terms first, divided in place below
  // Each candidate sums its n products in patch order (the plain loop's sums); blocks
  // of 8 candidates keep their sums in registers across the n patch pixels.
  std::array<const float*, kMaxPatch> pixel_row{};  // band row of patch pixel i, + dx
  for (int dy = 0, i = 0; dy < side; ++dy) {
    for (int dx = 0; dx < side; ++dx, ++i) {
      pixel_row[static_cast<std::size_t>(i)] =
          band.data() + static_cast<std::size_t>(dy) * width + static_cast<std::size_t>(dx);
    }
  }
  const float* weights = patch.centred.data();
  std::size_t k = 0;
#if EKFSLAM_STEREO_AVX2
  if (avx2) k = cross_terms_avx2(pixel_row.data(), weights, n, candidates, cross);
#else
  (void)avx2;
#endif
#if defined(__SSE2__)
  for (; k + 8 <= candidates; k += 8) {
    __m128 low = _mm_setzero_ps();
    __m128 high = _mm_setzero_ps();
    for (int i = 0; i < n; ++i) {
      const __m128 weight = _mm_set1_ps(weights[i]);
      const float* shifted = pixel_row[static_cast<std::size_t>(i)] + k;
      low = _mm_add_ps(low, _mm_mul_ps(weight, _mm_loadu_ps(shifted)));
      high = _mm_add_ps(high, _mm_mul_ps(weight, _mm_loadu_ps(shifted + 4)));
    }
    _mm_storeu_ps(cross + k, low);
    _mm_storeu_ps(cross + k + 4, high);
  }
#endif
  for (; k < candidates; ++k) {
    float sum = 0.0F;
    for (int i = 0; i < n; ++i) sum += weights[i] * pixel_row[static_cast<std::size_t>(i)][k];
    cross[k] = sum;
  }
  // Window sums of the column sums, then the normalisation, whose square root and
  // division per candidate vectorise once they are a separate loop. The sums are of
  // 8-bit values and their squares over at most 15 x 15 pixels (< 2^24): exact in
  // float in any order, so they need no serial sliding recurrence.
  thread_local std::vector<float> variance_n, window_sum_of;
  variance_n.assign(candidates, 0.0F);
  window_sum_of.assign(candidates, 0.0F);
  float* const window_sum = window_sum_of.data();
  float* const window_sum_sq = variance_n.data();
  for (int t = 0; t < side; ++t) {
    const float* sums = column_sum.data() + t;
    const float* sums_sq = column_sum_sq.data() + t;
    for (std::size_t c = 0; c < candidates; ++c) {
      window_sum[c] += sums[c];
      window_sum_sq[c] += sums_sq[c];
    }
  }
  const float inv_n = 1.0F / static_cast<float>(n);
  for (std::size_t c = 0; c < candidates; ++c) {
    window_sum_sq[c] = window_sum_sq[c] - window_sum[c] * window_sum[c] * inv_n;
  }
  float* const variance = variance_n.data();
  const float norm = patch.norm;
  k = 0;
#if defined(__SSE2__)
  // (std::sqrt keeps errno semantics, a branch that stops the compiler vectorising)
  const __m128 v_norm = _mm_set1_ps(norm);
  const __m128 smallest = _mm_set1_ps(1e-3F);
  const __m128 ones = _mm_set1_ps(1.0F);
  for (; k + 4 <= candidates; k += 4) {
    const __m128 denominator =
        _mm_mul_ps(v_norm, _mm_sqrt_ps(_mm_max_ps(_mm_setzero_ps(), _mm_loadu_ps(variance + k))));
    const __m128 defined = _mm_cmpgt_ps(denominator, smallest);
    const __m128 safe = _mm_or_ps(_mm_and_ps(defined, denominator), _mm_andnot_ps(defined, ones));
    _mm_storeu_ps(cross + k, _mm_and_ps(defined, _mm_div_ps(_mm_loadu_ps(cross + k), safe)));
  }
#endif
  for (; k < candidates; ++k) {
    const float denominator = norm * std::sqrt(std::max(0.0F, variance[k]));
    const bool defined = denominator > 1e-3F;
    const float quotient = cross[k] / (defined ? denominator : 1.0F);
    cross[k] = defined ? quotient : 0.0F;
  }
}

void score_row_default(const cv::Mat& image, int v, int first_column, int last_column, int half,
                       const ReferencePatch& patch, std::vector<float>& scores) {
  score_row_body(image, v, first_column, last_column, half, patch, scores, false);
}

#if EKFSLAM_STEREO_AVX2
__attribute__((target("avx2"))) void score_row_avx2(const cv::Mat& image, int v, int first_column,
                                                    int last_column, int half,
                                                    const ReferencePatch& patch,
                                                    std::vector<float>& scores) {
  score_row_body(image, v, first_column, last_column, half, patch, scores, true);
}
#endif

void score_row(const cv::Mat& image, int v, int first_column, int last_column, int half,
               const ReferencePatch& patch, std::vector<float>& scores) {
#if EKFSLAM_STEREO_AVX2
  if (kHasAvx2) {
    score_row_avx2(image, v, first_column, last_column, half, patch, scores);
    return;
  }
#endif
  score_row_default(image, v, first_column, last_column, half, patch, scores);
}

// Best disparity of the patch at (u, v) of `from` searched in `to`, whose matching
// column is u + sign·d (sign = +1 from the right image into the left, -1 from the
// left into the right). Fills scores[d - d_first] for d in [d_first, d_last].
struct Search {
  int d_first = 0;
  int d_last = -1;
  int best = -1;
  std::vector<float> scores;
};

// Scores of the patch(es) around (u, v) of `from` against `to`, whose matching column
// is u + sign·d. With window_shift > 0, nine windows whose centres are offset by
// {-s, 0, s} in x and y all contain the corner, and each disparity keeps the best of
// them (multiple windows, as Fusiello et al. 1997): near an occluding contour one of
// the off-centre windows lies on a single surface.
bool search(const cv::Mat& from, const cv::Mat& to, int u, int v, int sign, int half,
            int window_shift, int min_disparity, int max_disparity, Search& out) {
  const int margin = half + window_shift;
  int d_first = min_disparity;
  int d_last = max_disparity;
  if (sign > 0) {
    d_last = std::min(d_last, to.cols - 1 - margin - u);
    d_first = std::max(d_first, margin - u);
  } else {
    d_last = std::min(d_last, u - margin);
    d_first = std::max(d_first, u - (to.cols - 1 - margin));
  }
  if (d_last < d_first) return false;
  out.d_first = d_first;
  out.d_last = d_last;
  std::vector<float>& scores = out.scores;
  thread_local std::vector<float> window_scores;
  const auto score_window = [&](int uc, int vc, std::vector<float>& into) {
    const ReferencePatch patch = make_patch(from, uc, vc, half);
    if (sign > 0) {
      score_row(to, vc, uc + d_first, uc + d_last, half, patch, into);
    } else {
      score_row(to, vc, uc - d_last, uc - d_first, half, patch, into);
      std::reverse(into.begin(), into.end());  // by increasing d
    }
  };
  score_window(u, v, scores);
  if (window_shift > 0) {
    for (int oy = -window_shift; oy <= window_shift; oy += window_shift) {
      for (int ox = -window_shift; ox <= window_shift; ox += window_shift) {
        if (ox == 0 && oy == 0) continue;
        score_window(u + ox, v + oy, window_scores);
        for (std::size_t k = 0; k < scores.size(); ++k) {
          scores[k] = std::max(scores[k], window_scores[k]);
        }
      }
    }
  }
  out.best = static_cast<int>(std::max_element(scores.begin(), scores.end()) - scores.begin());
  return true;
}

double sub_pixel_disparity(const Search& search);

}  // namespace

double parabola_peak_offset(double s_minus, double s_0, double s_plus) {
  const double curvature = s_minus - 2.0 * s_0 + s_plus;
  if (!(std::abs(curvature) > 1e-12)) return 0.0;
  const double offset = 0.5 * (s_minus - s_plus) / curvature;
  return std::clamp(offset, -0.5, 0.5);
}

std::vector<StereoMatch> match_stereo(const cv::Mat& left, const cv::Mat& right,
                                      const std::vector<Corner>& corners,
                                      const StereoMatchParams& params) {
  if (left.empty() || right.empty() || left.type() != CV_8UC1 || right.type() != CV_8UC1 ||
      left.size() != right.size()) {
    throw std::invalid_argument("match_stereo: need two CV_8UC1 images of the same size");
  }
  if (params.half_window < 1 || params.half_window > kMaxHalfWindow || params.min_disparity < 0 ||
      params.max_disparity < params.min_disparity + 2) {
    throw std::invalid_argument(fmt::format(
        "match_stereo: need 1 <= half_window <= {} and 0 <= min_disparity <= max_disparity - 2",
        kMaxHalfWindow));
  }
  const bool from_right = params.reference == StereoSide::kRight;
  const cv::Mat& reference = from_right ? right : left;
  const cv::Mat& other = from_right ? left : right;
  const int sign = from_right ? 1 : -1;  // other column = u + sign·d
  const int half = params.half_window;
  std::vector<StereoMatch> matches(corners.size());
  Search forward;
  Search backward;
  Search beside;
  for (std::size_t i = 0; i < corners.size(); ++i) {
    StereoMatch& match = matches[i];
    const int u = static_cast<int>(std::lround(corners[i].x));
    const int v = static_cast<int>(std::lround(corners[i].y));
    match.pixel = {corners[i].x, corners[i].y};
    const int margin = half + params.window_shift;
    if (u < margin || v < margin || u > reference.cols - 1 - margin ||
        v > reference.rows - 1 - margin) {
      match.status = StereoMatchStatus::kOutOfRange;
      continue;
    }
    const ReferencePatch patch = make_patch(reference, u, v, half);
    if (static_cast<double>(patch.stddev) < params.min_patch_stddev) {
      match.status = StereoMatchStatus::kFlatPatch;
      continue;
    }
    if (!search(reference, other, u, v, sign, half, params.window_shift, params.min_disparity,
                params.max_disparity, forward)) {
      match.status = StereoMatchStatus::kOutOfRange;
      continue;
    }
    const int best_index = forward.best;
    const int d = forward.d_first + best_index;
    match.integer_disparity = d;
    match.disparity = d;
    match.score = static_cast<double>(forward.scores[static_cast<std::size_t>(best_index)]);
    if (match.score < params.min_score) {
      match.status = StereoMatchStatus::kLowScore;
      continue;
    }
    if (d == forward.d_first || d == forward.d_last) {
      match.status = StereoMatchStatus::kAtRangeLimit;
      continue;
    }
    if (params.uniqueness_margin > 0.0) {
      const std::vector<float>& sc = forward.scores;
      const auto threshold = static_cast<float>(match.score - params.uniqueness_margin);
      bool ambiguous = false;
      for (int k = 0; k < static_cast<int>(sc.size()) && !ambiguous; ++k) {
        if (std::abs(k - best_index) < 2) continue;
        const float value = sc[static_cast<std::size_t>(k)];
        const bool peak =
            (k == 0 || value >= sc[static_cast<std::size_t>(k - 1)]) &&
            (k + 1 == static_cast<int>(sc.size()) || value >= sc[static_cast<std::size_t>(k + 1)]);
        ambiguous = peak && value >= threshold;
      }
      if (ambiguous) {
        match.status = StereoMatchStatus::kAmbiguous;
        continue;
      }
    }
    if (params.cross_check) {
      // Search back from the match: the reference column is u_other - sign·d'.
      const int u_other = u + sign * d;
      if (!search(other, reference, u_other, v, -sign, half, params.window_shift,
                  params.min_disparity, params.max_disparity, backward)) {
        match.status = StereoMatchStatus::kCrossCheckFailed;
        continue;
      }
      const int d_back = backward.d_first + backward.best;
      if (std::abs(d_back - d) > params.cross_check_tolerance) {
        match.status = StereoMatchStatus::kCrossCheckFailed;
        continue;
      }
    }
    match.disparity = sub_pixel_disparity(forward);
    if (params.edge_window_shift > 0) {
      bool consistent = true;
      for (const int offset : {-params.edge_window_shift, params.edge_window_shift}) {
        const int u_side = u + offset;
        consistent = u_side >= margin && u_side <= reference.cols - 1 - margin &&
                     search(reference, other, u_side, v, sign, half, params.window_shift,
                            params.min_disparity, params.max_disparity, beside) &&
                     std::abs(sub_pixel_disparity(beside) - match.disparity) <=
                         params.edge_disparity_tolerance;
        if (!consistent) break;
      }
      if (!consistent) {
        match.status = StereoMatchStatus::kDepthEdge;
        continue;
      }
    }
    match.status = StereoMatchStatus::kMatched;
  }
  return matches;
}

namespace {

// The best disparity of a search, refined by the parabola through its neighbours
// when it is not at an end of the range.
double sub_pixel_disparity(const Search& search) {
  const int best = search.best;
  const int d = search.d_first + best;
  if (best <= 0 || best + 1 >= static_cast<int>(search.scores.size())) return d;
  const auto at = [&](int index) {
    return static_cast<double>(search.scores[static_cast<std::size_t>(index)]);
  };
  return d + parabola_peak_offset(at(best - 1), at(best), at(best + 1));
}

}  // namespace

Eigen::Vector3d triangulate_rectified(const RectifiedStereo& rig, double u, double v,
                                      double disparity, Eigen::Matrix3d* J_uvd) {
  if (!(disparity > 0.0) || !std::isfinite(disparity)) {
    throw std::invalid_argument(
        fmt::format("triangulate_rectified: disparity must be positive (got {})", disparity));
  }
  const double z = rig.f * rig.baseline / disparity;
  const double x = (u - rig.cx) * z / rig.f;
  const double y = (v - rig.cy) * z / rig.f;
  if (J_uvd != nullptr) {
    // dz/dd = -z/d, and x, y scale with z.
    *J_uvd << z / rig.f, 0.0, -x / disparity,  //
        0.0, z / rig.f, -y / disparity,        //
        0.0, 0.0, -z / disparity;
  }
  return {x, y, z};
}

StereoPoint stereo_point(const RectifiedStereo& rig, double u, double v, double disparity,
                         const StereoNoise& noise) {
  Eigen::Matrix3d J;
  StereoPoint point;
  point.position = triangulate_rectified(rig, u, v, disparity, &J);
  const Eigen::Vector3d variances(noise.pixel_sigma * noise.pixel_sigma,
                                  noise.pixel_sigma * noise.pixel_sigma,
                                  noise.disparity_sigma * noise.disparity_sigma);
  point.covariance = J * variances.asDiagonal() * J.transpose();
  return point;
}

Eigen::Vector3d project_rectified(const RectifiedStereo& rig, const Eigen::Vector3d& point) {
  return {rig.f * point.x() / point.z() + rig.cx, rig.f * point.y() / point.z() + rig.cy,
          rig.f * rig.baseline / point.z()};
}

}  // namespace ekfslam::vision
