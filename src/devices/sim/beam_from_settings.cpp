#include "semvs/devices/sim/beam_from_settings.hpp"

#include <cmath>

namespace semvs {

BeamModel beamModelFromSettings(const SemSettings& sem) {
  BeamModel b;
  b.alpha = sem.aperture / (2 * sem.working_distance);
  b.pixel_size = 1.0 / std::sqrt(sem.pxPerMetre() * sem.pyPerMetre());
  b.probe_size = sem.probe_size > 0 ? sem.probe_size : 0.5 * b.pixel_size;
  b.validate();
  return b;
}

}  // namespace semvs
