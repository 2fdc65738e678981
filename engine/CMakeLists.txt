# The device engine and the types below it: foundation types (core, dataset: no Vulkan,
# so sfm needs none), the Vulkan runtime (vk), and the splatting stack built on it.
add_subdirectory(core)
add_subdirectory(dataset)
add_subdirectory(vk)
add_subdirectory(primitives)
add_subdirectory(splat)
add_subdirectory(render)
add_subdirectory(train)
add_subdirectory(pose)
