#include "ekfslam/core/heap_tuning.hpp"

#include <malloc.h>

namespace ekfslam {

bool keep_freed_images_in_heap() {
  // Fixed thresholds also switch off glibc's dynamic threshold adaptation.
  const bool mmap_ok = mallopt(M_MMAP_THRESHOLD, 256 << 20) == 1;
  const bool trim_ok = mallopt(M_TRIM_THRESHOLD, 1 << 30) == 1;
  return mmap_ok && trim_ok;
}

}  // namespace ekfslam
