# One GoogleTest executable per stage folder (tests/<stage>/*.cpp), plus the CLI tests.
# tests/support/ holds shared helpers (analytic surfaces, temp dirs, data-dir lookup).
find_package(GTest REQUIRED)
include(GoogleTest)

file(GLOB _support CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/support/*.cpp)
add_library(tessera_test_support STATIC ${_support} ${CMAKE_CURRENT_SOURCE_DIR}/support/support.hpp)
set_target_properties(tessera_test_support PROPERTIES LINKER_LANGUAGE CXX)
target_include_directories(tessera_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(tessera_test_support PUBLIC tessera::tessera GTest::gtest)
target_compile_definitions(tessera_test_support PUBLIC
  TESSERA_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  TESSERA_CLI_PATH="$<$<TARGET_EXISTS:tessera_cli>:$<TARGET_FILE:tessera_cli>>")

file(GLOB _dirs LIST_DIRECTORIES true CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(dir IN LISTS _dirs)
  get_filename_component(name ${dir} NAME)
  if(NOT IS_DIRECTORY ${dir} OR name STREQUAL "support")
    continue()
  endif()
  file(GLOB _srcs CONFIGURE_DEPENDS ${dir}/*.cpp)
  if(NOT _srcs)
    continue()
  endif()
  add_executable(test_${name} ${_srcs})
  # -Wno-restrict: GCC 12 reports a false -Wrestrict inside libstdc++ for `"literal" + std::string`
  # (GCC bug 105651), which tests use for messages.
  target_compile_options(test_${name} PRIVATE ${TESSERA_WARNINGS} $<$<CXX_COMPILER_ID:GNU>:-Wno-restrict>)
  target_link_libraries(test_${name} PRIVATE tessera_test_support GTest::gtest_main TBB::tbb)
  if(name STREQUAL "cli" AND TARGET tessera_cli)
    add_dependencies(test_${name} tessera_cli)
  endif()
  # A stage may add test-only dependencies (e.g. LIBSVM as an oracle) in tests/<stage>/extra.cmake.
  if(EXISTS ${dir}/extra.cmake)
    include(${dir}/extra.cmake)
  endif()
  gtest_discover_tests(test_${name} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS ${name}
                       ENVIRONMENT "TESSERA_SOURCE_DIR=${PROJECT_SOURCE_DIR}")
endforeach()
