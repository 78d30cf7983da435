find_package(GTest REQUIRED)
include(GoogleTest)

# Every tests/<area>/*.cpp goes into one binary; tests mirror src/.
file(GLOB_RECURSE SIDESTEP_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*/*.cpp)
list(FILTER SIDESTEP_TEST_SOURCES EXCLUDE REGEX ".*/alloc/.*")
list(FILTER SIDESTEP_TEST_SOURCES EXCLUDE REGEX ".*/fuzz/.*")  # its own binary, below
add_executable(sidestep_tests ${SIDESTEP_TEST_SOURCES})
target_link_libraries(sidestep_tests PRIVATE sidestep GTest::gtest GTest::gtest_main yaml-cpp nlohmann_json::nlohmann_json sidestep_warnings)
target_compile_definitions(sidestep_tests PRIVATE
  SIDESTEP_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  SIDESTEP_BINARY_DIR="${PROJECT_BINARY_DIR}")
gtest_discover_tests(sidestep_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
if(SIDESTEP_BUILD_APPS)
  add_dependencies(sidestep_tests sidestep_cli)
endif()

add_test(NAME Install.ConsumerFindsPackageAndFliesLinearCase
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/install_consumer.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(Install.ConsumerFindsPackageAndFliesLinearCase PROPERTIES
  TIMEOUT 600 PASS_REGULAR_EXPRESSION "reached=1")

# Allocation tests: each tests/alloc/*.cpp is its own binary, because it replaces the global
# operator new/delete with counting versions (tests/alloc/counting_allocator.hpp).
# SIDESTEP_BUILD_ALLOC_TESTS=OFF leaves them out (scripts/test-sanitizers: under ASan every
# allocation goes through the sanitizer's allocator, which the counting one would replace).
option(SIDESTEP_BUILD_ALLOC_TESTS "Build the allocation-counting tests (tests/alloc/)" ON)
file(GLOB SIDESTEP_ALLOC_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/alloc/*.cpp)
if(NOT SIDESTEP_BUILD_ALLOC_TESTS)
  set(SIDESTEP_ALLOC_TESTS "")
endif()
foreach(source ${SIDESTEP_ALLOC_TESTS})
  get_filename_component(name ${source} NAME_WE)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE sidestep GTest::gtest GTest::gtest_main sidestep_warnings)
  target_compile_definitions(${name} PRIVATE SIDESTEP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
endforeach()

# Browser tests of the report (tests/viewer/): `sidestep run` writes the seed scenarios'
# reports, which Debian's headless chromium opens through playwright-core (from the viewer's
# package-lock.json). Serial: it times how fast a report opens. Screenshots: build/viewer-tests/.
if(SIDESTEP_BUILD_APPS AND TARGET sidestep_viewer)
  add_test(NAME Viewer.ReportsOpenInChromium
    COMMAND ${SIDESTEP_NODE} --test ${CMAKE_CURRENT_SOURCE_DIR}/viewer/report.test.mjs)
  set_tests_properties(Viewer.ReportsOpenInChromium PROPERTIES
    ENVIRONMENT "SIDESTEP_BINARY=$<TARGET_FILE:sidestep_cli>;SIDESTEP_NODE_MODULES=${SIDESTEP_VIEWER_NODE_MODULES};SIDESTEP_ARTIFACT_DIR=${PROJECT_BINARY_DIR}/viewer-tests"
    TIMEOUT 300 RUN_SERIAL TRUE)
endif()

# The fuzz target's entry (tests/fuzz/fuzz_scenario_loader.cpp; scripts/fuzz runs it under
# libFuzzer with clang) replayed with g++ over its seed corpus: the shipped scenarios, the
# hand-made broken files and every input a fuzz run found to crash (tests/fuzz/corpus/).
add_executable(sidestep_fuzz_replay fuzz/fuzz_scenario_loader.cpp fuzz/replay_corpus.cpp)
target_link_libraries(sidestep_fuzz_replay PRIVATE sidestep nlohmann_json::nlohmann_json sidestep_warnings)
add_test(NAME Fuzz.ReplayCorpusThroughLoaderAndValidator
  COMMAND sidestep_fuzz_replay ${PROJECT_SOURCE_DIR}/scenarios ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus)
set_tests_properties(Fuzz.ReplayCorpusThroughLoaderAndValidator PROPERTIES TIMEOUT 300)
