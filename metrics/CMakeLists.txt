# Metrics (image/pixel AUROC, AUPRO) and the HTML report of eval (issue 8). CPU only.
add_library(splatpose_metrics STATIC metrics.cpp report.cpp)
target_link_libraries(splatpose_metrics PUBLIC splatpose_core PRIVATE opencv_core opencv_imgproc)
target_link_libraries(splatpose_libs INTERFACE splatpose_metrics)

# Timing of the pixel metrics at eval scale (numbers, not pass/fail). It lives here rather than in
# tests/bench/ only to keep this module's change inside its folder.
if(SPLATPOSE_BUILD_BENCH)
  add_executable(bench_metrics bench_metrics.cpp)
  target_link_libraries(bench_metrics PRIVATE splatpose_metrics)
endif()
