add_subdirectory(cnn)
add_subdirectory(metrics)

add_library(splatpose_scoring STATIC anomaly_map.cpp device_ops.cpp scorer.cpp)
target_link_libraries(splatpose_scoring PUBLIC splatpose_cnn splatpose_dataset splatpose_engine
                      PRIVATE splatpose_shaders)
# Default weights folder for binaries run from the build tree (SPLATPOSE_WEIGHTS_DIR overrides).
target_compile_definitions(splatpose_scoring PRIVATE SPLATPOSE_SCORING_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(splatpose_libs INTERFACE splatpose_scoring)
