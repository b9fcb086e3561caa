#pragma once
// Output files of `ekfslam swing`: swing.csv, trajectory.tum, map.ply, summary.json and
// the swing-angle plot (SVG, PNG when ImageMagick is there).

#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "ekfslam/io/swing_truth.hpp"
#include "ekfslam/pipelines/swing/swing_evaluation.hpp"
#include "ekfslam/pipelines/swing/swing_slam.hpp"

namespace ekfslam::pipelines::swing {

/// Header "frame,time_s,swing_deg,swing_std_deg,landmarks,matches", one row per frame.
void write_swing_csv(const std::filesystem::path& file, const SwingSlamResult& result);

/// ASCII PLY: cluster origins (red) and their features in world coordinates (grey),
/// with an int property `cluster` (the landmark id).
void write_swing_map_ply(const std::filesystem::path& file, const SwingSlamResult& result);

/// The left-camera poses in the world (frame-0 left camera), TUM format.
void write_swing_trajectory(const std::filesystem::path& file, const SwingSlamResult& result);

/// Figures of a run against swing.txt (and axis.txt when given).
std::optional<SwingErrorSummary> evaluate_swing_result(
    const SwingSlamResult& result, const std::vector<io::SwingTruthSample>& truth,
    const std::optional<io::SwingAxis>& true_axis);

/// Swing angle against the frame (with truth when given), and its error with the
/// estimate's 3-sigma band. Writes `stem`.svg and, if `convert` works, `stem`.png;
/// returns the files written.
std::vector<std::filesystem::path> write_swing_plot(const std::filesystem::path& stem,
                                                    const SwingSlamResult& result,
                                                    const std::vector<io::SwingTruthSample>& truth);

/// summary.json content.
nlohmann::json swing_summary_json(const SwingSlamResult& result,
                                  const std::optional<SwingErrorSummary>& errors);

}  // namespace ekfslam::pipelines::swing
