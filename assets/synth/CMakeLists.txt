# Synthetic MAD-Sim-style objects: CPU ray caster, LEGO-like assemblies, defects.
add_library(splatpose_synth STATIC geometry.cpp object.cpp render.cpp plan.cpp synth.cpp visibility.cpp)
target_link_libraries(splatpose_synth PUBLIC splatpose_dataset Eigen3::Eigen Threads::Threads
                      PRIVATE nlohmann_json::nlohmann_json)
# The SIFT test (tests/test_synth_sift.cpp) needs OpenCV features2d; the library does not.
target_link_libraries(splatpose_synth INTERFACE ${OpenCV_LIBS})
