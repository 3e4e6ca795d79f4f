#pragma once
// How an error message shows a value that came from a file or a command line (the messages of
// core/status.hpp's semvs::Error are one line naming the input and what was expected).

#include <cstddef>
#include <string>

namespace semvs {

// Every control character (a newline, a tab, an escape) becomes a space, so that the message stays one line,
// and a value longer than max_chars is cut there (at a UTF-8 character boundary) and ends in "...", so that
// a 10 MB value is not echoed whole.
constexpr size_t kMaxEchoedChars = 60;
std::string echoed(const std::string& value, size_t max_chars = kMaxEchoedChars);

// The text with every control character turned into a space, whole (what echoed() does without the cut).
std::string oneLine(std::string text);

}  // namespace semvs
