# Metrics (image/pixel AUROC, AUPRO) and the HTML report of eval. CPU only.
add_library(splatpose_metrics STATIC metrics.cpp report.cpp)
target_link_libraries(splatpose_metrics PUBLIC splatpose_core PRIVATE opencv_core opencv_imgproc)
