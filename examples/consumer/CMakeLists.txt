# A flight stack's view of sidestep: find the installed package, link one target.
cmake_minimum_required(VERSION 3.25)
project(sidestep_consumer LANGUAGES CXX)
find_package(sidestep REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE sidestep::sidestep)
