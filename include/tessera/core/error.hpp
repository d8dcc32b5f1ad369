#pragma once
// tessera::Error — the one exception type the library throws for bad external input
// (files, caller arrays, options). Expected degeneracies are counted in results instead.

#include <cstdint>
#include <stdexcept>
#include <string>

namespace tessera {

enum class ErrorCode : std::uint8_t {
  kIo,               ///< file missing, unreadable, unwritable
  kParse,            ///< malformed file contents (message names line or byte offset)
  kInvalidArgument,  ///< an option or caller array out of its documented range
  kUnsupported,      ///< a valid but unsupported format feature
  kDegenerate,       ///< input that cannot produce a result (e.g. empty cloud)
  kInternal,         ///< a broken internal invariant; please report
};

/// Human-readable name of a code ("io", "parse", ...).
const char* to_string(ErrorCode code) noexcept;

/// Thrown by every public entry point on bad input. what() is one line that names
/// the file and the line or byte offset (or the option) that is wrong.
class Error : public std::runtime_error {
 public:
  Error(ErrorCode code, const std::string& message) : std::runtime_error(message), code_(code) {}
  ErrorCode code() const noexcept { return code_; }

 private:
  ErrorCode code_;
};

}  // namespace tessera
