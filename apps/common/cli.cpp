#include "cli.hpp"

#include "semvs/core/status.hpp"

#include <iostream>

namespace semvs::cli {

void printError(const std::string& program, const std::string& message) {
  std::string line = message;
  for (char& c : line)
    if (c == '\n') c = ' ';
  std::cerr << program << ": error: " << line << std::endl;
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
  } catch (const semvs::Error& e) {
    printError(program, e.what());
  } catch (const std::exception& e) {
    printError(program, e.what());
  }
  return kExitFailure;
}

}  // namespace semvs::cli
