#pragma once
// The single include of vulkan.hpp for the engine, with its configuration.
#include <vulkan/vulkan_raii.hpp>
