add_subdirectory(pipeline)
add_subdirectory(inspector)

# One file per verb, verb_<name>.cpp; verbs.cpp lists them for the command line.
file(GLOB verb_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/verb_*.cpp)
add_executable(splatpose main.cpp verbs.cpp ${verb_sources} $<TARGET_OBJECTS:splatpose_inspector_objects>)
target_link_libraries(splatpose PRIVATE splatpose_pipeline splatpose_synth CLI11::CLI11 spdlog::spdlog PkgConfig::HTTPLIB)
target_include_directories(splatpose PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/inspector/include)
target_compile_definitions(splatpose PRIVATE SPLATPOSE_VERSION="${PROJECT_VERSION}")
set_target_properties(splatpose PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
install(TARGETS splatpose RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
