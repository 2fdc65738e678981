# Compiles GLSL compute shaders to SPIR-V with glslc at build time and embeds the words in
# a static library, so the binary never looks for shader files at run time.
#
#   splatpose_embed_shaders(TARGET name SOURCES a/b.comp ... INCLUDE_DIRS dir...
#                           [VARIANTS "a/b.comp SWITCH ..." ...]
#                           [HEADER shaders/spirv.hpp] [PREFIX ""])
#
# Each shader "a/b.comp" becomes `splatpose::spirv::<PREFIX>a_b` (std::span<const uint32_t>)
# declared in the generated header HEADER (default <shaders/spirv.hpp>).
#
# A shader named in VARIANTS is compiled once per combination of its switches, each passed
# to glslc as -DNAME=value: `NAME` takes 0 and 1, `NAME=3,5` the values listed. It is
# looked up with a typed key instead:
#   struct a_b_key { bool name = false; std::uint32_t other = 3; };   // switch names, lower case
#   std::span<const std::uint32_t> a_b(const a_b_key& key);
# so a caller writes spirv::a_b({.name = texel_reads}); a value that was not compiled
# throws std::invalid_argument.
find_program(GLSLC glslc REQUIRED)

# Appends the glslc command for one SPIR-V file; `defines` is a list of NAME=value.
function(_splatpose_compile_shader src ident defines inc_flags out_var)
  set(gen_dir ${CMAKE_CURRENT_BINARY_DIR}/generated)
  set(num_file ${gen_dir}/${ident}.spv.inc)
  set(def_flags)
  foreach(d IN LISTS defines)
    list(APPEND def_flags -D${d})
  endforeach()
  add_custom_command(
    OUTPUT ${num_file}
    COMMAND ${GLSLC} --target-env=vulkan1.1 -O -Werror -mfmt=num ${inc_flags} ${def_flags}
            -MD -MF ${num_file}.d -o ${num_file} ${CMAKE_CURRENT_SOURCE_DIR}/${src}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${src}
    DEPFILE ${num_file}.d
    COMMENT "glslc ${src} ${def_flags}"
    VERBATIM)
  set(${out_var} ${num_file} PARENT_SCOPE)
endfunction()

