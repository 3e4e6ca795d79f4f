#pragma once
// The files of a lab's own stage and beam (docs/stage-calibration.md):
//   stage.yaml (semvs-calibrate-stage): sem_from_stage_base [x, y, z, rx, ry, rz] (metres, degrees,
//     R = Rz Ry Rx as stage poses, core/pose.hpp) and sem_from_stage_base_std of the same six, views, rms_px,
//     depth_source;
//   beam.yaml (semvs-autofocus --beam-output): alpha_rad, probe_diameter_m, their std, working_distance_m.
// Loaders refuse a missing, non-numeric, non-finite or out-of-bounds value, or an unknown key, with one line
// naming the file and the key.

#include "semvs/core/pose.hpp"

#include <visp3/core/vpHomogeneousMatrix.h>

#include <array>
#include <string>

namespace semvs {

// Bounds of the files' values (docs/stage-calibration.md).
constexpr double kStageCalibrationMaxTranslation = 0.1;      // metres, |x|, |y|; z in (0, this]
constexpr double kStageCalibrationMaxTranslationStd = 1e-3;  // metres
constexpr double kStageCalibrationMaxAngleStd = 10;          // degrees
constexpr double kBeamMaxHalfAngle = 0.1;                    // radians (the scene file's bound)
constexpr double kBeamMaxProbeDiameter = 10e-6;              // metres
constexpr double kBeamMaxWorkingDistance = 0.1;              // metres

struct StageCalibrationFile {
  StagePose sem_from_stage_base;                    // cMf as a stage pose
  std::array<double, 6> sem_from_stage_base_std{};  // metres, degrees
  int views = 0;
  double rms_px = 0;
  std::string depth_source;  // how cMf's z was found, e.g. "autofocus"

  vpHomogeneousMatrix cMf() const { return toHomogeneous(sem_from_stage_base); }
};

void saveStageCalibration(const StageCalibrationFile& file, const std::string& path);  // atomically
// The file's content as YAML text (for an output set, io/output_set.hpp).
std::string stageCalibrationYaml(const StageCalibrationFile& file);
StageCalibrationFile loadStageCalibration(const std::string& path);

struct BeamFile {
  double alpha_rad = 0;  // beam convergence half-angle
  double alpha_std_rad = 0;
  double probe_diameter_m = 0;  // d0, the beam diameter at focus
  double probe_diameter_std_m = 0;
  double working_distance_m = 0;  // where it was measured (alpha = A / (2 WD) changes with it)
};

std::string beamModelYaml(const BeamFile& file);
void saveBeamModel(const BeamFile& file, const std::string& path);  // atomically
BeamFile loadBeamModel(const std::string& path);

}  // namespace semvs
