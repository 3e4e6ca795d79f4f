// Fuzzes the reading of the ViSP camera XML that semvs-calibrate writes (saveVispCameraXml,
// src/calibration/calibration_io.cpp): semvs writes it, a lab reads it back with ViSP's vpXmlParserCamera, so
// this target runs that parser (third-party code) on arbitrary files, for both models the file may hold.
#include "fuzz_support.hpp"

#include <visp3/core/vpCameraParameters.h>
#include <visp3/core/vpException.h>
#include <visp3/core/vpXmlParserCamera.h>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = semvs::fuzz::writeInput(data, size, "camera.xml");
  for (const auto model : {vpCameraParameters::perspectiveProjWithoutDistortion,
                           vpCameraParameters::perspectiveProjWithDistortion}) {
    try {
      vpXmlParserCamera parser;
      vpCameraParameters cam;
      (void)parser.parse(cam, path, "semvs", model, 0, 0);
    } catch (const vpException&) {
    }
  }
  return 0;
}
