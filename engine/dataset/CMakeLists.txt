add_library(splatpose_dataset STATIC image.cpp colour.cpp camera.cpp distortion.cpp transforms.cpp colmap_model.cpp madsim.cpp)
target_link_libraries(splatpose_dataset PUBLIC splatpose_core Eigen3::Eigen OpenImageIO::OpenImageIO
                      PRIVATE nlohmann_json::nlohmann_json)
