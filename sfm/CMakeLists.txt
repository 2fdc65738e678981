# SfM from known poses and query localisation: OpenCV SIFT in-process, COLMAP CLI
# for geometric verification, triangulation and the batch registration path.
find_package(SQLite3 REQUIRED)
add_library(splatpose_sfm STATIC features.cpp colmap.cpp index.cpp reference_model.cpp query.cpp localizer.cpp
            localize_colmap.cpp)
target_link_libraries(splatpose_sfm PUBLIC splatpose_dataset Eigen3::Eigen ${OpenCV_LIBS} opencv_flann
                      PRIVATE SQLite::SQLite3 nlohmann_json::nlohmann_json Threads::Threads)
