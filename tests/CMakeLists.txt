find_package(GTest REQUIRED)
include(GoogleTest)

# Shared test helpers (Vulkan context with the validation layer as a failure source, temp
# dirs, the CLI runner); orbit_views renders training targets, so it needs the renderer.
add_library(splatpose_testing STATIC testkit/testkit.cpp)
target_include_directories(splatpose_testing PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(splatpose_testing PUBLIC splatpose_engine splatpose_dataset GTest::gtest opencv_core
                      PRIVATE opencv_imgproc opencv_calib3d)
target_compile_definitions(splatpose_testing PRIVATE SPLATPOSE_BINARY_DIR="${PROJECT_BINARY_DIR}"
                          SPLATPOSE_CLI="$<TARGET_FILE:splatpose>")
add_library(splatpose_testing_views STATIC testkit/orbit_views.cpp)
target_link_libraries(splatpose_testing_views PUBLIC splatpose_testing splatpose_train PRIVATE splatpose_synth)

# Kernels only the engine's own tests and benchmarks dispatch; kept out of the product binary.
add_subdirectory(shaders)

# One executable per tests/test_<name>.cpp, linked with the module it tests (and what that
# module's public headers bring), so a test cannot lean on a module it does not name.
# Pairs of name and modules (comma-separated).
set(test_modules
    cli               splatpose_dataset
    core_sha256       splatpose_core
    dataset           splatpose_dataset,opencv_imgproc,opencv_calib3d
    engine            splatpose_engine,splatpose_shaders,splatpose_test_shaders
    engine_fallbacks  splatpose_testing_views,splatpose_shaders
    metrics           splatpose_metrics
    metrics_report    splatpose_metrics,splatpose_dataset
    pipeline          splatpose_pipeline,PkgConfig::HTTPLIB
    pose              splatpose_pose
    primitives        splatpose_primitives
    render            splatpose_render
    render_backward   splatpose_render
    scoring_device    splatpose_scoring
    scoring_features  splatpose_scoring
    scoring_networks  splatpose_scoring
    scoring_ops       splatpose_scoring
    scoring_safetensors splatpose_cnn
    sfm               splatpose_sfm,splatpose_synth
    splat_ply         splatpose_splat
    splat_reference   splatpose_splat
    synth             splatpose_synth
    synth_sift        splatpose_synth
    testkit           splatpose_testing_views
    train_adam        splatpose_train
    train_bound       splatpose_train
    train_density     splatpose_train
    train_init        splatpose_train
    train_loss        splatpose_train
    train_trainer     splatpose_testing_views)
file(GLOB test_sources CONFIGURE_DEPENDS RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
list(LENGTH test_modules entries)
math(EXPR last "${entries} - 1")
set(listed)
foreach(i RANGE 0 ${last} 2)
  math(EXPR j "${i} + 1")
  list(GET test_modules ${i} name)
  list(GET test_modules ${j} modules)
  string(REPLACE "," ";" modules "${modules}")
  list(APPEND listed test_${name}.cpp)
  add_executable(test_${name} test_${name}.cpp)
  target_link_libraries(test_${name} PRIVATE ${modules} splatpose_testing GTest::gtest_main)
  target_compile_definitions(test_${name} PRIVATE SPLATPOSE_BINARY_DIR="${PROJECT_BINARY_DIR}"
                                                  SPLATPOSE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                                  SPLATPOSE_CLI="$<TARGET_FILE:splatpose>")
  gtest_discover_tests(test_${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endforeach()
foreach(src IN LISTS test_sources)
  if(NOT src IN_LIST listed)
    message(FATAL_ERROR "tests/${src} is not in tests/CMakeLists.txt's test_modules: name the module it tests")
  endif()
endforeach()

add_test(NAME Install.PrefixHoldsARunnableBinaryAndTheWeights
         COMMAND ${CMAKE_COMMAND} -DBUILD=${PROJECT_BINARY_DIR} -DPREFIX=${PROJECT_BINARY_DIR}/test-scratch/install
                 -DSOURCE=${PROJECT_SOURCE_DIR} -DSANITIZE=$<CONFIG:Sanitize>
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/install_check.cmake)
set_tests_properties(Install.PrefixHoldsARunnableBinaryAndTheWeights PROPERTIES TIMEOUT 600)

if(SPLATPOSE_BUILD_BENCH)
  add_subdirectory(bench)
endif()
