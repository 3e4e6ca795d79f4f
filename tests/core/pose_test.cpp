#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"
#include "semvs/devices/stage.hpp"

#include <visp3/core/vpRotationMatrix.h>
#include <visp3/core/vpRzyxVector.h>

#include <gtest/gtest.h>

namespace semvs {
namespace {

TEST(StagePose, RotationIsRzRyRxAsViSPsRzyxVector) {
  const StagePose p{1e-3, -2e-3, 0.5e-3, 3.0, -5.0, 12.0};
  const vpHomogeneousMatrix M = toHomogeneous(p);
  // ViSP's vpRzyxVector(phi, theta, psi) builds Rz(phi) Ry(theta) Rx(psi).
  const vpRotationMatrix R(vpRzyxVector(deg2rad(12.0), deg2rad(-5.0), deg2rad(3.0)));
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) EXPECT_NEAR(M[i][j], R[i][j], 1e-15);
  EXPECT_DOUBLE_EQ(M[0][3], 1e-3);
  const StagePose q = toStagePose(M);
  EXPECT_NEAR(q.rx_deg, 3.0, 1e-12);
  EXPECT_NEAR(q.ry_deg, -5.0, 1e-12);
  EXPECT_NEAR(q.rz_deg, 12.0, 1e-12);
  EXPECT_NEAR(q.z, 0.5e-3, 1e-18);
}

TEST(StageLimits, CheckNamesTheCoordinateAndItsRange) {
  StageLimits limits;
  EXPECT_TRUE(limits.check(StagePose{1e-3, 0, 0, 0, 0, 10}).isOk());
  const Status st = limits.check(StagePose{0, 0, 4e-3, 0, 0, 0});
  EXPECT_EQ(st.code(), StatusCode::kPoseUnreachable);
  EXPECT_NE(st.toString().find("z = 0.004 m is outside [-0.003, 0.003] m"), std::string::npos)
      << st.toString();
  EXPECT_FALSE(limits.contains(StagePose{0, 0, 0, 0, 0, 15.5}));
  EXPECT_FALSE(limits.contains(StagePose{std::nan(""), 0, 0, 0, 0, 0}));
}

}  // namespace
}  // namespace semvs
