#pragma once
// Internals shared by the format readers and writers: located errors, a line cursor
// over in-memory text, number parsing/printing with <charconv>, and a buffered writer
// onto a file descriptor. Nothing here is public API.

#include <charconv>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>
#include <vector>

#include "tessera/core/error.hpp"
#include "tessera/core/progress.hpp"
#include "tessera/core/triangle_mesh.hpp"
#include "tessera/io/io.hpp"

namespace tessera::io_detail {

// ---- errors: "<file>:<line>: msg" for text, "<file>: byte <offset>: msg" for binary ----

[[noreturn]] void fail(ErrorCode code, const std::string& file, const std::string& message);
[[noreturn]] void fail_line(ErrorCode code, const std::string& file, std::size_t line, const std::string& message);
[[noreturn]] void fail_offset(ErrorCode code, const std::string& file, std::size_t offset, const std::string& message);

// ---- text ----

/// Walks `text` line by line ('\n' or '\r\n' end a line). Line numbers are
/// 1-based and name the line most recently returned by next().
class LineCursor {
 public:
  explicit LineCursor(std::string_view text, std::size_t first_line = 1) : text_(text), line_(first_line - 1) {}
  /// False at the end of the text; otherwise `line` is the next line without its terminator.
  bool next(std::string_view& line) {
    if (pos_ >= text_.size()) return false;
    const char* begin = text_.data() + pos_;
    const std::size_t rest = text_.size() - pos_;
    const void* nl = std::memchr(begin, '\n', rest);
    std::size_t len = nl ? static_cast<std::size_t>(static_cast<const char*>(nl) - begin) : rest;
    pos_ += nl ? len + 1 : len;
    if (len > 0 && begin[len - 1] == '\r') --len;
    line = std::string_view(begin, len);
    ++line_;
    return true;
  }
  std::size_t line_number() const { return line_; }
  /// Byte offset of the first character not yet returned.
  std::size_t offset() const { return pos_; }

 private:
  std::string_view text_;
  std::size_t pos_ = 0;
  std::size_t line_;
};

inline bool is_space(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v'; }

/// Splits whitespace-separated tokens off the front of a line.
class Tokens {
 public:
  explicit Tokens(std::string_view s) : p_(s.data()), end_(s.data() + s.size()) {}
  /// The next token, or an empty view when none is left.
  std::string_view next() {
    while (p_ < end_ && is_space(*p_)) ++p_;
    const char* b = p_;
    while (p_ < end_ && !is_space(*p_)) ++p_;
    return std::string_view(b, static_cast<std::size_t>(p_ - b));
  }
  bool done() {
    while (p_ < end_ && is_space(*p_)) ++p_;
    return p_ == end_;
  }
  const char* pos() const { return p_; }

 private:
  const char* p_;
  const char* end_;
};

/// Strips a '#' comment and surrounding whitespace.
inline std::string_view strip_comment(std::string_view line) {
  if (const auto hash = line.find('#'); hash != std::string_view::npos) line = line.substr(0, hash);
  while (!line.empty() && is_space(line.front())) line.remove_prefix(1);
  while (!line.empty() && is_space(line.back())) line.remove_suffix(1);
  return line;
}

/// Parses the whole token as a double ('+' prefix allowed). False if it is not a number.
/// "nan"/"inf" parse (callers check finiteness to report them as such).
inline bool parse_double(std::string_view tok, double& out) {
  const char* b = tok.data();
  const char* e = b + tok.size();
  if (b < e && *b == '+') ++b;
  if (b == e) return false;
  const auto [ptr, ec] = std::from_chars(b, e, out);
  if (ec == std::errc::result_out_of_range) {
    // Overflow to ±inf / underflow to 0, as strtod would; callers reject the infinite ones.
    out = std::strtod(std::string(b, e).c_str(), nullptr);
    return ptr == e;
  }
  return ec == std::errc() && ptr == e;
}

/// Parses the whole token as a signed 64-bit integer ('+' prefix allowed).
inline bool parse_int(std::string_view tok, std::int64_t& out) {
  const char* b = tok.data();
  const char* e = b + tok.size();
  if (b < e && *b == '+') ++b;
  if (b == e) return false;
  const auto [ptr, ec] = std::from_chars(b, e, out);
  return ec == std::errc() && ptr == e;
}

/// Appends the shortest decimal that reads back as exactly `v` (≤ 17 significant digits).
inline void append_double(std::string& out, double v) {
  char buf[32];
  const auto [ptr, ec] = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, static_cast<std::size_t>(ptr - buf));
}

inline void append_uint(std::string& out, std::uint64_t v) {
  char buf[24];
  const auto [ptr, ec] = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, static_cast<std::size_t>(ptr - buf));
}

// ---- output ----

/// Buffered writes to an open descriptor; throws Error(kIo) naming `name` on failure.
class OutputBuffer {
 public:
  static constexpr std::size_t kFlushBytes = std::size_t{1} << 20;
  OutputBuffer(int fd, std::string name) : fd_(fd), name_(std::move(name)) { buf_.reserve(kFlushBytes + 4096); }
  std::string& text() { return buf_; }
  void append(const void* data, std::size_t size) { buf_.append(static_cast<const char*>(data), size); }
  /// Flushes when the buffer is over kFlushBytes; call after each record.
  void maybe_flush() {
    if (buf_.size() >= kFlushBytes) flush();
  }
  void flush();
  /// Flushes, then writes `size` bytes straight from `data` (no copy through the buffer).
  void write_direct(const void* data, std::size_t size);

 private:
  int fd_;
  std::string name_;
  std::string buf_;
};

/// Asks for transparent huge pages on a large, not yet touched allocation: a 10M-point
/// read otherwise spends much of its time in 4 KiB page faults. A hint; never fails.
void advise_huge_pages(void* data, std::size_t bytes);

// ---- per-format entry points (the bytes are the whole file) ----

TriangleMesh read_ply(std::string_view bytes, const std::string& name, const ProgressCallback& progress);
TriangleMesh read_obj(std::string_view bytes, const std::string& name, const ProgressCallback& progress);
TriangleMesh read_off(std::string_view bytes, const std::string& name, const ProgressCallback& progress);
TriangleMesh read_xyz(std::string_view bytes, const std::string& name, const ProgressCallback& progress);

/// What the writers see of a validated cloud or mesh (a cloud has no triangles), without
/// copying it. `normals` is null when there are none.
struct GeometryView {
  const Eigen::Matrix3Xd& vertices;
  const Eigen::Matrix3Xd* normals;
  const Attributes& attributes;
  const std::vector<Triangle>& triangles;
  std::size_t size() const { return static_cast<std::size_t>(vertices.cols()); }
};

void write_ply(const GeometryView& g, bool binary, OutputBuffer& out, const ProgressCallback& progress);
void write_obj(const GeometryView& g, OutputBuffer& out, const ProgressCallback& progress);
void write_off(const GeometryView& g, OutputBuffer& out, const ProgressCallback& progress);
void write_xyz(const GeometryView& g, OutputBuffer& out, const ProgressCallback& progress);

}  // namespace tessera::io_detail
