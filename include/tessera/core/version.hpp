#pragma once

namespace tessera {
/// Library version, "MAJOR.MINOR.PATCH".
const char* version() noexcept;
}  // namespace tessera
