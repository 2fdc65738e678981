# Benchmarks: numbers, never pass/fail. Run: build/tests/bench/bench_primitives
find_package(benchmark REQUIRED)
add_executable(bench_primitives bench_primitives.cpp)
target_link_libraries(bench_primitives PRIVATE splatpose_libs benchmark::benchmark)
add_executable(bench_render bench_render.cpp)
target_link_libraries(bench_render PRIVATE splatpose_libs)
add_executable(bench_sfm bench_sfm.cpp)
target_link_libraries(bench_sfm PRIVATE splatpose_libs)
