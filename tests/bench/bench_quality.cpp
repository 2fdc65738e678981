// The training-quality benchmark of issue #5: a trained model rendered at the true poses
// of an object's good queries (ground_truth/query_poses.json, written by `synth`), each
// compared with the query photo by PSNR and SSIM (train::loss_reference: the 3DGS
// definitions, float64). Prints one line per query and the mean / min.
//   bench_quality --data OBJ --model MODEL_DIR_or_PLY [--size PX]
// --size: the render size (default: the query files'); queries are resized to it.
#include <cstdio>
#include <cstring>
#include <string>

#include "core/error.hpp"
#include "dataset/image.hpp"
#include "dataset/transforms.hpp"
#include "render/renderer.hpp"
#include "splat/ply.hpp"
#include "train/loss.hpp"

using namespace splatpose;
namespace fs = std::filesystem;

int main(int argc, char** argv) {
  std::string data, model;
  int size = 0;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--data")) data = argv[i + 1];
    if (!std::strcmp(argv[i], "--model")) model = argv[i + 1];
    if (!std::strcmp(argv[i], "--size")) size = std::stoi(argv[i + 1]);
  }
  if (data.empty() || model.empty()) {
    std::fprintf(stderr, "usage: bench_quality --data OBJ --model MODEL_DIR_or_PLY [--size PX]\n");
    return 2;
  }
  try {
    const Transforms tf = read_transforms(fs::path(data) / "ground_truth" / "query_poses.json");
    const fs::path ply = fs::is_directory(model) ? fs::path(model) / "point_cloud.ply" : fs::path(model);
    const splat::GaussianModel scene = splat::read_ply(ply);
    gpu::Context ctx;
    render::DeviceModel device_model(ctx);
    device_model.upload(scene);
    render::Renderer renderer(ctx);
    render::RenderOptions options;
    options.background = {1, 1, 1};  // the synth objects' background

    double sum_psnr = 0, sum_ssim = 0, min_psnr = 1e9, min_ssim = 1e9;
    int n = 0;
    for (const TransformsFrame& f : tf.frames) {
      if (f.file_path.find("/good/") == std::string::npos) continue;
      Image query = to_rgb_over(read_image(fs::path(data) / f.file_path));
      if (size > 0 && size != query.width)
        query = resize_image(query, size, int(std::lround(double(size) * query.height / query.width)));
      const Intrinsics k = Intrinsics::from_fov_x(tf.camera_angle_x, query.width, query.height);
      const render::RenderedImage img = renderer.render(device_model, k, f.pose(), options);
      const train::LossValues v = train::loss_reference(img.rgb, query, 0.2);
      std::printf("%-20s PSNR %6.2f dB  SSIM %.4f\n", f.file_path.c_str(), v.psnr, v.ssim);
      sum_psnr += v.psnr;
      sum_ssim += v.ssim;
      min_psnr = std::min(min_psnr, v.psnr);
      min_ssim = std::min(min_ssim, v.ssim);
      ++n;
    }
    if (n == 0) throw Error(data + ": no good queries in ground_truth/query_poses.json");
    std::printf("model %s: %zu Gaussians; %d good queries at their true poses: mean PSNR %.2f dB (min %.2f), "
                "mean SSIM %.4f (min %.4f)\n",
                ply.string().c_str(), scene.size(), n, sum_psnr / n, min_psnr, sum_ssim / n, min_ssim);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_quality: %s\n", e.what());
    return 1;
  }
}
