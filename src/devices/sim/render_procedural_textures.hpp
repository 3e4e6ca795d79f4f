#pragma once
// Procedural sample textures for the simulated SEM, deterministic for a seed (own splitmix64 stream, no
// std:: distributions, whose output differs between standard libraries). data/textures/gold.png and
// rig.png are these functions' output (tests/devices/sem_procedural_texture_test.cpp checks it and
// rewrites them when SEMVS_REGENERATE_TEXTURES=1).

#include <opencv2/core/mat.hpp>

#include <cstdint>

namespace semvs {

// Gold particles on carbon, in the manner of NIST's ARTIMAGEN test images: a darker carbon film with a
// fine multi-scale grain, and gold particles (log-normal radii, two populations: median 2.5 and 8 texels)
// that are slightly elliptical with irregular rims, brighter than the film and brightest at their edges
// (the SEM edge effect), not overlapping. CV_8UC1, size x size, about 25 % coverage.
cv::Mat makeGoldOnCarbonTexture(int size, uint64_t seed);

// A calibration rig: a square grid of gold squares (side `square`, pitch `pitch`, both in texels) on
// silicon, with one square left out (the one right of and below the centre) so the orientation is
// unambiguous. CV_8UC1, size x size.
cv::Mat makeSquareRigTexture(int size, double square, double pitch, uint64_t seed);

}  // namespace semvs
