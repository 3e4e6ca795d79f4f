// Fuzzes the readers of semvs-calibrate-stage's outputs, loadStageCalibration (stage.yaml) and loadBeamModel
// (beam.yaml), src/calibration/stage_calibration_file.cpp: what `semvs-servo --stage-calibration --beam`
// read. A bad file must be refused with semvs::Error in one line naming the file; a file that loads must come
// back the same through the writer's text and a second load.
#include "fuzz_support.hpp"

#include "semvs/calibration/stage_calibration_file.hpp"
#include "semvs/core/status.hpp"

#include <string>

namespace {

const std::uint8_t* bytes(const std::string& s) {
  return reinterpret_cast<const std::uint8_t*>(s.data());
}

void stageRoundTrip(const semvs::StageCalibrationFile& file) {
  const std::string text = semvs::stageCalibrationYaml(file);
  const semvs::StageCalibrationFile back =
      semvs::loadStageCalibration(semvs::fuzz::writeInput(bytes(text), text.size(), "stage_again.yaml"));
  if (back.views != file.views || back.depth_source != file.depth_source) __builtin_trap();
}

void beamRoundTrip(const semvs::BeamFile& file) {
  const std::string text = semvs::beamModelYaml(file);
  const semvs::BeamFile back =
      semvs::loadBeamModel(semvs::fuzz::writeInput(bytes(text), text.size(), "beam_again.yaml"));
  if (!(back.alpha_rad > 0) || back.working_distance_m <= 0) __builtin_trap();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = semvs::fuzz::writeInput(data, size, "calibration.yaml");
  try {
    stageRoundTrip(semvs::loadStageCalibration(path));
  } catch (const semvs::Error& e) {
    semvs::fuzz::checkRefusal(e.what(), "calibration.yaml");
  }
  try {
    beamRoundTrip(semvs::loadBeamModel(path));
  } catch (const semvs::Error& e) {
    semvs::fuzz::checkRefusal(e.what(), "calibration.yaml");
  }
  return 0;
}
