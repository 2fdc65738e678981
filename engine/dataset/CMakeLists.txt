add_library(splatpose_dataset STATIC image.cpp colour.cpp camera.cpp transforms.cpp madsim.cpp)
target_link_libraries(splatpose_dataset PUBLIC splatpose_core Eigen3::Eigen OpenImageIO::OpenImageIO
                      PRIVATE nlohmann_json::nlohmann_json)
