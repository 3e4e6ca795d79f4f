#include "semvs/io/yaml_document.hpp"

#include "semvs/core/status.hpp"

#include <set>
#include <vector>

namespace semvs {
namespace {

void refuseDuplicateKeys(const YAML::Node& node, const std::string& who, int depth) {
  if (depth > 64) return;  // the loaders refuse deeper files on their own; no unbounded recursion here
  if (node.IsMap()) {
    std::set<std::string> seen;
    for (const auto& kv : node) {
      if (kv.first.IsScalar() && !seen.insert(kv.first.Scalar()).second) {
        const std::string key = kv.first.Scalar();
        throw Error(who + ": key '" + (key.size() > 60 ? key.substr(0, 60) + "..." : key) +
                    "' is given twice (line " + std::to_string(kv.first.Mark().line + 1) + ")");
      }
      refuseDuplicateKeys(kv.second, who, depth + 1);
    }
  } else if (node.IsSequence()) {
    for (const auto& e : node) refuseDuplicateKeys(e, who, depth + 1);
  }
}

}  // namespace

YAML::Node loadSingleYamlDocument(const std::string& text, const std::string& who) {
  const std::vector<YAML::Node> docs = YAML::LoadAll(text);
  if (docs.size() > 1)
    throw Error(who + ": holds " + std::to_string(docs.size()) +
                " YAML documents (separated by ---); expected one");
  const YAML::Node root = docs.empty() ? YAML::Node() : docs.front();
  refuseDuplicateKeys(root, who, 0);
  return root;
}

}  // namespace semvs
