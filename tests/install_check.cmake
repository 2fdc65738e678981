# ctest: `cmake --install` into a fresh prefix gives a binary that runs from there, and the
# weights beside it when the build tree has them, and the library (below).
# -DBUILD=... -DPREFIX=... -DSOURCE=... [-DSANITIZE=ON]
file(REMOVE_RECURSE "${PREFIX}")
execute_process(COMMAND "${CMAKE_COMMAND}" --install "${BUILD}" --prefix "${PREFIX}" RESULT_VARIABLE rc
                OUTPUT_QUIET)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "cmake --install failed (${rc})")
endif()
if(NOT EXISTS "${PREFIX}/bin/splatpose")
  message(FATAL_ERROR "no bin/splatpose under ${PREFIX}")
endif()
execute_process(COMMAND "${PREFIX}/bin/splatpose" --version OUTPUT_VARIABLE version RESULT_VARIABLE rc)
if(NOT rc EQUAL 0 OR NOT version MATCHES "^splatpose [0-9]+\\.[0-9]+\\.[0-9]+")
  message(FATAL_ERROR "installed splatpose --version: '${version}' (exit ${rc})")
endif()
if(EXISTS "${SOURCE}/assets/weights/mobilenet_v2.safetensors")
  if(NOT EXISTS "${PREFIX}/share/splatpose/mobilenet_v2.safetensors")
    message(FATAL_ERROR "the fetched weights were not installed to share/splatpose")
  endif()
  # The installed binary finds them there, before the source tree.
  execute_process(COMMAND "${CMAKE_COMMAND}" -E env --unset=SPLATPOSE_WEIGHTS_DIR "XDG_DATA_HOME=${PREFIX}/no-data"
                          "${PREFIX}/bin/splatpose" --version OUTPUT_VARIABLE found)
  file(REAL_PATH "${PREFIX}" real_prefix)  # /proc/self/exe names the resolved path
  string(FIND "${found}" "CNN weights: ${real_prefix}/share/splatpose/mobilenet_v2.safetensors" at)
  if(at EQUAL -1)
    message(FATAL_ERROR "the installed binary does not use its installed weights: '${found}'")
  endif()
endif()

# The library: a program outside the tree finds it with find_package and with pkg-config,
# opens a model with splatpose::Inspector and scores an image as the installed CLI does.
# (Not under the sanitizer build: a program built without ASan cannot load an ASan library.)
if(SANITIZE OR NOT EXISTS "${SOURCE}/assets/weights/mobilenet_v2.safetensors")
  return()
endif()
foreach(f lib/cmake/splatpose/splatposeConfig.cmake lib/pkgconfig/splatpose.pc include/splatpose/inspector.hpp)
  if(NOT EXISTS "${PREFIX}/${f}")
    message(FATAL_ERROR "no ${f} under ${PREFIX}")
  endif()
endforeach()
set(work "${PREFIX}/../install-consumer")
file(REMOVE_RECURSE "${work}")
macro(run)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "${ARGN}: exit ${rc}\n${out}\n${err}")
  endif()
endmacro()
run("${CMAKE_COMMAND}" -S "${SOURCE}/tests/consumer" -B "${work}/build" -G Ninja -DCMAKE_BUILD_TYPE=Release
    "-DCMAKE_PREFIX_PATH=${PREFIX}")
run("${CMAKE_COMMAND}" --build "${work}/build")
execute_process(COMMAND "${CMAKE_COMMAND}" -E env "PKG_CONFIG_PATH=${PREFIX}/lib/pkgconfig" pkg-config --cflags --libs
                        splatpose OUTPUT_VARIABLE pc RESULT_VARIABLE rc OUTPUT_STRIP_TRAILING_WHITESPACE)
if(NOT rc EQUAL 0 OR NOT pc MATCHES "-lsplatpose")
  message(FATAL_ERROR "pkg-config splatpose: '${pc}' (exit ${rc})")
endif()
separate_arguments(pc_flags UNIX_COMMAND "${pc}")
run(c++ "${SOURCE}/tests/consumer/main.cpp" -o "${work}/consumer-pc" ${pc_flags} "-Wl,-rpath,${PREFIX}/lib")

# A tiny model, made by the installed CLI.
set(env "${CMAKE_COMMAND}" -E env --unset=SPLATPOSE_WEIGHTS_DIR "XDG_DATA_HOME=${PREFIX}/no-data")
run(${env} "${PREFIX}/bin/splatpose" --quiet synth --out "${work}/obj" --preset tiny --queries 1 --seed 2)
run(${env} "${PREFIX}/bin/splatpose" --quiet train --data "${work}/obj" --out "${work}/model" --iterations 30)
set(image "${work}/obj/test/Burrs/0.png")
# Poses unrefined on both sides, so the scores repeat bit for bit (refined poses do not:
# the device sums their gradients in no fixed order).
run(${env} "${PREFIX}/bin/splatpose" --quiet detect --model "${work}/model" --images "${image}" --out "${work}/detect"
    --refine never)
file(READ "${work}/detect/results.json" results)
string(JSON cli_score GET "${results}" images 0 pred_score)
foreach(consumer "${work}/build/consumer" "${work}/consumer-pc")
  run(${env} "${consumer}" --refine never "${work}/model" "${image}")
  string(REGEX MATCH "\n({[^\n]*})" line "${out}")
  string(JSON lib_score GET "${CMAKE_MATCH_1}" pred_score)
  if(NOT lib_score STREQUAL cli_score)
    message(FATAL_ERROR "${consumer}: pred_score ${lib_score}, the CLI's ${cli_score}\n${out}")
  endif()
  execute_process(COMMAND ${env} "${consumer}" "${work}/no-such-model" OUTPUT_VARIABLE out RESULT_VARIABLE rc)
  if(NOT rc EQUAL 1 OR NOT out MATCHES "no-such-model")
    message(FATAL_ERROR "${consumer} on a missing model: exit ${rc}, '${out}'")
  endif()
endforeach()
