#include "comparison.hpp"
namespace ekfslam::mrpt_comparison {
int run_victoria_mode(const CommonOptions&) { return 2; }
}
