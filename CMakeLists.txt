cmake_minimum_required(VERSION 3.25)
project(sidestep VERSION 0.1.0 LANGUAGES CXX)

# Release unless the user asks otherwise: a controller is judged by its speed.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(SIDESTEP_WERROR "Treat warnings as errors (on in CI)" OFF)
option(SIDESTEP_BUILD_TESTS "Build the tests" ON)
option(SIDESTEP_BUILD_BENCH "Build the benchmarks" ON)
option(SIDESTEP_BUILD_APPS "Build the command-line tool" ON)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)

add_library(sidestep_warnings INTERFACE)
target_compile_options(sidestep_warnings INTERFACE -Wall -Wextra -Wpedantic $<$<BOOL:${SIDESTEP_WERROR}>:-Werror>)
# GCC >= 12 reports -Warray-bounds false positives inside Eigen's SSE loads of fixed-size
# 3-vectors (Eigen issue 2506, GCC PR 106247); the warning stays on for other compilers.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_GREATER_EQUAL 12)
  target_compile_options(sidestep_warnings INTERFACE -Wno-array-bounds)
endif()

# One library; the folders under src/ mirror include/sidestep/.
file(GLOB_RECURSE SIDESTEP_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/*.cpp)
add_library(sidestep ${SIDESTEP_SOURCES})
add_library(sidestep::sidestep ALIAS sidestep)
target_include_directories(sidestep PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(sidestep
  PUBLIC Eigen3::Eigen
  PRIVATE yaml-cpp nlohmann_json::nlohmann_json $<BUILD_INTERFACE:sidestep_warnings>)
target_compile_features(sidestep PUBLIC cxx_std_20)

# Compiled for the build machine's CPU: the Riccati products are 8 x 8 and vectorise 4-wide
# with AVX2 and FMA (SSE2, the x86-64 baseline, is 2-wide): 1.2x to 1.4x on the NMPC
# replays (bench/bench_nmpc). The binaries then run only on CPUs with the build machine's
# instruction set; -DSIDESTEP_NATIVE=OFF makes portable ones (e.g. a wheel to distribute).
# PUBLIC, because Eigen's fixed-size types change their alignment with AVX: everything that
# links sidestep, the installed package's users included, must be compiled alike.
# AVX-512 is left out: no faster on the replays than AVX2 (Zen 4 runs it 256 bits wide),
# and GCC 12 reports -Wmaybe-uninitialized false positives inside Eigen's AVX-512 kernels.
option(SIDESTEP_NATIVE "Compile for the build machine's CPU (-march=native)" ON)
if(SIDESTEP_NATIVE)
  include(CheckCXXCompilerFlag)
  check_cxx_compiler_flag(-march=native SIDESTEP_HAVE_MARCH_NATIVE)
  check_cxx_compiler_flag(-mno-avx512f SIDESTEP_HAVE_MNO_AVX512F)
  if(SIDESTEP_HAVE_MARCH_NATIVE)
    # -ffp-contract=off: no a * b + c fused by the compiler where it chooses (that choice
    # depends on inlining, so the CLI and the Python module, compiled apart, differed in the
    # 10th digit); Eigen's vectorised products still use FMA instructions explicitly.
    target_compile_options(sidestep PUBLIC -march=native -ffp-contract=off
      $<$<BOOL:${SIDESTEP_HAVE_MNO_AVX512F}>:-mno-avx512f>)
  else()
    message(STATUS "sidestep: the compiler has no -march=native; building for its default CPU")
  endif()
endif()
set_target_properties(sidestep PROPERTIES EXPORT_NAME sidestep)

if(SIDESTEP_BUILD_APPS)
  find_package(CLI11 REQUIRED)
  add_executable(sidestep_cli apps/sidestep_main.cpp)
  target_link_libraries(sidestep_cli PRIVATE sidestep CLI11::CLI11 nlohmann_json::nlohmann_json sidestep_warnings)
  # The binary is build/sidestep (SPEC 4).
  set_target_properties(sidestep_cli PROPERTIES OUTPUT_NAME sidestep RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
  target_compile_definitions(sidestep_cli PRIVATE SIDESTEP_SCENARIO_DIR="${PROJECT_SOURCE_DIR}/scenarios")
endif()

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
install(TARGETS sidestep EXPORT sidestepTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR}
  INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY include/sidestep DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY scenarios/ DESTINATION ${CMAKE_INSTALL_DATADIR}/sidestep/scenarios FILES_MATCHING PATTERN "*.yaml")
if(SIDESTEP_BUILD_APPS)
  install(TARGETS sidestep_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()
install(EXPORT sidestepTargets NAMESPACE sidestep:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/sidestep)
configure_package_config_file(cmake/sidestepConfig.cmake.in
  ${PROJECT_BINARY_DIR}/sidestepConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/sidestep)
write_basic_package_version_file(${PROJECT_BINARY_DIR}/sidestepConfigVersion.cmake COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/sidestepConfig.cmake ${PROJECT_BINARY_DIR}/sidestepConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/sidestep)

# The report viewer (viewer/CMakeLists.txt): bundled into build/viewer/, where build/sidestep
# finds it, and installed under share/sidestep/viewer.
option(SIDESTEP_BUILD_VIEWER "Bundle the report viewer (needs node and npm)" ON)
if(SIDESTEP_BUILD_VIEWER)
  add_subdirectory(viewer)
endif()
if(SIDESTEP_BUILD_APPS)
  target_compile_definitions(sidestep_cli PRIVATE SIDESTEP_VIEWER_DIR="${PROJECT_BINARY_DIR}/viewer")
  if(TARGET sidestep_viewer)
    add_dependencies(sidestep_cli sidestep_viewer)
  endif()
endif()

if(SIDESTEP_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(SIDESTEP_BUILD_BENCH)
  add_subdirectory(bench)
endif()
# The Python extension sidestep._core: `pip install .` (scikit-build-core sets SKBUILD).
if(SKBUILD)
  add_subdirectory(python)
endif()

# The libFuzzer target on the scenario loader and validator (tests/fuzz/): clang only, built
# and run by scripts/fuzz (which instruments the library with -fsanitize=fuzzer-no-link too).
option(SIDESTEP_BUILD_FUZZERS "Build the libFuzzer targets (clang; see scripts/fuzz)" OFF)
if(SIDESTEP_BUILD_FUZZERS)
  add_executable(fuzz_scenario_loader tests/fuzz/fuzz_scenario_loader.cpp)
  target_link_libraries(fuzz_scenario_loader PRIVATE sidestep nlohmann_json::nlohmann_json sidestep_warnings)
  target_compile_options(fuzz_scenario_loader PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_scenario_loader PRIVATE -fsanitize=fuzzer)
endif()
