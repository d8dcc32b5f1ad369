cmake_minimum_required(VERSION 3.25)
project(tessera VERSION 0.1.0 LANGUAGES CXX
        DESCRIPTION "Surface reconstruction from point clouds: LDT and kernel miniball")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

string(COMPARE EQUAL "${CMAKE_SOURCE_DIR}" "${PROJECT_SOURCE_DIR}" TESSERA_TOP_LEVEL)
option(TESSERA_BUILD_TESTS "Build the test suite" ${TESSERA_TOP_LEVEL})
option(TESSERA_BUILD_BENCH "Build the benchmarks" ${TESSERA_TOP_LEVEL})
option(TESSERA_BUILD_APPS "Build the tessera CLI" ON)
option(TESSERA_FUZZ "Build libFuzzer targets (clang)" OFF)
option(TESSERA_SANITIZE "Build with ASan + UBSan" OFF)

if(TESSERA_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nanoflann REQUIRED)
find_package(TBB REQUIRED)
find_package(PNG REQUIRED)

set(TESSERA_WARNINGS -Wall -Wextra -Wpedantic)

# ---- the library: one static library per pipeline stage, tessera::tessera = all of them ----
# Stage dependencies point one way (see STYLE.md).
set(TESSERA_STAGES core io neighbors filter normals ldt mc kernel eval synth render)
set(TESSERA_DEPS_core "")
set(TESSERA_DEPS_io core)
set(TESSERA_DEPS_neighbors core)
set(TESSERA_DEPS_filter core neighbors)
set(TESSERA_DEPS_normals core neighbors)
set(TESSERA_DEPS_ldt core neighbors normals)
set(TESSERA_DEPS_mc core)
set(TESSERA_DEPS_kernel core neighbors mc)
set(TESSERA_DEPS_eval core neighbors)
set(TESSERA_DEPS_synth core)
set(TESSERA_DEPS_render core eval)

set(TESSERA_STAGE_TARGETS "")
foreach(stage IN LISTS TESSERA_STAGES)
  file(GLOB _srcs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/${stage}/*.cpp)
  if(NOT _srcs)
    continue()
  endif()
  set(_t tessera_${stage})
  add_library(${_t} STATIC ${_srcs})
  add_library(tessera::${stage} ALIAS ${_t})
  set_target_properties(${_t} PROPERTIES POSITION_INDEPENDENT_CODE ON EXPORT_NAME ${stage})
  target_include_directories(${_t}
    PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>
    PRIVATE ${PROJECT_SOURCE_DIR}/src)
  target_compile_options(${_t} PRIVATE ${TESSERA_WARNINGS})
  target_link_libraries(${_t} PUBLIC Eigen3::Eigen PRIVATE TBB::tbb nanoflann::nanoflann)
  foreach(dep IN LISTS TESSERA_DEPS_${stage})
    if(TARGET tessera_${dep})
      target_link_libraries(${_t} PUBLIC tessera_${dep})
    endif()
  endforeach()
  list(APPEND TESSERA_STAGE_TARGETS ${_t})
endforeach()
target_compile_definitions(tessera_core PRIVATE TESSERA_VERSION_STRING="${PROJECT_VERSION}")
if(TARGET tessera_render)
  target_link_libraries(tessera_render PRIVATE PNG::PNG)
endif()

add_library(tessera INTERFACE)
add_library(tessera::tessera ALIAS tessera)
target_link_libraries(tessera INTERFACE ${TESSERA_STAGE_TARGETS})

# ---- CLI ----
if(TESSERA_BUILD_APPS)
  find_package(CLI11 REQUIRED)
  find_package(fmt REQUIRED)
  find_package(nlohmann_json REQUIRED)
  file(GLOB _app_srcs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/apps/*.cpp ${PROJECT_SOURCE_DIR}/apps/commands/*.cpp)
  add_executable(tessera_cli ${_app_srcs})
  set_target_properties(tessera_cli PROPERTIES OUTPUT_NAME tessera RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)
  target_include_directories(tessera_cli PRIVATE ${PROJECT_SOURCE_DIR}/apps)
  target_compile_options(tessera_cli PRIVATE ${TESSERA_WARNINGS})
  target_link_libraries(tessera_cli PRIVATE tessera::tessera CLI11::CLI11 fmt::fmt nlohmann_json::nlohmann_json)
endif()

# ---- tests, benchmarks, fuzzers ----
if(TESSERA_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(TESSERA_BUILD_BENCH)
  add_subdirectory(bench)
endif()
if(TESSERA_FUZZ)
  add_subdirectory(fuzz)
endif()

# ---- install / export for find_package(tessera) ----
if(TESSERA_TOP_LEVEL)
  include(GNUInstallDirs)
  include(CMakePackageConfigHelpers)
  install(TARGETS tessera ${TESSERA_STAGE_TARGETS} EXPORT tesseraTargets
          ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
  if(TESSERA_BUILD_APPS)
    install(TARGETS tessera_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  endif()
  install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  # `tessera view` looks for its page template and three.js in <prefix>/share/tessera/viewer.
  install(FILES viewer/template.html DESTINATION ${CMAKE_INSTALL_DATADIR}/tessera/viewer OPTIONAL)
  install(DIRECTORY viewer/node_modules/three/build
          DESTINATION ${CMAKE_INSTALL_DATADIR}/tessera/viewer/node_modules/three OPTIONAL)
  install(DIRECTORY viewer/node_modules/three/examples/jsm/controls
          DESTINATION ${CMAKE_INSTALL_DATADIR}/tessera/viewer/node_modules/three/examples/jsm OPTIONAL)
  install(EXPORT tesseraTargets NAMESPACE tessera:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/tessera)
  configure_package_config_file(cmake/tesseraConfig.cmake.in ${PROJECT_BINARY_DIR}/tesseraConfig.cmake
                                INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/tessera)
  write_basic_package_version_file(${PROJECT_BINARY_DIR}/tesseraConfigVersion.cmake COMPATIBILITY SameMinorVersion)
  install(FILES ${PROJECT_BINARY_DIR}/tesseraConfig.cmake ${PROJECT_BINARY_DIR}/tesseraConfigVersion.cmake
          DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/tessera)
endif()
