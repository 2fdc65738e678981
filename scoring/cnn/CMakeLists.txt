# The CNN backbone: weights (safetensors), network as data, reference forward (CPU).
add_library(splatpose_cnn STATIC safetensors.cpp network.cpp keras.cpp efficientnet.cpp reference_cnn.cpp
            resize.cpp)
target_link_libraries(splatpose_cnn PUBLIC splatpose_dataset splatpose_engine nlohmann_json::nlohmann_json
                      PRIVATE splatpose_shaders)
