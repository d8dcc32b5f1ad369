// --threads above the core count: allowed, silent (no oneTBB warning), same output.

#include <gtest/gtest.h>

#include <string>

#include "support/support.hpp"

namespace tessera {
namespace {

TEST(ThreadsCli, MoreThreadsThanCoresIsSilentAndGivesTheSameMesh) {
  test::ScratchDir dir("tessera-threads-cli");
  const std::string in = (dir / "torus.ply").string();
  const std::string one = (dir / "one.ply").string(), many = (dir / "many.ply").string();
  auto r = test::run_cli("sample torus -n 4000 --seed 5 -o '" + in + "' --quiet");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run_cli("reconstruct '" + in + "' -o '" + one + "' --threads 1 --quiet");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run_cli("reconstruct '" + in + "' -o '" + many + "' --threads 64");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.err.find("TBB"), std::string::npos) << r.err;
  EXPECT_EQ(test::read_file(one), test::read_file(many));
}

}  // namespace
}  // namespace tessera
