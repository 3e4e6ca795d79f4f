#pragma once
// Helpers shared by the tests: numeric differentiation, scratch directories and files, running the tools.

#include <Eigen/Core>

#include <functional>
#include <string>

namespace semvs::test {

// Central-difference Jacobian of f at x with per-coordinate steps h.
Eigen::MatrixXd numericJacobian(const std::function<Eigen::VectorXd(const Eigen::VectorXd&)>& f,
                                const Eigen::VectorXd& x, const Eigen::VectorXd& h);

// max |A - B| / max(max |B|, floor): a relative error that is not fooled by near-zero entries.
double relativeError(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, double floor = 1e-300);

// A fresh, empty directory under the build tree: test_scratch/NAME/SUITE.TEST for the running test.
std::string scratchDirectory(const std::string& name);

// The whole content of a file ("" if it cannot be read) and a file written with exactly `bytes`.
std::string readFile(const std::string& path);
void writeFile(const std::string& path, const std::string& bytes);

// The number of lines of a tool's stderr ('\n' count): the CLI tests' "one line" checks.
int lineCount(const std::string& text);

// The message of the semvs::Error that f() throws, "" if it throws none.
std::string errorOf(const std::function<void()>& f);

// Path of a file in the repository's data/ directory.
std::string dataPath(const std::string& relative);

struct CommandResult {
  int exit_code = -1;
  std::string out;  // standard output
  std::string err;  // standard error
};
// Runs a shell command line, capturing both streams (through temporary files).
CommandResult runCommand(const std::string& command_line);
// Path of a semvs tool in the build tree, e.g. app("semvs-simulate").
std::string app(const std::string& name);

}  // namespace semvs::test
