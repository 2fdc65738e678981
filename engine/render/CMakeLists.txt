add_library(splatpose_render STATIC backward.cpp device_model.cpp renderer.cpp)
target_link_libraries(splatpose_render PUBLIC splatpose_primitives splatpose_splat splatpose_dataset
                      PRIVATE splatpose_shaders)
