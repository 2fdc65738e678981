# What makes the built-in default: the synthetic object generator. The weights converter
# (convert/) runs under Node.js from ci/fetch-weights.sh; fetched weights land in weights/.
add_subdirectory(synth)
