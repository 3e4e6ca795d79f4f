#pragma once
// The bank of sample textures the servo is held to (data/textures/README.md): the bundled gold on carbon,
// two photographs from ViSP's image set (visp-images-data, read where the package installs them, not
// copied into the repository) and synthetic textures that stress the registration and the photometric
// law: low contrast, sparse particles, a periodic grating, large smooth regions. The synthetic ones are made
// by the deterministic generators below (own splitmix64 stream, no std:: distributions); the PNGs in
// data/textures/ are their output (tests/devices/texture_bank_test.cpp checks it and rewrites them when
// SEMVS_REGENERATE_TEXTURES=1).

#include "semvs/devices/sim/sample_texture.hpp"
#include "semvs/io/scene.hpp"

#include <opencv2/core/mat.hpp>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace semvs::test {

struct BankTexture {
  std::string name;   // "gold", "solvay", ...
  std::string path;   // absolute path of the image file
  double pixel_size;  // metres per texture pixel the bank means it to be used at
  bool external;      // true: a file of an installed package (the test skips if it is missing)
};

// Every texture of the bank, in the order of data/textures/README.md.
const std::vector<BankTexture>& textureBank();
// The entry of that name; throws semvs::Error naming the texture if there is none.
const BankTexture& bankTexture(const std::string& name);
// The scene with its sample replaced by the bank texture (path and pixel size).
Scene withBankTexture(Scene scene, const std::string& name);

// The synthetic textures, CV_8UC1, size x size texels.
// Low contrast: a multi-scale grain (as the gold film's) around grey 128, std about 8 grey levels.
cv::Mat makeLowContrastTexture(int size, uint64_t seed);
// Sparse: bright particles (radius 2 .. 8 texels) on about 6 % of a flat grey ground with a faint grain
// (std about 2.5 grey levels).
cv::Mat makeSparseParticlesTexture(int size, uint64_t seed);
// A periodic grating: sinusoidal lines of period `period` texels along x, with a faint grain.
cv::Mat makeGratingTexture(int size, double period, uint64_t seed);
// Large smooth regions: a few dozen patches of constant grey with soft edges (tens of texels wide
// transitions), a faint grain on top.
cv::Mat makeSmoothRegionsTexture(int size, uint64_t seed);

// The generator's output of a synthetic bank texture by name ("low_contrast", "sparse", "grating",
// "smooth_regions") with the bank's size and seed; throws semvs::Error for another name.
cv::Mat generateBankTexture(const std::string& name);

}  // namespace semvs::test
