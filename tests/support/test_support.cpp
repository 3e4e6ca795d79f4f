#include "test_support.hpp"

#include "semvs/core/status.hpp"

#include <gtest/gtest.h>
#include <algorithm>

#include <sys/wait.h>
#include <unistd.h>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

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
  // ctest runs each test in its own process, several at once: a directory per test keeps two tests of one
  // fixture from removing each other's files.
  fs::path dir = fs::path(SEMVS_BINARY_DIR) / "test_scratch" / name;
  if (const auto* info = ::testing::UnitTest::GetInstance()->current_test_info())
    dir /= std::string(info->test_suite_name()) + "." + info->name();
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir.string();
}

std::string readFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

void writeFile(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary) << bytes;
}

int lineCount(const std::string& text) {
  return static_cast<int>(std::count(text.begin(), text.end(), '\n'));
}

std::string errorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

std::string dataPath(const std::string& relative) {
  return std::string(SEMVS_TEST_DATA_DIR) + "/" + relative;
}

CommandResult runCommand(const std::string& command_line) {
  namespace fs = std::filesystem;
  static int counter = 0;
  const fs::path dir = fs::path(SEMVS_BINARY_DIR) / "test_scratch" / "commands";
  fs::create_directories(dir);
  const std::string stem = (dir / (std::to_string(::getpid()) + "_" + std::to_string(counter++))).string();
  const std::string full = command_line + " > " + stem + ".out 2> " + stem + ".err < /dev/null";
  const int status = std::system(full.c_str());
  CommandResult r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = readFile(stem + ".out");
  r.err = readFile(stem + ".err");
  fs::remove(stem + ".out");
  fs::remove(stem + ".err");
  return r;
}

std::string app(const std::string& name) {
  return std::string(SEMVS_APPS_DIR) + "/" + name;
}

}  // namespace semvs::test
