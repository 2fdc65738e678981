add_library(splatpose_engine STATIC probe.cpp device_info.cpp context.cpp pipeline_cache.cpp buffer.cpp kernel.cpp commands.cpp)
target_link_libraries(splatpose_engine PUBLIC splatpose_core Vulkan::Vulkan nlohmann_json::nlohmann_json
                      PRIVATE spdlog::spdlog)
# vulkan.hpp's dispatch loader is the raii one; keep exceptions on (the engine turns them into Error).
target_compile_definitions(splatpose_engine PUBLIC VULKAN_HPP_NO_SPACESHIP_OPERATOR)
