// Device radix sort vs std::sort / std::stable_sort of the same (key, value) pairs on
// this machine; device prefix sum for reference. Items/s is pairs per second.
//   build/tests/bench/bench_primitives [--benchmark_filter=Sort]
#include <benchmark/benchmark.h>

#include <algorithm>
#include <random>

#include "engine/vk/commands.hpp"
#include "engine/primitives/radix_sort.hpp"
#include "engine/primitives/scan.hpp"

using namespace splatpose::gpu;

namespace {

Context& device() {
  static Context ctx;
  return ctx;
}

template <class Key>
std::vector<std::pair<Key, std::uint32_t>> random_pairs(std::size_t n) {
  std::mt19937_64 rng(42);
  std::vector<std::pair<Key, std::uint32_t>> v(n);
  for (std::size_t i = 0; i < n; ++i) v[i] = {Key(rng()), std::uint32_t(i)};
  return v;
}

template <class Key>
void BM_DeviceRadixSort(benchmark::State& state) {
  const std::uint32_t n = std::uint32_t(state.range(0));
  Context& ctx = device();
  auto pairs = random_pairs<Key>(n);
  std::vector<Key> keys(n);
  std::vector<std::uint32_t> values(n);
  for (std::uint32_t i = 0; i < n; ++i) std::tie(keys[i], values[i]) = pairs[i];
  Buffer kb(ctx, n * sizeof(Key), "keys"), vb(ctx, n * 4, "values");
  RadixSorter sorter(ctx);
  Commands cmd(ctx);
  double gpu_ms = 0;
  for (auto _ : state) {
    state.PauseTiming();
    kb.upload(keys);
    vb.upload(values);
    state.ResumeTiming();
    cmd.stage("sort");
    sorter.record(cmd, kb, vb, n, sizeof(Key) / 4, 8 * sizeof(Key));
    cmd.submit_and_wait();
    for (const auto& t : cmd.stage_times()) {gpu_ms += t.ms; state.counters[t.name]=t.ms;}
  }
  state.SetItemsProcessed(state.iterations() * n);
  state.counters["gpu_ms"] = gpu_ms / double(state.iterations());
  state.SetLabel(ctx.info().name);
}

template <class Key, bool Stable>
void BM_StdSort(benchmark::State& state) {
  const std::size_t n = std::size_t(state.range(0));
  auto pairs = random_pairs<Key>(n);
  std::vector<std::pair<Key, std::uint32_t>> work;
  auto by_key = [](const auto& a, const auto& b) { return a.first < b.first; };
  for (auto _ : state) {
    state.PauseTiming();
    work = pairs;
    state.ResumeTiming();
    if constexpr (Stable) std::stable_sort(work.begin(), work.end(), by_key);
    else std::sort(work.begin(), work.end(), by_key);
    benchmark::DoNotOptimize(work.data());
  }
  state.SetItemsProcessed(state.iterations() * n);
}

void BM_DeviceScan(benchmark::State& state) {
  const std::uint32_t n = std::uint32_t(state.range(0));
  Context& ctx = device();
  Buffer a(ctx, n * 4, "scan data");
  a.upload(std::vector<std::uint32_t>(n, 1));
  PrefixSum scan(ctx);
  Commands cmd(ctx);
  for (auto _ : state) {
    scan.record(cmd, a, a, n);
    cmd.submit_and_wait();
  }
  state.SetItemsProcessed(state.iterations() * n);
}

}  // namespace

BENCHMARK(BM_DeviceRadixSort<std::uint32_t>)->Arg(1 << 20)->Arg(4 << 20)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_StdSort<std::uint32_t, false>)->Arg(1 << 20)->Arg(4 << 20)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_StdSort<std::uint32_t, true>)->Arg(1 << 20)->Arg(4 << 20)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_DeviceRadixSort<std::uint64_t>)->Arg(4 << 20)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_StdSort<std::uint64_t, false>)->Arg(4 << 20)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_DeviceScan)->Arg(4 << 20)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_MAIN();
