add_library(splatpose_train STATIC adam.cpp checkpoint.cpp density.cpp gaussians.cpp init.cpp loss.cpp object_bound.cpp
            trainer.cpp)
target_link_libraries(splatpose_train PUBLIC splatpose_render PRIVATE splatpose_shaders spdlog::spdlog nlohmann_json::nlohmann_json)
