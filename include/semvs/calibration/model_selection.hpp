#pragma once
// Choosing between the parallel and the perspective model (`--model auto`, docs/calibration.md): fit both
// and keep the perspective model only when the data need it and determine it. Cui & Marchand found that at
// 500x and above a perspective fit gives depths from 2 to 22 mm and focal terms that are not constant: there
// the perspective terms are ill-determined, and the parallel model is the one to use.
//
// Rule: perspective is chosen iff
//   (1) its focal terms px, py and every view's depth have relative standard deviations below
//       max_relative_std (they are determined), and
//   (2) it explains the data significantly better than the parallel model: the F statistic of the extra
//       parameters, ((SSR_par - SSR_persp) / (n_persp - n_par)) / (SSR_persp / (m - n_persp)), exceeds min_f.
// Otherwise the parallel model is chosen.

#include "semvs/calibration/calibrator.hpp"

#include <string>

namespace semvs {

struct ModelSelectionOptions {
  double max_relative_std = 0.05;  // for px, py and each view's depth of the perspective fit
  double min_f = 10.0;             // F statistic the perspective fit must exceed
  void validate() const;           // throws semvs::Error naming the bad field
};

struct ModelComparison {
  CalibrationResult parallel;
  bool perspective_ok = false;      // the perspective fit ran (it can fail on degenerate data)
  std::string perspective_failure;  // why not
  CalibrationResult perspective;
  double f_statistic = 0;
  double focal_relative_std = 0;  // max over px, py of the perspective fit (+inf if undetermined)
  double depth_relative_std = 0;  // max over the views of the perspective fit
  CameraModelKind chosen = CameraModelKind::kParallel;
  std::string reason;  // one line

  const CalibrationResult& chosenResult() const {
    return chosen == CameraModelKind::kParallel ? parallel : perspective;
  }
};

// Fits both models with `options` (its `model` is ignored) and applies the rule.
ModelComparison compareModels(const CalibrationProblem& problem, const CalibrationOptions& options,
                              const ModelSelectionOptions& selection = {});

}  // namespace semvs
