# A program outside the source tree that links the installed library (find_package), as a
# user's line-side program would; built and run by tests/install_check.cmake.
cmake_minimum_required(VERSION 3.25)
project(splatpose_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(splatpose 0.1 CONFIG REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE splatpose::inspector)
