// Engine access-path bench (tests/bench/bench_engine.cpp) and test: y[i] = sum of x[i .. i+3]
// (indices clamped to n - 1), the same arithmetic read and written through different
// descriptor types. T is float or vec4; LOAD(j) and STORE(i, v) come from the including
// kernel.
layout(local_size_x = 64) in;
layout(push_constant) uniform Push { uint n; };

void main() {
  const uint i = gl_GlobalInvocationID.x + gl_GlobalInvocationID.y * gl_NumWorkGroups.x * 64u;
  if (i >= n) return;
  T s = T(0.0);
  for (uint k = 0; k < 4u; ++k) s += LOAD(min(i + k, n - 1u));
  STORE(i, s);
}
