// `ekfslam swing`: the stereo swing-angle sensor of a rope shovel (EKF-SLAM with
// feature-cluster landmarks) on a sequence in the swing_sample layout.

#include <stdexcept>
#include <string>

#include "commands.hpp"

namespace ekfslam::app {

void register_swing_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("swing", "Stereo swing-angle sensor on a swing_sample sequence");
  cmd->callback([] { throw std::runtime_error("swing: not implemented yet"); });
}

}  // namespace ekfslam::app
