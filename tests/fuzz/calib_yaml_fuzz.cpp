// Fuzzes the calib.yaml loader (loadCalibrationYaml, src/calibration/calibration_io.cpp). A bad file must be
// rejected with semvs::Error naming the file and the key; a file that loads is saved and loaded again and
// must come back the same (or be refused by the writer with semvs::Error).
#include "fuzz_support.hpp"

#include "semvs/calibration/calibration_io.hpp"
#include "semvs/core/status.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = semvs::fuzz::writeInput(data, size, "calib.yaml");
  semvs::CalibrationFile file;
  try {
    file = semvs::loadCalibrationYaml(path);
  } catch (const semvs::Error& e) {
    semvs::fuzz::checkRefusal(e.what(), path);
    return 0;
  }
  const std::string again = (semvs::fuzz::scratchDirectory() / "calib_again.yaml").string();
  try {
    semvs::saveCalibrationYaml(file, again);
  } catch (const semvs::Error&) {  // e.g. a visp_xml name the YAML emitter cannot write
    return 0;
  }
  const semvs::CalibrationFile back = semvs::loadCalibrationYaml(again);
  if (back.model != file.model || back.width != file.width || back.height != file.height ||
      back.distortion_model != file.distortion_model || back.visp_xml != file.visp_xml)
    __builtin_trap();
  return 0;
}
