#pragma once
// The CLI's shared pieces: the command registry, global options, progress display and
// JSON output. Each command lives in apps/commands/<name>.cpp and registers itself with
// TESSERA_REGISTER_COMMAND, so adding a command touches one file.

#include <CLI/CLI.hpp>
#include <chrono>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "tessera/core/progress.hpp"

namespace tessera {
struct MeshStats;
}

namespace tessera::cli {

struct GlobalOptions {
  bool quiet = false;   ///< no progress, no human-readable summary
  bool json = false;    ///< machine-readable summary on stdout
  int threads = 0;      ///< 0 = all cores
  std::string report;   ///< write the JSON summary to this file too
};

/// A command's run step; returns the process exit code.
using Runner = std::function<int(const GlobalOptions&)>;

struct Command {
  std::string name;
  std::string description;
  /// Adds the command's options to `sub` and returns the step that runs it.
  std::function<Runner(CLI::App& sub)> setup;
};

bool register_command(Command command);
const std::vector<Command>& registered_commands();

#define TESSERA_CLI_CONCAT2(a, b) a##b
#define TESSERA_CLI_CONCAT(a, b) TESSERA_CLI_CONCAT2(a, b)
#define TESSERA_REGISTER_COMMAND(...) \
  static const bool TESSERA_CLI_CONCAT(tessera_registered_, __LINE__) = ::tessera::cli::register_command(__VA_ARGS__)

/// Turns library progress callbacks into a single-line bar (stderr is a terminal), plain
/// periodic lines (otherwise) or nothing (--quiet), and records per-stage wall times.
class Progress {
 public:
  explicit Progress(const GlobalOptions& options);
  ~Progress();
  ProgressCallback callback();
  /// Stage name → seconds, in the order stages started.
  nlohmann::json stage_times() const;
  /// Time a stage that has no library callback (e.g. a whole call).
  void stage(const std::string& name, double fraction);

 private:
  struct StageTime {
    std::string name;
    std::chrono::steady_clock::time_point start;
    double seconds = 0.0;
    bool done = false;
  };
  void draw(const std::string& name, double fraction);
  bool enabled_;
  bool tty_;
  std::vector<StageTime> stages_;
  std::chrono::steady_clock::time_point last_draw_{};
  int last_percent_ = -1;
  bool line_open_ = false;
};

/// Prints `summary` on stdout when --json, writes it to --report when set. Adds "version".
void emit_json(const GlobalOptions& options, nlohmann::json summary);

/// Every MeshStats number (and the per-component list) as JSON, for --json and the viewer.
nlohmann::json mesh_stats_json(const MeshStats& stats);

/// Peak resident memory of this process in bytes (0 when unknown).
std::size_t peak_memory_bytes();

}  // namespace tessera::cli
