#pragma once
// What every semvs tool shares: one-line errors, exit codes, and running a tool body safely.
//   exit 0: success; 1: the run failed (bad file, device fault, did not converge when asked to);
//   2: usage error (bad or missing argument).

#include <CLI/CLI.hpp>

#include <functional>
#include <string>

namespace semvs::cli {

constexpr int kExitOk = 0;
constexpr int kExitFailure = 1;
constexpr int kExitUsage = 2;

// Parses argv with CLI11; on a usage error prints "PROGRAM: error: MESSAGE" on one line and returns 2,
// on --help prints the help and returns 0; returns -1 when the program should go on.
int parse(CLI::App& app, int argc, char** argv);

// Runs body(), turning semvs::Error and std::exception into "PROGRAM: error: MESSAGE" (one line) and
// exit code 1; semvs::UsageError (io/usage_error.hpp) into the same line and exit code 2.
int run(const std::string& program, const std::function<int()>& body);

// Progress of long work on stderr: "PROGRAM: i of n (what)". On a terminal one line is rewritten in place;
// otherwise (a log file, CI) a line is printed about every tenth of the work, and at the end.
void progress(const std::string& program, int i, int n, const std::string& what);

// Prints "PROGRAM: error: MESSAGE" on stderr.
void printError(const std::string& program, const std::string& message);

}  // namespace semvs::cli
