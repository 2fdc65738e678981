file(GLOB test_shader_sources CONFIGURE_DEPENDS RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}
     ${CMAKE_CURRENT_SOURCE_DIR}/*.comp)
splatpose_embed_shaders(TARGET splatpose_test_shaders SOURCES ${test_shader_sources}
                        INCLUDE_DIRS ${PROJECT_SOURCE_DIR}/shaders/include
                        HEADER tests/shaders/spirv.hpp PREFIX testing_)
