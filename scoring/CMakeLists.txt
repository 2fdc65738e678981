add_subdirectory(cnn)
add_subdirectory(metrics)

add_library(splatpose_scoring STATIC anomaly_map.cpp device_ops.cpp scorer.cpp)
target_link_libraries(splatpose_scoring PUBLIC splatpose_cnn splatpose_dataset splatpose_engine
                      PRIVATE splatpose_shaders)
# Where the weights are looked for (scorer.hpp: weights_search_path): the installed data
# folder, and the source tree for binaries run from the build tree.
# From the installed libsplatpose.so to PREFIX/share (lib/ or a multiarch lib/<triplet>/).
file(RELATIVE_PATH lib_to_data ${CMAKE_INSTALL_FULL_LIBDIR} ${CMAKE_INSTALL_FULL_DATADIR})
target_compile_definitions(splatpose_scoring PRIVATE SPLATPOSE_SCORING_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                           SPLATPOSE_INSTALL_DATA_DIR="${CMAKE_INSTALL_FULL_DATADIR}"
                           SPLATPOSE_LIB_TO_DATA="${lib_to_data}")
# The fetched weights (ci/fetch-weights.sh) go with an install when they are there.
install(FILES ${PROJECT_SOURCE_DIR}/assets/weights/mobilenet_v2.safetensors
        DESTINATION ${CMAKE_INSTALL_DATADIR}/splatpose OPTIONAL)
