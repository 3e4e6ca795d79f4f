#pragma once
// The defocus model the algorithms use (features/defocus.hpp) at the simulated SEM's settings. It lives
// with the simulator because it follows the simulator's conventions (alpha = A / (2 WD), probe_size 0
// meaning half a pixel): features knows the model, not the scene file that configures a simulator.

#include "semvs/features/defocus.hpp"
#include "semvs/io/scene.hpp"

namespace semvs {

// The SEM's model at its settings, the one the simulator renders with: pixel_size 1 / sqrt(px py) (the
// blur is round; the geometric mean of a pixel's sides), probe_size 0 meaning half a pixel.
BeamModel beamModelFromSettings(const SemSettings& sem);

}  // namespace semvs
