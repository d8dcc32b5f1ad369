// tessera — command-line front end. Parses, calls the library, prints. It owns stderr
// and the exit codes: 0 success, 1 bad input or failed run, 2 bad command line.

#include <tbb/global_control.h>

#include <algorithm>
#include <cstdio>
#include <exception>
#include <memory>
#include <new>
#include <optional>
#include <thread>

#include "cli.hpp"
#include "tessera/core/error.hpp"
#include "tessera/core/heap.hpp"
#include "tessera/core/version.hpp"

int main(int argc, char** argv) {
  tessera::restart_with_huge_page_heap(argv);  // returns where it does not apply (heap.hpp)
  using namespace tessera::cli;
  CLI::App app{"tessera — surface reconstruction from point clouds (LDT and kernel miniball)", "tessera"};
  app.set_version_flag("--version", std::string(tessera::version()));
  app.require_subcommand(1);
  app.fallthrough();
  app.footer(
      "Examples:\n"
      "  tessera sample torus -n 20000 -o torus.ply --truth torus_truth.ply\n"
      "  tessera reconstruct torus.ply -o torus_mesh.ply              # LDT (default)\n"
      "  tessera reconstruct torus.ply -o torus_k.ply --method kernel # kernel miniball\n"
      "  tessera stats torus_mesh.ply --points torus.ply --ref torus_truth.ply --json\n"
      "  tessera render torus_mesh.ply -o torus.png --views 4\n"
      "  tessera view torus_mesh.ply -o torus.html\n"
      "  tessera normals scan.ply -o scan_normals.ply --k 15\n"
      "  tessera convert scan.ply scan.obj\n"
      "Global options (--quiet, --json, --report, --threads) may follow the command.\n"
      "Exit codes: 0 success, 1 bad input or failed run, 2 bad command line.\n"
      "Run 'tessera COMMAND --help' for a command's options.");

  GlobalOptions global;
  app.add_flag("-q,--quiet", global.quiet, "No progress output");
  app.add_flag("--json", global.json, "Print a machine-readable summary on stdout");
  app.add_option("--report", global.report, "Also write the JSON summary to this file");
  app.add_option("--threads", global.threads, "Worker threads (0 = all cores)")->check(CLI::Range(0, 1024));

  std::vector<std::pair<CLI::App*, Runner>> runners;
  for (const Command& command : registered_commands()) {
    CLI::App* sub = app.add_subcommand(command.name, command.description);
    runners.emplace_back(sub, command.setup(*sub));
  }

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::fprintf(stderr, "tessera: error: %s (see 'tessera --help')\n", e.what());
    return 2;
  }

  // More threads than cores is allowed (results never depend on the count), but oneTBB would
  // cap its workers at cores − 1 and print a warning per arena; lift the cap to what was asked.
  const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
  std::optional<tbb::global_control> allow_threads;
  if (global.threads > static_cast<int>(cores)) {
    allow_threads.emplace(tbb::global_control::max_allowed_parallelism, static_cast<std::size_t>(global.threads));
  }

  try {
    for (auto& [sub, run] : runners) {
      if (sub->parsed()) return run(global);
    }
  } catch (const tessera::Error& e) {
    std::fflush(stdout);
    std::fprintf(stderr, "tessera: error: %s\n", e.what());
    return 1;
  } catch (const std::bad_alloc&) {
    std::fprintf(stderr, "tessera: error: out of memory\n");
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "tessera: error: %s\n", e.what());
    return 1;
  }
  return 2;
}
