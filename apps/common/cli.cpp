#include "cli.hpp"

#include "semvs/core/status.hpp"
#include "semvs/io/usage_error.hpp"

#include <cstdio>
#include <iostream>
#include <unistd.h>

namespace semvs::cli {

void printError(const std::string& program, const std::string& message) {
  std::string line = message;
  for (char& c : line)
    if (c == '\n') c = ' ';
  std::cerr << program << ": error: " << line << std::endl;
}

void progress(const std::string& program, int i, int n, const std::string& what) {
  static const bool tty = ::isatty(2) == 1;
  if (tty) {
    std::fprintf(stderr, "\r%s: %d of %d (%s)\033[K%s", program.c_str(), i, n, what.c_str(), i == n ? "\n" : "");
  } else if (i == n || i == 1 || (n >= 10 && i % (n / 10) == 0)) {
    std::fprintf(stderr, "%s: %d of %d (%s)\n", program.c_str(), i, n, what.c_str());
  }
  std::fflush(stderr);
}

int parse(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    std::cout << app.help();
    return kExitOk;
  } catch (const CLI::ParseError& e) {
    printError(app.get_name(), e.what());
    return kExitUsage;
  }
  return -1;
}

int run(const std::string& program, const std::function<int()>& body) {
  try {
    return body();
  } catch (const semvs::UsageError& e) {
    printError(program, e.what());
    return kExitUsage;
  } catch (const semvs::Error& e) {
    printError(program, e.what());
  } catch (const std::exception& e) {
    printError(program, e.what());
  }
  return kExitFailure;
}

}  // namespace semvs::cli
