// `ekfslam koala`: the KOALA robot's waypoint mapping with Shi-Tomasi windows, affine KLT
// and midpoint triangulation (KOALA paper, chapter 8, Algorithm 8.1).

#include <stdexcept>

#include "commands.hpp"

namespace ekfslam::app {

void register_koala_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("koala", "KOALA stereo-KLT EKF-SLAM (Algorithm 8.1)");
  cmd->callback([] { throw std::runtime_error("koala: not implemented yet"); });
}

}  // namespace ekfslam::app
