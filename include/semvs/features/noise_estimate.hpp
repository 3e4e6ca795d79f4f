#pragma once
// The white noise of one frame, estimated from the frame itself: Immerkaer's operator (J. Immerkaer, "Fast
// noise variance estimation", docs/references.md), the difference of two discrete Laplacians, which cancels
// any locally linear grey level, so that what remains of a smooth or moderately textured image is mostly
// its noise. sigma = sqrt(pi / 2) / 6 * mean |I * N|, N = [1 -2 1; -2 4 -2; 1 -2 1].
// It overestimates where the image has strong detail at the pixel scale against little noise (on the
// simulated SEM at scan speed 2 it agrees with the two-frame difference within 3 % on every bank texture,
// gold in focus included; at speed 8, gold in focus reads 6.9 for 5.1 grey levels), and it assumes
// noise independent from pixel to pixel (a detector whose bandwidth correlates neighbours along the scan
// reads low). A second frame of the same view gives the noise without either assumption (std of the
// difference over sqrt 2), at the price of a frame.

#include <opencv2/core/mat.hpp>

namespace semvs {

// Grey levels; an 8-bit or 32-bit float single-channel image, or a region of one (empty: the whole image).
// Throws semvs::Error for a region smaller than 3x3 or an image of another type.
double frameNoiseStdSingle(const cv::Mat& image, const cv::Rect& roi = cv::Rect());

}  // namespace semvs
