# ctest: `cmake --install` into a fresh prefix gives a binary that runs from there, and the
# weights beside it when the build tree has them. -DBUILD=... -DPREFIX=... -DSOURCE=...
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
