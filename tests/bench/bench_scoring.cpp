// Scorer benchmark (numbers, never pass/fail):
//   - MobileNetV2 backbone to the stride-16 tap at 224 px (one image), wall and GPU time,
//     GPU time per op kind;
//   - the anomaly map for one query/render pair (both through the backbone + the map);
//   - GFLOP/s of the pointwise kernel on MobileNetV2's own 1x1 layers, against this
//     machine's FMA peak (plain AVX2 loop, 1 and all threads) and against OpenCV's CPU
//     matrix product (cv::gemm, the same [out x in] x [in x pixels] product; cv::dnn is not
//     linked) and Eigen's, on the same layers;
//   - the C++ reference forward for scale;
//   - the CPU peer, where python3-torch and python3-torchvision are installed: PyTorch's
//     MobileNetV2 to the same tap (tests/bench/peer_cnn.py) in the same invocation, and our
//     time over its per image, per pair and per layer class.
//   build/tests/bench/bench_scoring [--runs N] [--weights FILE] [--no-peer]
#include <immintrin.h>
#include <unistd.h>

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "engine/core/stopwatch.hpp"
#include "scoring/device_ops.hpp"
#include "scoring/cnn/reference_cnn.hpp"
#include "scoring/scorer.hpp"

using namespace splatpose;
using namespace splatpose::scoring;

