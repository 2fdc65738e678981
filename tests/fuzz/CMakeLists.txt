# libFuzzer targets (clang only): cmake -DCMAKE_CXX_COMPILER=clang++ -DSPLATPOSE_FUZZ=ON,
# run by ci/fuzz.sh. Every library is built with -fsanitize=fuzzer-no-link (coverage) and
# ASan + UBSan (CMAKE_BUILD_TYPE=Fuzz); each target adds libFuzzer's main and links only
# the module whose reader it feeds.
set(fuzz_transforms_libs splatpose_dataset)
set(fuzz_png_libs splatpose_dataset)
set(fuzz_ply_libs splatpose_splat)
set(fuzz_safetensors_libs splatpose_cnn)
set(fuzz_model_libs splatpose_pipeline splatpose_sfm)
set(fuzz_checkpoint_libs splatpose_train splatpose_splat)
set(fuzz_colmap_libs splatpose_dataset)
foreach(name transforms png ply safetensors model checkpoint colmap)
  add_executable(fuzz_${name} fuzz_${name}.cpp)
  target_link_libraries(fuzz_${name} PRIVATE ${fuzz_${name}_libs})
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
endforeach()
