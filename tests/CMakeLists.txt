find_package(GTest REQUIRED)
include(GoogleTest)

# Every tests/<area>/*.cpp goes into one binary; tests mirror src/.
file(GLOB_RECURSE SIDESTEP_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*/*.cpp)
list(FILTER SIDESTEP_TEST_SOURCES EXCLUDE REGEX ".*/alloc/.*")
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
file(GLOB SIDESTEP_ALLOC_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/alloc/*.cpp)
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
