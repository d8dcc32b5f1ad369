# bench_kernel: the SVDD solver side by side with LIBSVM's one-class SVM (-s 2) on the same
# problems, and the whole kernel pipeline on the Stanford bunny. LIBSVM is a benchmark-only
# dependency (Debian libsvm-dev); without it only tessera's numbers are printed.
add_executable(bench_kernel bench_kernel.cpp)
set_target_properties(bench_kernel PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)
target_include_directories(bench_kernel PRIVATE ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(bench_kernel PRIVATE tessera::tessera TBB::tbb)
target_compile_options(bench_kernel PRIVATE ${TESSERA_WARNINGS})
target_compile_definitions(bench_kernel PRIVATE TESSERA_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
find_library(TESSERA_SVM_LIB svm)
find_path(TESSERA_SVM_INCLUDE libsvm/svm.h)
if(TESSERA_SVM_LIB AND TESSERA_SVM_INCLUDE)
  target_link_libraries(bench_kernel PRIVATE ${TESSERA_SVM_LIB})
  target_include_directories(bench_kernel PRIVATE ${TESSERA_SVM_INCLUDE})
  target_compile_definitions(bench_kernel PRIVATE TESSERA_BENCH_LIBSVM=1)
endif()
# CGAL's Poisson reconstruction as a second peer (benchmark-only, header-only with Eigen).
find_package(CGAL QUIET)
if(CGAL_FOUND)
  target_link_libraries(bench_kernel PRIVATE CGAL::CGAL)
  target_compile_definitions(bench_kernel PRIVATE TESSERA_BENCH_CGAL=1 CGAL_EIGEN3_ENABLED=1)
endif()
message(STATUS "bench_kernel peers: LIBSVM ${TESSERA_SVM_LIB}, CGAL ${CGAL_FOUND}")
