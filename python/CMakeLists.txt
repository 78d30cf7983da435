# The Python extension sidestep._core, built by scikit-build-core (`pip install .` from the
# repository root; the top-level CMakeLists.txt adds this folder when SKBUILD is set). It
# links the same `sidestep` library target as the CLI, compiled with the same Release flags.
find_package(Python 3.10 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 2.12 CONFIG REQUIRED)

pybind11_add_module(sidestep_python_core MODULE src/core.cpp)
set_target_properties(sidestep_python_core PROPERTIES OUTPUT_NAME _core)
target_link_libraries(sidestep_python_core PRIVATE sidestep sidestep_warnings)

# Only the `python` component goes into the wheel (pyproject.toml: install.components); the
# library's own install rules (headers, CMake package) stay out of site-packages.
install(TARGETS sidestep_python_core LIBRARY DESTINATION sidestep COMPONENT python)
install(DIRECTORY ${PROJECT_SOURCE_DIR}/scenarios/ DESTINATION sidestep/scenarios COMPONENT python
        FILES_MATCHING PATTERN "*.yaml")
