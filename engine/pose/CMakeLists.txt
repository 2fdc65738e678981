# Photometric camera-pose refinement through the renderer's backward pass.
add_library(splatpose_pose STATIC object_twist.cpp refiner.cpp view_bank.cpp)
target_link_libraries(splatpose_pose PUBLIC splatpose_render splatpose_train)
