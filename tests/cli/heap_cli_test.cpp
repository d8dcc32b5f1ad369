// The CLI's huge-page restart (tessera/core/heap.hpp): same mesh as without it, arguments
// (a file name with a space) survive the re-execution, and GLIBC_TUNABLES turns it off.

#include <gtest/gtest.h>

#include <cstdlib>
#include <optional>
#include <string>

#include "support/support.hpp"

namespace tessera {
namespace {

// Sets or unsets GLIBC_TUNABLES for the children started inside a scope, restoring it after.
class TunablesScope {
 public:
  explicit TunablesScope(const char* value) {
    if (const char* old = std::getenv("GLIBC_TUNABLES")) old_ = old;
    if (value != nullptr) setenv("GLIBC_TUNABLES", value, 1);
    else unsetenv("GLIBC_TUNABLES");
  }
  ~TunablesScope() {
    if (old_) setenv("GLIBC_TUNABLES", old_->c_str(), 1);
    else unsetenv("GLIBC_TUNABLES");
  }

 private:
  std::optional<std::string> old_;
};

TEST(HeapCli, HugePageRestartKeepsArgumentsAndTheMesh) {
  test::ScratchDir dir("tessera-heap-cli");
  const std::string in = (dir / "knot cloud.ply").string();
  const std::string restarted = (dir / "with restart.ply").string(), plain = (dir / "without.ply").string();
  auto r = test::run_cli("sample knotted-torus -n 6000 --seed 3 -o '" + in + "' --quiet");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  {
    TunablesScope none(nullptr);  // the CLI may restart itself
    r = test::run_cli("--json reconstruct '" + in + "' -o '" + restarted + "' --quiet");
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.out.find("\"faces\""), std::string::npos) << r.out;  // one summary, printed once
    EXPECT_EQ(r.out.find("\"faces\""), r.out.rfind("\"faces\"")) << r.out;
  }
  {
    TunablesScope off("");  // set, so no restart
    r = test::run_cli("reconstruct '" + in + "' -o '" + plain + "' --quiet");
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  EXPECT_EQ(test::read_file(restarted), test::read_file(plain));
}

}  // namespace
}  // namespace tessera
