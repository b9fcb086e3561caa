#include "commands.hpp"

namespace ekfslam::app {

void register_sim2d_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("sim2d", "Range-bearing EKF-SLAM on the 2D simulator");
  cmd->callback([] {});
}

}  // namespace ekfslam::app
