// The `ekfslam` command-line program: one subcommand per pipeline, simulator and tool.

#include <exception>
#include <iostream>

#include "commands.hpp"
#include "ekfslam/core/heap_tuning.hpp"

int main(int argc, char** argv) {
  // Every vision pipeline allocates full images per frame: keep them in the heap.
  ekfslam::keep_freed_images_in_heap();
  CLI::App app{"ekfslam: landmark-based EKF-SLAM with vision"};
  app.require_subcommand(1);
  ekfslam::app::register_sim2d_command(app);
  ekfslam::app::register_eval_command(app);
  ekfslam::app::register_mrclam_command(app);
  ekfslam::app::register_victoria_command(app);
  ekfslam::app::register_stereo_eval_command(app);
  ekfslam::app::register_klt_eval_command(app);
  ekfslam::app::register_swing_command(app);
  ekfslam::app::register_koala_command(app);
  ekfslam::app::register_render_swing_command(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const std::exception& e) {
    std::cerr << "ekfslam: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
