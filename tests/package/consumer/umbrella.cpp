// A program on the umbrella header and target: a pattern's model points (io) and the beam of a simulated
// SEM (devices/sim, in the features model), so that modules other than camera link from the install.
#include <semvs/semvs.hpp>

#include <cmath>
#include <iostream>

int main() {
  const semvs::PatternSpec pattern;
  const semvs::SemSettings sem;
  const semvs::BeamModel beam = semvs::beamModelFromSettings(sem);
  std::cout << "points=" << semvs::patternPoints(pattern).size() << " alpha=" << beam.alpha << "\n";
  const bool ok = semvs::patternPoints(pattern).size() == 63 &&
                  std::abs(beam.alpha - sem.aperture / (2 * sem.working_distance)) < 1e-15;
  return ok ? 0 : 1;
}
