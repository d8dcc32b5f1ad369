# libFuzzer targets, one per reader of untrusted bytes (clang only; -DTESSERA_FUZZ=ON).
#   build-fuzz/fuzz/fuzz_ply fuzz/corpus/ply -max_total_time=600 -rss_limit_mb=2048 -timeout=10
# The readers under test (tessera_io, tessera_core) get coverage instrumentation and
# ASan + UBSan too, so a finding points into the library, not only into the harness.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "TESSERA_FUZZ needs clang (configure with CXX=clang++)")
endif()

set(TESSERA_FUZZ_SANITIZERS -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
foreach(lib tessera_core tessera_io)
  target_compile_options(${lib} PRIVATE -fsanitize=fuzzer-no-link ${TESSERA_FUZZ_SANITIZERS})
endforeach()

foreach(fmt ply obj off xyz)
  add_executable(fuzz_${fmt} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_reader.cpp)
  string(TOUPPER ${fmt} _upper)
  target_compile_definitions(fuzz_${fmt} PRIVATE TESSERA_FUZZ_FORMAT_${_upper}=1)
  target_compile_options(fuzz_${fmt} PRIVATE -fsanitize=fuzzer ${TESSERA_FUZZ_SANITIZERS} ${TESSERA_WARNINGS})
  target_link_options(fuzz_${fmt} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_libraries(fuzz_${fmt} PRIVATE tessera_io tessera_core)
endforeach()