function(splatpose_embed_shaders)
  cmake_parse_arguments(ARG "" "TARGET;HEADER;PREFIX" "SOURCES;INCLUDE_DIRS;VARIANTS" ${ARGN})
  if(NOT ARG_HEADER)
    set(ARG_HEADER shaders/spirv.hpp)
  endif()
  set(gen_dir ${CMAKE_CURRENT_BINARY_DIR}/generated)
  set(inc_flags)
  foreach(dir IN LISTS ARG_INCLUDE_DIRS)
    list(APPEND inc_flags -I ${dir})
  endforeach()

  # VARIANTS: "src SWITCH..." -> switches_<ident>
  set(variant_sources)
  foreach(spec IN LISTS ARG_VARIANTS)
    separate_arguments(words UNIX_COMMAND "${spec}")
    list(POP_FRONT words src)
    if(NOT src IN_LIST ARG_SOURCES)
      message(FATAL_ERROR "splatpose_embed_shaders: VARIANTS names ${src}, which is not among SOURCES")
    endif()
    list(APPEND variant_sources ${src})
    string(REGEX REPLACE "\\.comp$" "" stem ${src})
    string(MAKE_C_IDENTIFIER ${ARG_PREFIX}${stem} ident)
    set(switches_${ident} ${words})
  endforeach()

  set(decls "")
  set(cpp_files)
  foreach(src IN LISTS ARG_SOURCES)
    string(REGEX REPLACE "\\.comp$" "" stem ${src})
    string(MAKE_C_IDENTIFIER ${ARG_PREFIX}${stem} ident)
    set(cpp_file ${gen_dir}/${ident}.cpp)
    if(NOT src IN_LIST variant_sources)
      _splatpose_compile_shader(${src} ${ident} "" "${inc_flags}" num_file)
      file(GENERATE OUTPUT ${cpp_file} CONTENT
"#include \"${ARG_HEADER}\"
namespace splatpose::spirv {
static const std::uint32_t k_${ident}[] = {
#include \"${ident}.spv.inc\"
};
const std::span<const std::uint32_t> ${ident}(k_${ident});
}
")
      set_source_files_properties(${cpp_file} PROPERTIES OBJECT_DEPENDS ${num_file})
      string(APPEND decls "extern const std::span<const std::uint32_t> ${ident};\n")
    else()
      # The combinations, the first switch most significant: each a "|"-separated list
      # of NAME=value, with an identifier suffix beside it.
      set(combos "")
      set(suffixes "")
      set(key_fields "")
      set(index_code "")
      foreach(sw IN LISTS switches_${ident})
        if(sw MATCHES "^([A-Z0-9_]+)=(.+)$")
          set(name ${CMAKE_MATCH_1})
          string(REPLACE "," ";" values "${CMAKE_MATCH_2}")
          list(GET values 0 first)
          string(TOLOWER ${name} field)
          string(APPEND key_fields "  std::uint32_t ${field} = ${first};\n")
          string(REPLACE ";" ", " value_list "${values}")
          list(LENGTH values count)
          string(APPEND index_code
"  {
    const std::uint32_t values[] = {${value_list}};
    std::size_t i = 0;
    while (i < ${count} && values[i] != key.${field}) ++i;
    if (i == ${count})
      throw std::invalid_argument(\"${ident}: ${name}=\" + std::to_string(key.${field}) + \" is not compiled\");
    index = index * ${count} + i;
  }
")
        elseif(sw MATCHES "^[A-Z0-9_]+$")
          set(name ${sw})
          set(values 0 1)
          string(TOLOWER ${name} field)
          string(APPEND key_fields "  bool ${field} = false;\n")
          string(APPEND index_code "  index = index * 2 + (key.${field} ? 1 : 0);\n")
        else()
          message(FATAL_ERROR "splatpose_embed_shaders: bad switch '${sw}' for ${src} (NAME or NAME=v1,v2)")
        endif()
        string(TOLOWER ${name} lname)
        set(new_combos "")
        set(new_suffixes "")
        if(combos STREQUAL "")
          foreach(v IN LISTS values)
            list(APPEND new_combos "${name}=${v}")
            list(APPEND new_suffixes "${lname}${v}")
          endforeach()
        else()
          foreach(c s IN ZIP_LISTS combos suffixes)
            foreach(v IN LISTS values)
              list(APPEND new_combos "${c}|${name}=${v}")
              list(APPEND new_suffixes "${s}_${lname}${v}")
            endforeach()
          endforeach()
        endif()
        set(combos ${new_combos})
        set(suffixes ${new_suffixes})
      endforeach()

      set(arrays "")
      set(table "")
      set(num_files)
      foreach(c s IN ZIP_LISTS combos suffixes)
        string(REPLACE "|" ";" defines "${c}")
        _splatpose_compile_shader(${src} ${ident}__${s} "${defines}" "${inc_flags}" num_file)
        list(APPEND num_files ${num_file})
        string(APPEND arrays "static const std::uint32_t k_${s}[] = {\n#include \"${ident}__${s}.spv.inc\"\n};\n")
        string(APPEND table "      std::span<const std::uint32_t>(k_${s}),\n")
      endforeach()
      file(GENERATE OUTPUT ${cpp_file} CONTENT
"#include \"${ARG_HEADER}\"
#include <stdexcept>
#include <string>
namespace splatpose::spirv {
namespace {
${arrays}}  // namespace
std::span<const std::uint32_t> ${ident}(const ${ident}_key& key) {
  static const std::span<const std::uint32_t> variants[] = {
${table}  };
  std::size_t index = 0;
${index_code}  return variants[index];
}
}
")
      set_source_files_properties(${cpp_file} PROPERTIES OBJECT_DEPENDS "${num_files}")
      string(APPEND decls "struct ${ident}_key {\n${key_fields}};\n"
                          "std::span<const std::uint32_t> ${ident}(const ${ident}_key& key);\n")
    endif()
    list(APPEND cpp_files ${cpp_file})
  endforeach()
  file(GENERATE OUTPUT ${gen_dir}/${ARG_HEADER} CONTENT
"#pragma once
// Generated by shaders/EmbedShaders.cmake: SPIR-V of every compute shader.
#include <cstdint>
#include <span>
namespace splatpose::spirv {
${decls}}
")
  add_library(${ARG_TARGET} STATIC ${cpp_files})
  target_include_directories(${ARG_TARGET} PUBLIC ${gen_dir} PRIVATE ${gen_dir})
endfunction()
