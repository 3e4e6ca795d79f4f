#pragma once
// What every semvs tool shares: one-line errors, exit codes, and running a tool body safely.
//   exit 0: success.
//   exit 2, usage error: the command line itself is wrong, which is known before any file is opened: an
//     unknown or missing option, a malformed value, a value outside its documented range (NaN and
//     infinities included), an empty path, an input path that names no readable regular file (missing, a
//     directory, a FIFO, a device). Checked at parsing by the validators below.
//   exit 1, the run failed: an input file that exists but whose content is wrong (a bad key, a corrupt or
//     oversized image), a device fault, an output whose write fails after the up-front checks (a full disk),
//     not converging when asked to. The outputs' own checks (io/output_set.hpp) are usage errors.

#include "semvs/core/echo.hpp"
#include "semvs/io/output_set.hpp"
#include "semvs/io/scene.hpp"

#include <CLI/CLI.hpp>

#include <functional>
#include <string>
#include <vector>

namespace semvs::cli {

constexpr int kExitOk = 0;
constexpr int kExitFailure = 1;
constexpr int kExitUsage = 2;

// Validators for options (CLI11's PositiveNumber and Range let NaN through):
// a finite number in [lo, hi];
CLI::Validator finiteIn(double lo, double hi);
// a path that is not empty (an output named "" is a mistake, not "no output");
CLI::Validator nonEmptyPath();
// a readable regular file (io/input_file.hpp's checkInputFile; its size is checked when it is read).
CLI::Validator inputFile(const std::string& what);

// Parses argv with CLI11; on a usage error prints "PROGRAM: error: MESSAGE" on one line and returns 2,
// on --help prints the help and returns 0; returns -1 when the program should go on.
int parse(CLI::App& app, int argc, char** argv);

// Runs body(), turning semvs::Error and std::exception into "PROGRAM: error: MESSAGE" (one line) and
// exit code 1; semvs::UsageError (io/usage_error.hpp) into the same line and exit code 2. It installs the
// SIGINT/SIGTERM handlers first (interrupt.hpp): after a signal, whatever ends the body is reported as
// "PROGRAM: interrupted by SIGINT: ..." with exit code 128 + the signal.
int run(const std::string& program, const std::function<int()>& body);

// Progress of long work on stderr: "PROGRAM: i of n (what)". On a terminal one line is rewritten in place;
// otherwise (a log file, CI) a line is printed about every tenth of the work, and at the end.
void progress(const std::string& program, int i, int n, const std::string& what);

// The run's --json, --log and --plots DIR outputs; "" for an option not given.
struct RunOutputs {
  std::string json, log, plots;
};
// Declares the scene file and its texture as inputs of `outputs`.
void declareSceneInputs(semvs::OutputSet& outputs, const std::string& scene_file, const semvs::Scene& scene);
// Declares the outputs given, with the images the tool may write in --plots DIR (plot_files: names in DIR).
void declareRunOutputs(semvs::OutputSet& outputs, const RunOutputs& paths,
                       const std::vector<std::string>& plot_files);

// Prints "PROGRAM: error: MESSAGE" on stderr.
void printError(const std::string& program, const std::string& message);

}  // namespace semvs::cli
