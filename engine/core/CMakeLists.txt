add_library(splatpose_core STATIC atomic_file.cpp folder_lock.cpp sha256.cpp)
target_include_directories(splatpose_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(splatpose_core PUBLIC Threads::Threads spdlog::spdlog)
