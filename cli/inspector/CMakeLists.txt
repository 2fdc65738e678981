# splatpose::inspector — the library a line-side program links: libsplatpose.so with one
# public header (include/splatpose/inspector.hpp), the pipeline linked in privately.
# The objects once, for the shared library and for the CLI's serve verb.
add_library(splatpose_inspector_objects OBJECT inspector.cpp)
target_include_directories(splatpose_inspector_objects PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(splatpose_inspector_objects PRIVATE splatpose_pipeline)
target_compile_definitions(splatpose_inspector_objects PRIVATE SPLATPOSE_INSPECTOR_BUILD
                           SPLATPOSE_VERSION="${PROJECT_VERSION}")
set_target_properties(splatpose_inspector_objects PROPERTIES CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)

add_library(splatpose_inspector SHARED $<TARGET_OBJECTS:splatpose_inspector_objects>)
add_library(splatpose::inspector ALIAS splatpose_inspector)
target_include_directories(splatpose_inspector PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                                                      $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(splatpose_inspector PRIVATE splatpose_pipeline)
set_target_properties(splatpose_inspector PROPERTIES OUTPUT_NAME splatpose EXPORT_NAME inspector
                      VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}.${PROJECT_VERSION_MINOR})
# Only the Inspector is exported: the static modules' symbols stay inside the library.
target_link_options(splatpose_inspector PRIVATE -Wl,--exclude-libs,ALL)

install(TARGETS splatpose_inspector EXPORT splatposeTargets
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(EXPORT splatposeTargets NAMESPACE splatpose:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/splatpose)
include(CMakePackageConfigHelpers)
configure_package_config_file(splatposeConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/splatposeConfig.cmake
                              INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/splatpose)
# 0.x: a minor version may change the interface (and the soname is major.minor).
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/splatposeConfigVersion.cmake
                                 COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/splatposeConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/splatposeConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/splatpose)
file(RELATIVE_PATH PC_TO_PREFIX ${CMAKE_INSTALL_FULL_LIBDIR}/pkgconfig ${CMAKE_INSTALL_PREFIX})
configure_file(splatpose.pc.in ${CMAKE_CURRENT_BINARY_DIR}/splatpose.pc @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/splatpose.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)