namespace {


double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

// tests/bench/peer_cnn.py, run now; prints our time over the peer's. Says why where it cannot run.
void compare_with_peer(int runs, double backbone_wall, double pair_wall, const std::vector<gpu::StageTime>& stages) {
  // Debian's python3-torch is importable from Debian's interpreter, not from another on PATH.
  const std::string python = access("/usr/bin/python3", X_OK) == 0 ? "/usr/bin/python3" : "python3";
  const std::string command = python + " '" + SPLATPOSE_PEER_CNN + "' --runs " + std::to_string(runs) +
                              " --threads " + std::to_string(std::max(1u, std::thread::hardware_concurrency()));
  std::printf("\nCPU peer (%s):\n", command.c_str());
  std::string text;
  if (FILE* pipe = popen(command.c_str(), "r")) {
    char buf[4096];
    while (std::fgets(buf, sizeof buf, pipe)) text += buf;
    if (pclose(pipe) != 0) text.clear();
  }
  nlohmann::json peer;
  try {
    peer = nlohmann::json::parse(text);
  } catch (const std::exception&) {
    std::printf("  not run: it needs python3-torch and python3-torchvision (sudo apt install python3-torch "
                "python3-torchvision)\n");
    return;
  }
  const double p1 = peer.at("batch1_ms"), p2 = peer.at("batch2_ms");
  std::printf("  PyTorch %s, %d threads, median of %d: batch 1 %.2f ms, batch 2 %.2f ms\n",
              peer.at("torch").get<std::string>().c_str(), peer.at("threads").get<int>(), runs, p1, p2);
  std::printf("  ours / peer: backbone, one image %.2f (%.2f / %.2f ms); anomaly map for a pair over the peer's "
              "batch of 2 %.2f (%.2f / %.2f ms; ours includes the map)\n",
              backbone_wall / p1, backbone_wall, p1, pair_wall / p2, pair_wall, p2);
  for (const char* cls : {"pointwise", "depthwise", "conv2d"}) {
    double ours = 0;
    for (const gpu::StageTime& t : stages)
      if (t.name == cls) ours += t.ms;
    const double theirs = peer.at("per_class_ms").at(cls);
    std::printf("  %-9s one image: ours %.2f ms (GPU, fused BN and activation) / peer %.2f ms (convolutions "
                "alone) = %.2f\n",
                cls, ours, theirs, theirs > 0 ? ours / theirs : 0.0);
  }
}

double gpu_total(const std::vector<gpu::StageTime>& stages) {
  double s = 0;
  for (const auto& t : stages) s += t.ms;
  return s;
}

void print_stages(const std::vector<gpu::StageTime>& stages) {
  for (const auto& t : stages) std::printf("      %-16s %8.2f ms\n", t.name.c_str(), t.ms);
}

// Peak single-precision FMA throughput of one thread: 10 independent 8-wide FMA chains
// (enough to cover the FMA latency on current x86 cores), no memory traffic.
__attribute__((target("avx2,fma"))) double fma_gflops_one_thread(double seconds) {
  __m256 acc[10];
  for (int i = 0; i < 10; ++i) acc[i] = _mm256_set1_ps(float(i) * 1e-3f);
  const __m256 a = _mm256_set1_ps(0.999999f), b = _mm256_set1_ps(1e-7f);
  std::int64_t iters = 0;
  const auto t0 = Clock::now();
  double elapsed = 0;
  while (elapsed < seconds) {
    for (int r = 0; r < 100000; ++r)
      for (int i = 0; i < 10; ++i) acc[i] = _mm256_fmadd_ps(acc[i], a, b);
    iters += 100000;
    elapsed = ms_since(t0) * 1e-3;
  }
  __m256 s = acc[0];
  for (int i = 1; i < 10; ++i) s = _mm256_add_ps(s, acc[i]);
  float out[8];
  _mm256_storeu_ps(out, s);
  volatile float sink = out[0];
  (void)sink;
  return double(iters) * 10 * 8 * 2 / elapsed * 1e-9;
}

double fma_gflops(unsigned threads, double seconds) {
  std::vector<double> r(threads);
  std::vector<std::thread> pool;
  for (unsigned t = 0; t < threads; ++t) pool.emplace_back([&, t] { r[t] = fma_gflops_one_thread(seconds); });
  for (auto& t : pool) t.join();
  double s = 0;
  for (double v : r) s += v;
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  int runs = 10;
  ScorerOptions options;
  bool peer = true;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--no-peer")) peer = false;
    else if (i + 1 < argc && !std::strcmp(argv[i], "--runs")) runs = std::max(1, std::stoi(argv[++i]));
    else if (i + 1 < argc && !std::strcmp(argv[i], "--weights")) options.weights = argv[++i];
  }
  try {
    gpu::Context ctx;
    std::printf("device: %s (%s)\n", ctx.info().name.c_str(), gpu::to_string(ctx.info().type));
    std::printf("cpu threads: %u\n", std::thread::hardware_concurrency());
    Scorer scorer(ctx, options);
    const Network& net = scorer.network();
    const int s = net.input.size;
    std::printf("backbone: %s to %s, %.1f MMAC at %d px\n", net.name.c_str(), net.taps.back().name.c_str(),
                net.macs(s, s) * 1e-6, s);

    std::mt19937 gen(1);
    std::uniform_real_distribution<float> u(0.0f, 1.0f);
    Image query(s, s, 3), render(s, s, 3);
    for (size_t i = 0; i < query.pixels.size(); ++i) render.pixels[i] = query.pixels[i] = u(gen);
    for (int y = 100; y < 130; ++y)
      for (int x = 60; x < 90; ++x) query.at(x, y, 0) = 1.0f;
    const Tensor input = prepare_input(query, net.input);

    // --- backbone, one image, from the prepared 224 px input ---
    scorer.features(input);  // warm-up: buffers, pipelines
    std::vector<double> wall, gpu;
    std::vector<gpu::StageTime> stages;
    for (int r = 0; r < runs; ++r) {
      const auto t0 = Clock::now();
      scorer.features(input);
      wall.push_back(ms_since(t0));
      stages = scorer.last_stage_times();
      gpu.push_back(gpu_total(stages));
    }
    std::printf("\nbackbone to the stride-16 tap, 1 image at %d px (target <= 40 ms):\n", s);
    std::printf("  wall %.2f ms (median of %d; upload + one submission + tap downloads), GPU %.2f ms, %.2f GFLOP/s\n",
                median(wall), runs, median(gpu), 2.0 * net.macs(s, s) / (median(gpu) * 1e6));
    print_stages(stages);
    const double backbone_wall = median(wall);
    const std::vector<gpu::StageTime> backbone_stages = stages;

    // --- features from an RGB image (device resize + normalise) ---
    Image big(800, 800, 3);
    for (float& v : big.pixels) v = u(gen);
    scorer.features(big);
    wall.clear();
    for (int r = 0; r < runs; ++r) {
      const auto t0 = Clock::now();
      scorer.features(big);
      wall.push_back(ms_since(t0));
    }
    std::printf("  features(800x800 RGB) incl. device resize: wall %.2f ms\n", median(wall));

    // --- anomaly map, one pair ---
    scorer.anomaly_map(query, render);
    wall.clear();
    gpu.clear();
    for (int r = 0; r < runs; ++r) {
      const auto t0 = Clock::now();
      scorer.anomaly_map(query, render);
      wall.push_back(ms_since(t0));
      stages = scorer.last_stage_times();
      gpu.push_back(gpu_total(stages));
    }
    std::printf("\nanomaly map, one %dx%d query/render pair (batch of 2 through the backbone; target <= 80 ms):\n", s, s);
    std::printf("  wall %.2f ms (median of %d), GPU %.2f ms\n", median(wall), runs, median(gpu));
    print_stages(stages);
    const double pair_wall = median(wall);
    if (peer) compare_with_peer(runs, backbone_wall, pair_wall, backbone_stages);

    // --- the same pair with the generic kernels (direct pointwise, one depthwise output per
    // invocation), runs interleaved with the default so machine load hits both alike ---
    {
      ScorerOptions generic_options = options;
      generic_options.kernels = {DeviceOps::WeightsPath::Direct, false};
      Scorer generic(ctx, generic_options);
      generic.anomaly_map(query, render);
      std::vector<double> wall_default, wall_generic, gpu_default, gpu_generic;
      std::vector<gpu::StageTime> stages_generic;
      for (int r = 0; r < runs; ++r) {
        auto t0 = Clock::now();
        scorer.anomaly_map(query, render);
        wall_default.push_back(ms_since(t0));
        gpu_default.push_back(gpu_total(scorer.last_stage_times()));
        t0 = Clock::now();
        generic.anomaly_map(query, render);
        wall_generic.push_back(ms_since(t0));
        stages_generic = generic.last_stage_times();
        gpu_generic.push_back(gpu_total(stages_generic));
      }
      std::printf("  interleaved with the generic kernels (direct pointwise, 1 depthwise output per invocation):\n");
      std::printf("  default wall %.2f ms, GPU %.2f ms | generic wall %.2f ms, GPU %.2f ms (medians of %d); generic:\n",
                  median(wall_default), median(gpu_default), median(wall_generic), median(gpu_generic), runs);
      print_stages(stages_generic);
    }

    // --- the map's colour term: the same pair without it, runs interleaved ---
    {
      ScorerOptions plain_options = options;
      plain_options.map.colour_weight = 0.0f;
      Scorer plain(ctx, plain_options);
      plain.anomaly_map(query, render);
      std::vector<double> wall_with, wall_without, colour_gpu;
      for (int r = 0; r < runs; ++r) {
        auto t0 = Clock::now();
        scorer.anomaly_map(query, render);
        wall_with.push_back(ms_since(t0));
        for (const gpu::StageTime& st : scorer.last_stage_times())
          if (st.name == "colour") colour_gpu.push_back(st.ms);
        t0 = Clock::now();
        plain.anomaly_map(query, render);
        wall_without.push_back(ms_since(t0));
      }
      std::printf("  interleaved with and without the colour term: wall %.2f / %.2f ms, colour stage GPU %.2f ms "
                  "(medians of %d)\n",
                  median(wall_with), median(wall_without), colour_gpu.empty() ? 0.0 : median(colour_gpu), runs);
    }

    // --- pointwise kernel alone on MobileNetV2's 1x1 layers ---
    const double peak1 = fma_gflops(1, 0.5);
    const unsigned nthreads = std::max(1u, std::thread::hardware_concurrency());
    const double peak_all = fma_gflops(nthreads, 0.5);
    std::printf("\nCPU FMA peak (AVX2 loop, 10 chains x 8 floats): %.1f GFLOP/s on 1 thread, %.1f on %u threads\n", peak1,
                peak_all, nthreads);
    cv::setNumThreads(int(nthreads));
    std::printf("pointwise layers (device kernel vs cv::gemm with %d threads vs Eigen 1 thread; GFLOP/s):\n",
                cv::getNumThreads());
    const std::vector<Shape> shapes = net.layer_shapes(s, s);
    DeviceOps ops(ctx);
    gpu::Commands cmd(ctx, 8);
    double dev_flops = 0, dev_ms = 0;
    for (const char* name : {"block_1_expand", "block_1_project", "block_3_expand", "block_6_expand", "block_10_expand",
                             "block_10_project"}) {
      const int li = net.find_layer(name);
      if (li < 0 || net.layers[li].type != OpType::Pointwise) continue;
      const Layer& l = net.layers[li];
      const Shape in_shape = net.layers[li].inputs[0] == kNetworkInput ? Shape{3, s, s} : shapes[l.inputs[0]];
      const int n = in_shape.height * in_shape.width, m = l.out_channels, k = l.in_channels;
      const double flops = 2.0 * m * n * k;
      std::vector<float> x(std::size_t(k) * n);
      for (float& v : x) v = u(gen);
      gpu::Buffer bx(ctx, x.size() * 4, "x"), bw(ctx, l.weights.size() * 4, "w"), bb(ctx, l.bias.size() * 4, "b"),
          by(ctx, std::size_t(m) * n * 4, "y");
      bx.upload(x);
      bw.upload(l.weights);
      bb.upload(l.bias);
      const int reps = 20;
      std::vector<double> times;
      for (int r = 0; r < 3; ++r) {
        cmd.stage("pointwise");
        for (int i = 0; i < reps; ++i) ops.pointwise(cmd, m, n, k, Activation::None, bw, bb, bx, nullptr, by);
        cmd.submit_and_wait();
        times.push_back(gpu_total(cmd.stage_times()) / reps);
      }
      const double t_dev = median(times);
      dev_flops += flops;
      dev_ms += t_dev;

      cv::Mat W(m, k, CV_32F, const_cast<float*>(l.weights.data())), X(k, n, CV_32F, x.data()), Y;
      cv::gemm(W, X, 1.0, cv::noArray(), 0.0, Y);
      times.clear();
      for (int r = 0; r < 5; ++r) {
        const auto t0 = Clock::now();
        cv::gemm(W, X, 1.0, cv::noArray(), 0.0, Y);
        times.push_back(ms_since(t0));
      }
      const double t_cv = median(times);
      Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> EW(l.weights.data(), m, k);
      Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> EX(x.data(), k, n);
      Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> EY(m, n);
      EY.noalias() = EW * EX;
      times.clear();
      for (int r = 0; r < 5; ++r) {
        const auto t0 = Clock::now();
        EY.noalias() = EW * EX;
        times.push_back(ms_since(t0));
      }
      const double t_eigen = median(times);
      std::printf("  %-17s %3d->%3d x %5d px: device %7.3f ms %6.1f | cv::gemm %7.3f ms %6.1f | Eigen %7.3f ms %6.1f\n",
                  name, k, m, n, t_dev, flops / (t_dev * 1e6), t_cv, flops / (t_cv * 1e6), t_eigen,
                  flops / (t_eigen * 1e6));
    }
    if (dev_ms > 0)
      std::printf("  device pointwise overall: %.1f GFLOP/s = %.0f %% of the %u-thread FMA peak\n",
                  dev_flops / (dev_ms * 1e6), 100.0 * dev_flops / (dev_ms * 1e6) / peak_all, nthreads);

    // --- the C++ reference, for scale ---
    const auto t0 = Clock::now();
    forward_reference(net, input);
    std::printf("\nC++ reference forward (double accumulation, 1 thread): %.1f ms\n", ms_since(t0));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_scoring: %s\n", e.what());
    return 1;
  }
  return 0;
}
