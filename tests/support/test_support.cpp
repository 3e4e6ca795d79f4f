#include "test_support.hpp"

#include <filesystem>

namespace semvs::test {

Eigen::MatrixXd numericJacobian(const std::function<Eigen::VectorXd(const Eigen::VectorXd&)>& f,
                                const Eigen::VectorXd& x, const Eigen::VectorXd& h) {
  const Eigen::VectorXd f0 = f(x);
  Eigen::MatrixXd J(f0.size(), x.size());
  for (int i = 0; i < x.size(); ++i) {
    Eigen::VectorXd xp = x, xm = x;
    xp[i] += h[i];
    xm[i] -= h[i];
    J.col(i) = (f(xp) - f(xm)) / (2 * h[i]);
  }
  return J;
}

double relativeError(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, double floor) {
  const double scale = std::max(B.cwiseAbs().maxCoeff(), floor);
  return (A - B).cwiseAbs().maxCoeff() / scale;
}

std::string scratchDirectory(const std::string& name) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::path(SEMVS_BINARY_DIR) / "test_scratch" / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir.string();
}

std::string dataPath(const std::string& relative) { return std::string(SEMVS_TEST_DATA_DIR) + "/" + relative; }

}  // namespace semvs::test
