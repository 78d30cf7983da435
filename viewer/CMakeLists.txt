# The report viewer (viewer/src): `npm ci` from package-lock.json into the build tree, then
# esbuild bundles report.js and report.css into <build>/viewer/, where <build>/sidestep finds
# them (apps/sidestep_main.cpp). Without node and npm the build goes on and `sidestep run`
# writes runs without report.html (it says so once).
find_program(SIDESTEP_NODE NAMES node nodejs)
find_program(SIDESTEP_NPM NAMES npm)
if(NOT SIDESTEP_NODE OR NOT SIDESTEP_NPM)
  message(WARNING "sidestep: node/npm not found: the report viewer is not built and runs get no report.html (scripts/bootstrap installs them)")
  return()
endif()

set(viewer_npm_dir ${CMAKE_CURRENT_BINARY_DIR}/npm)
set(viewer_npm_stamp ${viewer_npm_dir}/npm-ci.stamp)
file(MAKE_DIRECTORY ${viewer_npm_dir})
# --ignore-scripts: nothing here needs an install script (esbuild's binary comes as an
# optional dependency package), and none runs at build time.
add_custom_command(
  OUTPUT ${viewer_npm_stamp}
  COMMAND ${CMAKE_COMMAND} -E copy ${CMAKE_CURRENT_SOURCE_DIR}/package.json ${CMAKE_CURRENT_SOURCE_DIR}/package-lock.json ${viewer_npm_dir}
  COMMAND ${SIDESTEP_NPM} ci --ignore-scripts --no-audit --no-fund --loglevel=error
  COMMAND ${CMAKE_COMMAND} -E touch ${viewer_npm_stamp}
  WORKING_DIRECTORY ${viewer_npm_dir}
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/package.json ${CMAKE_CURRENT_SOURCE_DIR}/package-lock.json
  COMMENT "viewer: npm ci (esbuild, three, uplot, playwright-core)"
  VERBATIM)

file(GLOB viewer_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*)
add_custom_command(
  OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/report.js ${CMAKE_CURRENT_BINARY_DIR}/report.css
  COMMAND ${SIDESTEP_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/build.mjs
          --node-modules ${viewer_npm_dir}/node_modules --outdir ${CMAKE_CURRENT_BINARY_DIR}
  WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/build.mjs ${viewer_sources} ${viewer_npm_stamp}
  COMMENT "viewer: esbuild bundle"
  VERBATIM)
add_custom_target(sidestep_viewer ALL
  DEPENDS ${CMAKE_CURRENT_BINARY_DIR}/report.js ${CMAKE_CURRENT_BINARY_DIR}/report.css)

set(SIDESTEP_VIEWER_NODE_MODULES ${viewer_npm_dir}/node_modules PARENT_SCOPE)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/report.js ${CMAKE_CURRENT_BINARY_DIR}/report.css
        DESTINATION ${CMAKE_INSTALL_DATADIR}/sidestep/viewer OPTIONAL)
