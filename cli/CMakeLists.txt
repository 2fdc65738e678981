add_executable(splatpose main.cpp verb_devices.cpp verb_inspect.cpp verb_synth.cpp verb_render.cpp)
target_link_libraries(splatpose PRIVATE splatpose_libs CLI11::CLI11 spdlog::spdlog)
set_target_properties(splatpose PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
