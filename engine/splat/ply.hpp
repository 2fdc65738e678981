#pragma once
// The standard 3DGS .ply: one "vertex" element with float properties
//   x y z nx ny nz f_dc_0..2 f_rest_0..(3K-1) opacity scale_0..2 rot_0..3
// (K = 0, 3, 8, 15 rest coefficients per channel for SH degree 0..3; f_rest is
// channel-major: f_rest_{c*K + k-1}). opacity is a logit, scale a log, rot is w x y z.
#include <filesystem>

#include "engine/splat/model.hpp"

namespace splatpose::splat {

// Reads binary (little or big endian) or ascii PLY. The SH degree follows from the number
// of f_rest properties (0/9/24/45); normals and any other properties, in any order and of
// any type, are ignored, as are other elements. Required properties must be float.
// Every problem (missing file, bad magic or header, missing or non-float required
// property, truncated data, data past the declared vertex count, NaN/inf values, zero
// quaternion) throws Error("<path>: <problem>").
GaussianModel read_ply(const std::filesystem::path& path);

// Writes binary little-endian with exactly the header the reference 3DGS code writes
// (normals as zeros, 3K f_rest for the model's SH degree, so the degree round-trips).
// Atomic: the file appears complete or not at all. Throws Error naming the file if the
// model does not validate or the write fails.
void write_ply(const std::filesystem::path& path, const GaussianModel& model);

}  // namespace splatpose::splat
