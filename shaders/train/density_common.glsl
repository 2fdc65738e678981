// What densification does with one Gaussian (density_classify writes it, the scatter
// passes read it). Output slots in this order: the original, its clone, two split children.
#ifndef SPLATPOSE_DENSITY_COMMON_GLSL
#define SPLATPOSE_DENSITY_COMMON_GLSL

const uint KEEP = 1u;      // the Gaussian survives as it is
const uint CLONE = 2u;     // plus a copy (small Gaussian, large gradient)
const uint CHILDREN = 4u;  // replaced by two samples of itself, scales / 1.6 (large Gaussian)

#endif
