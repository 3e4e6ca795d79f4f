// The scene key stage.sem_from_stage_base (docs/scene-file.md): read, written back, used by the simulation,
// and refused outside its bounds with one line naming the key.
#include "semvs/devices/sim/simulation.hpp"
#include "semvs/io/scene.hpp"
#include "test_support.hpp"

#include <gtest/gtest.h>

namespace semvs {
namespace {

std::string sceneWith(const std::string& dir, const std::string& value) {
  const std::string text = test::readFile(test::dataPath("scenes/gold_5000x.yaml"));
  const std::string path = dir + "/scene.yaml";
  std::string s = text;
  const size_t at = s.find("../textures/gold.png");
  s.replace(at, std::string("../textures/gold.png").size(), test::dataPath("textures/gold.png"));
  test::writeFile(path, s + "  sem_from_stage_base: " + value + "\n");
  return path;
}

TEST(SceneSemFromStageBase, ReadWrittenBackAndUsedByTheSimulation) {
  const std::string dir = test::scratchDirectory("SceneSemFromStageBase");
  const Scene s = loadScene(sceneWith(dir, "[2.0e-6, -1.0e-6, 4.99e-3, 178, 1.5, -2]"));
  ASSERT_TRUE(s.stage.sem_from_stage_base.has_value());
  EXPECT_EQ(s.stage.sem_from_stage_base->toArray(),
            (std::array<double, 6>{2e-6, -1e-6, 4.99e-3, 178, 1.5, -2}));
  saveScene(s, dir + "/copy.yaml");
  const Scene t = loadScene(dir + "/copy.yaml");
  ASSERT_TRUE(t.stage.sem_from_stage_base.has_value());
  EXPECT_EQ(t.stage.sem_from_stage_base->toArray(), s.stage.sem_from_stage_base->toArray());
  const Simulation sim = makeSimulation(s);
  const Eigen::Matrix4d d = toEigen(sim.cMf) - toEigen(toHomogeneous(*s.stage.sem_from_stage_base));
  EXPECT_LT(d.norm(), 1e-15);
  // Without the key: the default.
  const Scene u = loadScene(test::dataPath("scenes/gold_5000x.yaml"));
  EXPECT_FALSE(u.stage.sem_from_stage_base.has_value());
  EXPECT_LT((toEigen(semFromStageBase(u)) - toEigen(semFromStageBase(5e-3))).norm(), 1e-15);
}

TEST(SceneSemFromStageBase, OutOfBoundsIsOneLineNamingTheKey) {
  const std::string dir = test::scratchDirectory("SceneSemFromStageBase");
  for (const std::string v :
       {"[2.0e-3, 0, 5.0e-3, 180, 0, 0]", "[0, 0, 5.2e-3, 180, 0, 0]", "[0, 0, 5.0e-3, 168, 0, 0]",
        "[0, 0, 5.0e-3, 180, 0, 11]", "[0, 0, .nan, 180, 0, 0]"}) {
    const std::string path = sceneWith(dir, v);
    const std::string e = test::errorOf([&] { loadScene(path); });
    EXPECT_NE(e.find(path + ": key 'stage.sem_from_stage_base'"), std::string::npos) << v << ": " << e;
    EXPECT_EQ(e.find('\n'), std::string::npos) << e;
  }
}

}  // namespace
}  // namespace semvs
