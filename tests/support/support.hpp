#pragma once
// Shared test helpers: real-data lookup, scratch folders, running the CLI.

#include <filesystem>
#include <optional>
#include <string>

namespace tessera::test {

/// The folder with real scans: $TESSERA_DATA_DIR, else <source>/../shared/data; nullopt
/// when neither exists (tests then GTEST_SKIP with a message naming both).
std::optional<std::filesystem::path> data_dir();

/// Path of a file in data_dir(), or nullopt when the folder or the file is missing.
std::optional<std::filesystem::path> data_file(const std::string& name);

/// A fresh empty folder under the system temp dir, removed when the object dies.
class ScratchDir {
 public:
  explicit ScratchDir(const std::string& tag = "tessera-test");
  ~ScratchDir();
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& name) const { return path_ / name; }

 private:
  std::filesystem::path path_;
};

struct CommandResult {
  int exit_code = -1;
  std::string out;  ///< stdout
  std::string err;  ///< stderr
};

/// Runs the built `tessera` CLI with `args` (a shell-quoted argument string).
CommandResult run_cli(const std::string& args);

/// Writes `contents` to `path` byte for byte.
void write_file(const std::filesystem::path& path, const std::string& contents);

/// Reads a whole file.
std::string read_file(const std::filesystem::path& path);

}  // namespace tessera::test

/// Skips the current test with a clear message when a real-data file is missing.
#define TESSERA_REQUIRE_DATA(var, name)                                                        \
  auto var##_opt = ::tessera::test::data_file(name);                                           \
  if (!var##_opt) {                                                                            \
    GTEST_SKIP() << "real data '" << (name)                                                    \
                 << "' not found: set TESSERA_DATA_DIR or provide ../shared/data";            \
  }                                                                                            \
  const std::filesystem::path var = *var##_opt
