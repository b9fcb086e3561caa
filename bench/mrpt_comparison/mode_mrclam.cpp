#include "comparison.hpp"
namespace ekfslam::mrpt_comparison {
int run_mrclam_mode(const CommonOptions&) { return 2; }
}
