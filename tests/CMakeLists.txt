find_package(GTest REQUIRED)
include(GoogleTest)

# Shared test helpers (Vulkan context with the validation layer as a failure source, temp dirs).
add_library(splatpose_testing STATIC testkit/testkit.cpp)
target_include_directories(splatpose_testing PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(splatpose_testing PUBLIC splatpose_libs GTest::gtest)
target_compile_definitions(splatpose_testing PRIVATE SPLATPOSE_BINARY_DIR="${PROJECT_BINARY_DIR}"
                          SPLATPOSE_CLI="$<TARGET_FILE:splatpose>")

# Kernels only the engine's own tests and benchmarks dispatch; kept out of the product binary.
add_subdirectory(shaders)
target_link_libraries(splatpose_testing PUBLIC splatpose_test_shaders)

# One executable per tests/test_*.cpp, so modules add tests without editing this file.
file(GLOB test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
foreach(src IN LISTS test_sources)
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE splatpose_testing GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE SPLATPOSE_BINARY_DIR="${PROJECT_BINARY_DIR}"
                                             SPLATPOSE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                             SPLATPOSE_CLI="$<TARGET_FILE:splatpose>")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endforeach()
target_link_libraries(test_pipeline PRIVATE PkgConfig::HTTPLIB)  # an HTTP client for serve --listen

add_test(NAME Install.PrefixHoldsARunnableBinaryAndTheWeights
         COMMAND ${CMAKE_COMMAND} -DBUILD=${PROJECT_BINARY_DIR} -DPREFIX=${PROJECT_BINARY_DIR}/test-scratch/install
                 -DSOURCE=${PROJECT_SOURCE_DIR} -DSANITIZE=$<CONFIG:Sanitize>
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/install_check.cmake)
set_tests_properties(Install.PrefixHoldsARunnableBinaryAndTheWeights PROPERTIES TIMEOUT 600)

if(SPLATPOSE_BUILD_BENCH)
  add_subdirectory(bench)
endif()
