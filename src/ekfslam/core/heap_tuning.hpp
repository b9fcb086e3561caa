#pragma once
// Process-wide allocator setting for image pipelines.
//
// glibc serves blocks above its mmap threshold (128 KiB at first, adapting upwards)
// straight from the kernel and unmaps them on free, so every full image a frame
// allocates (pyramids, gradients, responses; ours and OpenCV's) pays fresh page faults.
// On this project's 2-core VM a 640x480 KLT pyramid took 19 ms instead of 1.2 ms
// that way, a cv::cornerHarris 3-15 ms instead of ~1 ms. A long-running pipeline
// should keep freed buffers in its heap: call this once at the start of main().

namespace ekfslam {

/// Raises the mmap threshold to 256 MiB and the trim threshold to 1 GiB (mallopt).
/// Returns false if the C library refused.
bool keep_freed_images_in_heap();

}  // namespace ekfslam
