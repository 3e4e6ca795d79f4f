// The smallest program a lab would write: project a point with the SEM's parallel model.
#include <semvs/camera/parallel_projection.hpp>

#include <cmath>
#include <iostream>

int main() {
  semvs::ParallelProjection camera(8970.0 * 1000, 8970.0 * 1000, 512, 384);
  const Eigen::Vector2d uv = camera.project(Eigen::Vector3d(1e-6, -2e-6, 5e-3));
  std::cout << "u=" << uv.x() << " v=" << uv.y() << "\n";
  const bool ok = std::abs(uv.x() - (512 + 8.97)) < 1e-9 && std::abs(uv.y() - (384 - 17.94)) < 1e-9;
  return ok ? 0 : 1;
}
