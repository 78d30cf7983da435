# The sidestep side of the peer benchmark (bench/peers/run): a plain executable, not a
# Google Benchmark program (it records the cases and replays them, see peer_cases.cpp).
add_executable(peer_cases ${CMAKE_CURRENT_SOURCE_DIR}/peer_cases.cpp)
target_link_libraries(peer_cases PRIVATE sidestep nlohmann_json::nlohmann_json sidestep_warnings)
target_compile_definitions(peer_cases PRIVATE SIDESTEP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
