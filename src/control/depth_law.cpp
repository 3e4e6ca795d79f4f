#include "semvs/control/depth_law.hpp"

#include <cmath>

namespace semvs {

double sharpnessDepthRate(const SharpnessDepthInput& in, double lambda, double min_abs_LG) {
  // f = W - cZ, so dsigma/dcZ = -dsigma/df.
  const double LG = -in.dG_dsigma * in.dsigma_df;
  if (!(std::abs(LG) > min_abs_LG) || !std::isfinite(LG)) return 0.0;
  return -lambda * (in.G - in.G_star) / LG;
}

}  // namespace semvs
