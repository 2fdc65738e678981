# All GLSL of the project. Shaders are grouped by the module that dispatches them.
file(GLOB_RECURSE shader_sources CONFIGURE_DEPENDS RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}
     ${CMAKE_CURRENT_SOURCE_DIR}/*.comp)
splatpose_embed_shaders(TARGET splatpose_shaders SOURCES ${shader_sources}
                        INCLUDE_DIRS ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(splatpose_libs INTERFACE splatpose_shaders)
