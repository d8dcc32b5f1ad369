#include "support/support.hpp"

#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <random>
#include <sstream>
#include <stdexcept>

namespace tessera::test {

namespace fs = std::filesystem;

std::optional<fs::path> data_dir() {
  if (const char* env = std::getenv("TESSERA_DATA_DIR"); env && *env) {
    if (fs::is_directory(env)) return fs::path(env);
  }
  const fs::path shared = fs::path(TESSERA_SOURCE_DIR) / ".." / "shared" / "data";
  if (fs::is_directory(shared)) return fs::canonical(shared);
  return std::nullopt;
}

std::optional<fs::path> data_file(const std::string& name) {
  auto dir = data_dir();
  if (!dir) return std::nullopt;
  fs::path p = *dir / name;
  if (!fs::exists(p)) return std::nullopt;
  return p;
}

ScratchDir::ScratchDir(const std::string& tag) {
  static std::atomic<int> counter{0};
  std::random_device rd;
  for (int attempt = 0; attempt < 100; ++attempt) {
    fs::path p = fs::temp_directory_path() /
                 (tag + "-" + std::to_string(::getpid()) + "-" + std::to_string(counter++) + "-" +
                  std::to_string(rd() % 100000));
    std::error_code ec;
    if (fs::create_directories(p, ec)) {
      path_ = p;
      return;
    }
  }
  throw std::runtime_error("ScratchDir: cannot create a temp folder");
}

ScratchDir::~ScratchDir() {
  std::error_code ec;
  fs::remove_all(path_, ec);
}

std::string read_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void write_file(const fs::path& path, const std::string& contents) {
  std::ofstream out(path, std::ios::binary);
  out.write(contents.data(), static_cast<std::streamsize>(contents.size()));
}

CommandResult run_cli(const std::string& args) {
  CommandResult result;
  ScratchDir scratch("tessera-cli");
  const fs::path out = scratch / "stdout";
  const fs::path err = scratch / "stderr";
  const std::string cmd = std::string("'") + TESSERA_CLI_PATH + "' " + args + " </dev/null >'" + out.string() +
                          "' 2>'" + err.string() + "'";
  const int status = std::system(cmd.c_str());
  result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  result.out = read_file(out);
  result.err = read_file(err);
  return result;
}

}  // namespace tessera::test
