# Gaussian splatting, host side: model, standard .ply, float64 reference rasteriser.
add_library(splatpose_splat STATIC model.cpp ply.cpp reference_rasterizer.cpp)
target_link_libraries(splatpose_splat PUBLIC splatpose_dataset Eigen3::Eigen Threads::Threads)
