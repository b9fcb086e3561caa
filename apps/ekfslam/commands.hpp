#pragma once
// Each subcommand of the `ekfslam` program registers itself here. Commands are thin:
// parse, load, call the library, write.

#include <CLI/CLI.hpp>

namespace ekfslam::app {

void register_sim2d_command(CLI::App& app);   // sim2d, consistency
void register_eval_command(CLI::App& app);
void register_mrclam_command(CLI::App& app);
void register_victoria_command(CLI::App& app);
void register_stereo_eval_command(CLI::App& app);
void register_swing_command(CLI::App& app);
void register_koala_command(CLI::App& app);
void register_render_swing_command(CLI::App& app);
void register_klt_eval_command(CLI::App& app);

}  // namespace ekfslam::app
