#pragma once
// Swing-angle figures against ground truth (swing.txt, axis.txt of a rendered sequence):
// the paper's IV-A reports the error before the first loop closure (drift, up to 5.5 deg)
// and after it (within +/- 1 deg); we report both maxima, the rms and the final error, and
// when axes are given the calibration's axis angle error and centre distance.

#include <optional>
#include <vector>

#include "ekfslam/io/swing_truth.hpp"

namespace ekfslam::pipelines::swing {

struct SwingErrorSummary {
  int frames = 0;          ///< frames evaluated (present in both estimate and truth)
  int missing_frames = 0;  ///< truth frames with no estimate
  /// First truth frame whose |cumulative swing| >= 360 deg (-1 if never); frames before it
  /// count as "before", it and later ones as "after".
  int first_loop_closure_frame = -1;
  int frames_before = 0, frames_after = 0;
  double max_abs_error_before_deg = 0.0, max_abs_error_after_deg = 0.0;
  double rms_error_deg = 0.0;
  double final_error_deg = 0.0;  ///< signed estimate - truth at the last evaluated frame
  double axis_error_deg = 0.0;   ///< angle between estimated and true directions (sign-aware)
  double centre_error_m = 0.0;   ///< distance of the estimated point from the true axis line
  bool has_axis = false;         ///< both axes were given
};

/// Errors estimate - truth per frame, matched by frame number. frames and estimated_deg must
/// have the same size (frames strictly increasing); estimate frames absent from the truth
/// are ignored. The loop closure frame is taken from the truth alone. Throws
/// std::invalid_argument for size mismatch, non-increasing frames or non-finite estimates.
SwingErrorSummary evaluate_swing(const std::vector<int>& frames,
                                 const std::vector<double>& estimated_deg,
                                 const std::vector<io::SwingTruthSample>& truth,
                                 const std::optional<io::SwingAxis>& true_axis = std::nullopt,
                                 const std::optional<io::SwingAxis>& estimated_axis = std::nullopt);

}  // namespace ekfslam::pipelines::swing
