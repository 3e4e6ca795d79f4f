#include "cli.hpp"

#include "interrupt.hpp"

#include "semvs/core/status.hpp"
#include "semvs/io/input_file.hpp"
#include "semvs/io/usage_error.hpp"

#include <opencv2/core/utils/logger.hpp>

#include <unistd.h>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <limits>
#include <sstream>

namespace semvs::cli {

void printError(const std::string& program, const std::string& message) {
  // Every control character, not only newlines: a carriage return or an escape from a file name or a value
  // would break the one line too. Not cut: the message's parts echo user values through semvs::echoed.
  std::string line = message;
  for (char& c : line)
    if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) c = ' ';
  std::cerr << program << ": error: " << line << std::endl;
}

void progress(const std::string& program, int i, int n, const std::string& what) {
  static const bool tty = ::isatty(2) == 1;
  if (tty) {
    std::fprintf(stderr, "\r%s: %d of %d (%s)\033[K%s", program.c_str(), i, n, what.c_str(),
                 i == n ? "\n" : "");
  } else if (i == n || i == 1 || (n >= 10 && i % (n / 10) == 0)) {
    std::fprintf(stderr, "%s: %d of %d (%s)\n", program.c_str(), i, n, what.c_str());
  }
  std::fflush(stderr);
}

CLI::Validator finiteIn(double lo, double hi) {
  std::ostringstream range;
  range << "a finite number in [" << lo << ", " << hi << "]";
  const std::string expected = range.str();
  return CLI::Validator(
      [lo, hi, expected](std::string& text) -> std::string {
        double v = 0;
        if (!CLI::detail::lexical_cast(text, v) || !std::isfinite(v) || v < lo || v > hi)
          return "expected " + expected + ", got '" + text + "'";
        return "";
      },
      expected, "FINITE");
}

CLI::Validator nonEmptyPath() {
  return CLI::Validator(
      [](std::string& text) -> std::string {
        return text.empty() ? "expected a path, got an empty string" : "";
      },
      "", "NONEMPTY");
}

CLI::Validator inputFile(const std::string& what) {
  return CLI::Validator(
      [what](std::string& path) -> std::string {
        try {
          checkInputFile(path, std::numeric_limits<std::uintmax_t>::max(), what);
        } catch (const semvs::Error& e) {
          return e.what();
        }
        return "";
      },
      "", "FILE");
}

int parse(CLI::App& app, int argc, char** argv) {
  // OpenCV's log lines ("[ WARN:0@0.1] ...") are not this tool's messages; failures are reported by it.
  cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_SILENT);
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

void declareSceneInputs(semvs::OutputSet& outputs, const std::string& scene_file, const semvs::Scene& scene) {
  outputs.addInput(scene_file, "--scene");
  outputs.addInput(scene.sample.texture, "the scene's sample.texture");
}

void declareRunOutputs(semvs::OutputSet& outputs, const RunOutputs& paths,
                       const std::vector<std::string>& plot_files) {
  if (!paths.json.empty()) outputs.addOutput(paths.json, "--json");
  if (!paths.log.empty()) outputs.addOutput(paths.log, "--log");
  if (paths.plots.empty()) return;
  outputs.addOutputDirectory(paths.plots, "--plots");
  for (const std::string& name : plot_files) outputs.addImageOutput(paths.plots + "/" + name, "--plots");
}

namespace {
// After SIGINT or SIGTERM whatever ended the body: one line, exit 128 + the signal (interrupt.hpp).
int interruptedExit(const std::string& program, const std::string& what) {
  const int sig = interruptSignal();
  std::string line = program + ": interrupted by " + signalName(sig);
  if (!what.empty()) line += ": " + what;
  for (char& c : line)
    if (c == '\n' || c == '\r') c = ' ';
  std::cerr << line << "\n";
  return 128 + sig;
}
}  // namespace

int run(const std::string& program, const std::function<int()>& body) {
  installInterruptHandlers();
  try {
    const int code = body();
    if (interrupted()) return interruptedExit(program, "after its outputs were written");
    return code;
  } catch (const Interrupted& e) {
    return interruptedExit(program, std::string(e.what()) + "; no outputs written");
  } catch (const semvs::UsageError& e) {
    if (interrupted()) return interruptedExit(program, std::string(e.what()) + "; no outputs written");
    printError(program, e.what());
    return kExitUsage;
  } catch (const semvs::Error& e) {
    if (interrupted()) return interruptedExit(program, std::string(e.what()) + "; no outputs written");
    printError(program, e.what());
  } catch (const std::exception& e) {
    if (interrupted()) return interruptedExit(program, std::string(e.what()) + "; no outputs written");
    printError(program, e.what());
  }
  return kExitFailure;
}

}  // namespace semvs::cli
