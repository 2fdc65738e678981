# All GLSL of the project. Shaders are grouped by the module that dispatches them.
file(GLOB_RECURSE shader_sources CONFIGURE_DEPENDS RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}
     ${CMAKE_CURRENT_SOURCE_DIR}/*.comp)
# Kernels compiled once per combination of their switches (EmbedShaders.cmake), each a
# preprocessor macro the body tests with #if, so a variant carries only what it uses: a
# module that declares a capability the device lacks is invalid even where the code
# never runs (float atomics, subgroup operations).
#   TEXEL_READS    inputs through uniform texel buffers (CPU drivers), else storage buffers
#   FLOAT_ATOMICS  float atomic add, else a compare-and-swap loop on the float's bits
#   REDUCE         a subgroup sum before the atomics (needs subgroup vote and arithmetic)
#   KERNEL_SIZE    the window, so its loops unroll
set(shader_variants
    "primitives/radix_histogram.comp TEXEL_READS"
    "primitives/radix_scatter.comp TEXEL_READS"
    "render/project.comp TEXEL_READS"
    "render/project_backward.comp TEXEL_READS"
    "render/composite_backward.comp FLOAT_ATOMICS REDUCE TEXEL_READS"
    "train/adam.comp TEXEL_READS"
    "train/ssim_forward_h.comp TEXEL_READS"
    "train/ssim_forward_v.comp TEXEL_READS"
    "train/ssim_blur.comp TEXEL_READS"
    "train/loss_grad.comp TEXEL_READS"
    "scoring/depthwise.comp KERNEL_SIZE=3,5")
splatpose_embed_shaders(TARGET splatpose_shaders SOURCES ${shader_sources} VARIANTS ${shader_variants}
                        INCLUDE_DIRS ${CMAKE_CURRENT_SOURCE_DIR}/include)
