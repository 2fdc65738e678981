# The user-facing stages joined: train (SfM + 3DGS + threshold), detect, eval.
add_library(splatpose_pipeline STATIC model_dir.cpp detector.cpp pose_refinement.cpp results_json.cpp train_model.cpp
            evaluate.cpp)
target_link_libraries(splatpose_pipeline PUBLIC splatpose_sfm splatpose_pose splatpose_train splatpose_scoring splatpose_render
                      splatpose_metrics splatpose_dataset splatpose_core nlohmann_json::nlohmann_json spdlog::spdlog
                      ${OpenCV_LIBS})
# model.json records the version that trained a model.
target_compile_definitions(splatpose_pipeline PRIVATE SPLATPOSE_VERSION="${PROJECT_VERSION}")
