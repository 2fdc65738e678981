cmake_minimum_required(VERSION 3.25)
project(splatpose VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
# The modules are static libraries linked into the CLI and into libsplatpose.so.
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
include(GNUInstallDirs)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "" FORCE)
endif()

option(SPLATPOSE_WERROR "Treat warnings as errors (CI turns this on)" OFF)
option(SPLATPOSE_BUILD_TESTS "Build the GoogleTest suite" ON)
option(SPLATPOSE_BUILD_BENCH "Build the Google Benchmark executables" ON)
option(SPLATPOSE_FUZZ "Build the libFuzzer targets in tests/fuzz (clang; ci/fuzz.sh)" OFF)

# ASan + UBSan build type: cmake -DCMAKE_BUILD_TYPE=Sanitize
set(CMAKE_CXX_FLAGS_SANITIZE "-O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=undefined"
    CACHE STRING "" FORCE)
set(CMAKE_EXE_LINKER_FLAGS_SANITIZE "-fsanitize=address,undefined" CACHE STRING "" FORCE)
set(CMAKE_SHARED_LINKER_FLAGS_SANITIZE "-fsanitize=address,undefined" CACHE STRING "" FORCE)
# libFuzzer build type (clang): coverage for the fuzzer plus ASan + UBSan.
set(CMAKE_CXX_FLAGS_FUZZ
    "-O1 -g -fno-omit-frame-pointer -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined"
    CACHE STRING "" FORCE)
set(CMAKE_EXE_LINKER_FLAGS_FUZZ "-fsanitize=address,undefined" CACHE STRING "" FORCE)

add_compile_options(-Wall -Wextra -Wpedantic -Wno-missing-field-initializers)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  add_compile_options(-Wshadow=local)
endif()
if(SPLATPOSE_WERROR)
  add_compile_options(-Werror)
endif()
# GCC 12 reports -Wrestrict inside libstdc++'s std::string operator+ at -O2/-O3, a known
# false positive (GCC bug 105329); it would turn every such concatenation into an error.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_GREATER_EQUAL 12)
  add_compile_options(-Wno-restrict)
endif()

find_package(Vulkan REQUIRED)
find_package(Threads REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
find_package(spdlog REQUIRED)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(OpenImageIO REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc features2d calib3d)
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib)  # serve --listen

# Tools and helpers shared by the subdirectories.
include(shaders/EmbedShaders.cmake)

add_subdirectory(shaders)
add_subdirectory(engine)
add_subdirectory(assets)
add_subdirectory(sfm)
add_subdirectory(scoring)
add_subdirectory(cli)

if(SPLATPOSE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(SPLATPOSE_FUZZ)
  add_subdirectory(tests/fuzz)
endif()

# Packaging: `cmake --install BUILD --prefix P` puts bin/splatpose (shaders are embedded)
# and, when fetched, share/splatpose/mobilenet_v2.safetensors under P; `cpack` in a
# build folder makes a .deb of the same.
set(CPACK_PACKAGE_NAME splatpose)
set(CPACK_PACKAGE_VENDOR splatpose)
set(CPACK_PACKAGE_CONTACT "splatpose maintainers <splatpose@localhost>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "Pose-agnostic 3D anomaly detection with Gaussian splatting on any Vulkan device")
set(CPACK_GENERATOR DEB)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_DEPENDS "colmap, mesa-vulkan-drivers | vulkan-icd")
set(CPACK_DEBIAN_PACKAGE_SECTION science)
include(CPack)
