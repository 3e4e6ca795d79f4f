#include "semvs/io/yaml_document.hpp"

#include "semvs/core/echo.hpp"
#include "semvs/core/status.hpp"

#include <yaml-cpp/eventhandler.h>
#include <yaml-cpp/parser.h>

#include <set>
#include <sstream>

namespace semvs {
namespace {

// Parses and forgets: counting documents must not build them all (a file of 16 MiB of "---" is five
// million documents, which YAML::LoadAll would hold as nodes).
class IgnoreEvents : public YAML::EventHandler {
 public:
  void OnDocumentStart(const YAML::Mark&) override {}
  void OnDocumentEnd() override {}
  void OnNull(const YAML::Mark&, YAML::anchor_t) override {}
  void OnAlias(const YAML::Mark&, YAML::anchor_t) override {}
  void OnScalar(const YAML::Mark&, const std::string&, YAML::anchor_t, const std::string&) override {}
  void OnSequenceStart(const YAML::Mark&, const std::string&, YAML::anchor_t,
                       YAML::EmitterStyle::value) override {}
  void OnSequenceEnd() override {}
  void OnMapStart(const YAML::Mark&, const std::string&, YAML::anchor_t, YAML::EmitterStyle::value) override {
  }
  void OnMapEnd() override {}
};

// True when `text` holds a second document (stops there).
bool hasSecondDocument(const std::string& text) {
  std::istringstream in(text);
  YAML::Parser parser(in);
  IgnoreEvents ignore;
  return parser.HandleNextDocument(ignore) && parser.HandleNextDocument(ignore);
}

void refuseDuplicateKeys(const YAML::Node& node, const std::string& who, int depth) {
  if (depth > 64) return;  // the loaders refuse deeper files on their own; no unbounded recursion here
  if (node.IsMap()) {
    std::set<std::string> seen;
    for (const auto& kv : node) {
      if (kv.first.IsScalar() && !seen.insert(kv.first.Scalar()).second) {
        const std::string key = kv.first.Scalar();
        throw Error(who + ": key '" + echoed(key) + "' is given twice (line " +
                    std::to_string(kv.first.Mark().line + 1) + ")");
      }
      refuseDuplicateKeys(kv.second, who, depth + 1);
    }
  } else if (node.IsSequence()) {
    for (const auto& e : node) refuseDuplicateKeys(e, who, depth + 1);
  }
}

}  // namespace

YAML::Node loadSingleYamlDocument(const std::string& text, const std::string& who) {
  const YAML::Node root = YAML::Load(text);
  if (hasSecondDocument(text)) throw Error(who + ": holds more than one YAML document (---); expected one");
  refuseDuplicateKeys(root, who, 0);
  return root;
}

std::string yamlErrorText(const YAML::Exception& e) {
  const std::string where = e.mark.is_null() ? ""
                                             : "line " + std::to_string(e.mark.line + 1) + ", column " +
                                                   std::to_string(e.mark.column + 1) + ": ";
  return where + echoed(e.msg, 2 * kMaxEchoedChars);
}

}  // namespace semvs
