// libFuzzer harness for one reader, chosen at compile time (fuzz/CMakeLists.txt builds
// this file once per format). A reader may reject bytes only with tessera::Error; any
// other exception, a crash, a sanitizer report, or a result that breaks the mesh
// invariants (an index out of range, a NaN coordinate, arrays of the wrong length) is a bug.

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>

#include "tessera/core/error.hpp"
#include "tessera/io/io.hpp"

namespace {

#if defined(TESSERA_FUZZ_FORMAT_PLY)
constexpr tessera::FileFormat kFormat = tessera::FileFormat::kPlyBinary;
const std::string kName = "fuzz.ply";
#elif defined(TESSERA_FUZZ_FORMAT_OBJ)
constexpr tessera::FileFormat kFormat = tessera::FileFormat::kObj;
const std::string kName = "fuzz.obj";
#elif defined(TESSERA_FUZZ_FORMAT_OFF)
constexpr tessera::FileFormat kFormat = tessera::FileFormat::kOff;
const std::string kName = "fuzz.off";
#elif defined(TESSERA_FUZZ_FORMAT_XYZ)
constexpr tessera::FileFormat kFormat = tessera::FileFormat::kXyz;
const std::string kName = "fuzz.xyz";
#else
#error "define TESSERA_FUZZ_FORMAT_<PLY|OBJ|OFF|XYZ>"
#endif

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  tessera::TriangleMesh mesh;
  try {
    mesh = tessera::read_geometry_from_memory(bytes, kFormat, kName);
  } catch (const tessera::Error& e) {
    // Rejections must name the file.
    if (std::string_view(e.what()).substr(0, kName.size()) != kName) std::abort();
    return 0;
  }
  try {
    tessera::validate(mesh, "fuzzed reader output");
  } catch (const tessera::Error&) {
    std::abort();
  }
  return 0;
}
