#pragma once
// YAML documents for the project's loaders: one document per file (a second "---" document would be dropped
// without a word) and no key twice in a map (yaml-cpp keeps both and a lookup takes the first, so a repeated
// key would be silently ignored).

#include <yaml-cpp/yaml.h>

#include <string>

namespace semvs {

// Parses `text` as one YAML document; throws semvs::Error naming `who` for a second document or a key given
// twice (in any map, at any depth). YAML syntax errors come out as YAML::Exception, as from YAML::Load.
YAML::Node loadSingleYamlDocument(const std::string& text, const std::string& who);

// yaml-cpp's words for a parse error as part of one message line: "line L, column C: WHAT". yaml-cpp puts the
// offending character in its message as it is (e.g. "unknown escape character: " and a newline), so control
// characters are shown as spaces and a long message is cut (core/echo.hpp).
std::string yamlErrorText(const YAML::Exception& e);

}  // namespace semvs
