// `ekfslam render-swing`: renders a stereo swing sequence of the rope-shovel scene with
// ground truth (swing_sample layout). Stub until the renderer lands.

#include <stdexcept>
#include <string>

#include "commands.hpp"

namespace ekfslam::app {

void register_render_swing_command(CLI::App& app) {
  auto* command = app.add_subcommand("render-swing", "render a stereo swing sequence (stub)");
  command->callback([] { throw std::runtime_error("render-swing: not implemented yet"); });
}

}  // namespace ekfslam::app
