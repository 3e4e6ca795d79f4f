// Fuzzes the scene loader (loadScene, src/io/scene.cpp) with arbitrary scene files. A bad file must be
// rejected with semvs::Error (one line naming the file and key); any other exception, a crash, a hang or a
// sanitizer report is a finding.
#include "fuzz_support.hpp"

#include "semvs/core/status.hpp"
#include "semvs/io/scene.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  // The bundled scenes name their texture ../textures/gold.png; the loader only checks that it exists, so an
  // empty file there lets valid scenes load all the way.
  static const bool texture_made = !semvs::fuzz::writeInput(nullptr, 0, "textures/gold.png").empty();
  (void)texture_made;
  const std::string path = semvs::fuzz::writeInput(data, size, "scenes/scene.yaml");
  try {
    const semvs::Scene scene = semvs::loadScene(path);
    (void)scene;
  } catch (const semvs::Error& e) {
    semvs::fuzz::checkRefusal(e.what(), path);
  }
  return 0;
}
