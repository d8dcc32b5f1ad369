#include "cli.hpp"

#include <sys/resource.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>

#include "tessera/core/error.hpp"
#include "tessera/eval/mesh_stats.hpp"
#include "tessera/core/version.hpp"

namespace tessera::cli {

namespace {
std::vector<Command>& registry() {
  static std::vector<Command> commands;
  return commands;
}
}  // namespace

bool register_command(Command command) {
  registry().push_back(std::move(command));
  return true;
}

const std::vector<Command>& registered_commands() { return registry(); }

Progress::Progress(const GlobalOptions& options)
    : enabled_(!options.quiet && !options.json), tty_(::isatty(STDERR_FILENO) != 0) {}

Progress::~Progress() {
  if (line_open_) std::fputc('\n', stderr);
}

ProgressCallback Progress::callback() {
  return [this](std::string_view stage_name, double fraction) { stage(std::string(stage_name), fraction); };
}

void Progress::stage(const std::string& name, double fraction) {
  const auto now = std::chrono::steady_clock::now();
  StageTime* current = stages_.empty() ? nullptr : &stages_.back();
  // A repeated "done" of the stage that just ended is not a new stage.
  if (current != nullptr && current->name == name && current->done && fraction >= 1.0) return;
  if (current == nullptr || current->name != name || current->done) {
    if (current != nullptr && !current->done) {
      current->seconds = std::chrono::duration<double>(now - current->start).count();
      current->done = true;
    }
    stages_.push_back({name, now, 0.0, false});
    current = &stages_.back();
    last_percent_ = -1;
  }
  if (fraction >= 1.0 && !current->done) {
    current->seconds = std::chrono::duration<double>(now - current->start).count();
    current->done = true;
  }
  draw(name, fraction);
}

void Progress::draw(const std::string& name, double fraction) {
  if (!enabled_) return;
  const auto now = std::chrono::steady_clock::now();
  const int percent = static_cast<int>(std::clamp(fraction, 0.0, 1.0) * 100.0);
  const StageTime& st = stages_.back();
  const double elapsed = std::chrono::duration<double>(now - st.start).count();
  if (tty_) {
    // Redraw at most ~20 times a second, always at 0% and 100%.
    if (percent == last_percent_ && percent != 100) return;
    if (percent != 0 && percent != 100 && now - last_draw_ < std::chrono::milliseconds(50)) return;
    last_draw_ = now;
    last_percent_ = percent;
    constexpr int kWidth = 30;
    const int filled = percent * kWidth / 100;
    std::string bar(static_cast<std::size_t>(filled), '#');
    bar.append(static_cast<std::size_t>(kWidth - filled), '-');
    char eta[32] = "";
    if (percent > 0 && percent < 100 && elapsed > 0.5) {
      std::snprintf(eta, sizeof eta, " ETA %.1fs", elapsed * (100.0 - percent) / percent);
    }
    std::fprintf(stderr, "\r\033[K%-14s [%s] %3d%%%s", name.c_str(), bar.c_str(), percent, eta);
    line_open_ = true;
    if (percent == 100) {
      std::fprintf(stderr, " %.2fs\n", elapsed);
      line_open_ = false;
    }
    std::fflush(stderr);
  } else {
    // Plain lines (a log, a pipe): a stage says nothing until it has run for a second,
    // then one line every few seconds, and one line when it ends if it took ≥ 0.1 s.
    if (percent >= 100) {
      if (elapsed >= 0.1) std::fprintf(stderr, "tessera: %s done in %.2fs\n", name.c_str(), elapsed);
      return;
    }
    if (elapsed < 1.0 || now - last_draw_ < std::chrono::seconds(3)) return;
    last_draw_ = now;
    std::fprintf(stderr, "tessera: %s %d%%\n", name.c_str(), percent);
  }
}

nlohmann::json Progress::stage_times() const {
  nlohmann::json times = nlohmann::json::array();
  const auto now = std::chrono::steady_clock::now();
  for (const auto& st : stages_) {
    const double s = st.done ? st.seconds : std::chrono::duration<double>(now - st.start).count();
    times.push_back({{"stage", st.name}, {"seconds", s}});
  }
  return times;
}

nlohmann::json mesh_stats_json(const MeshStats& s) {
  nlohmann::json components = nlohmann::json::array();
  for (const ComponentStats& c : s.per_component) {
    components.push_back({{"vertices", c.vertices},
                          {"edges", c.edges},
                          {"faces", c.faces},
                          {"euler_characteristic", c.euler_characteristic},
                          {"boundary_loops", c.boundary_loops},
                          {"genus", c.genus},
                          {"orientable", c.orientable}});
  }
  return {{"vertices", s.vertices},
          {"isolated_vertices", s.isolated_vertices},
          {"faces", s.faces},
          {"degenerate_faces", s.degenerate_faces},
          {"duplicate_faces", s.duplicate_faces},
          {"edges", s.edges},
          {"boundary_edges", s.boundary_edges},
          {"nonmanifold_edges", s.nonmanifold_edges},
          {"nonmanifold_vertices", s.nonmanifold_vertices},
          {"boundary_loops", s.boundary_loops},
          {"components", s.components},
          {"euler_characteristic", s.euler_characteristic},
          {"genus", s.genus},
          {"manifold", s.manifold},
          {"consistently_oriented", s.consistently_oriented},
          {"orientable", s.orientable},
          {"min_angle_deg", s.min_angle_deg},
          {"min_angle_p01_deg", s.min_angle_p01_deg},
          {"share_min_angle_under_10deg", s.share_min_angle_under_10deg},
          {"per_component", components}};
}

std::size_t peak_memory_bytes() {
  rusage usage{};
  if (getrusage(RUSAGE_SELF, &usage) != 0) return 0;
  return static_cast<std::size_t>(usage.ru_maxrss) * 1024;  // Linux reports KiB
}

void emit_json(const GlobalOptions& options, nlohmann::json summary) {
  summary["version"] = tessera::version();
  summary["peak_memory_bytes"] = peak_memory_bytes();
  const std::string text = summary.dump(2);
  if (options.json) std::printf("%s\n", text.c_str());
  if (!options.report.empty()) {
    const std::string tmp = options.report + ".tmp";
    {
      std::ofstream out(tmp, std::ios::binary);
      out << text << '\n';
      if (!out) throw Error(ErrorCode::kIo, options.report + ": cannot write report");
    }
    if (std::rename(tmp.c_str(), options.report.c_str()) != 0) {
      std::remove(tmp.c_str());
      throw Error(ErrorCode::kIo, options.report + ": cannot write report");
    }
  }
}

}  // namespace tessera::cli
