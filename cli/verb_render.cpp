// splatpose render: a Gaussian-splatting model at every camera of a transforms.json.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <iostream>
#include <memory>

#include "cli/verbs.hpp"
#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"
#include "engine/dataset/transforms.hpp"
#include "engine/render/renderer.hpp"
#include "engine/splat/ply.hpp"

namespace splatpose::cli {

namespace fs = std::filesystem;

// MODEL directory (MODEL/point_cloud.ply) or a bare .ply.
static fs::path model_ply_path(const fs::path& model) {
  std::error_code ec;
  if (fs::is_directory(model, ec)) return model / "point_cloud.ply";
  return model;
}

void add_render_verb(CLI::App& app, const GlobalOptions& global, Action& action) {
  struct Opts {
    std::string model, transforms, out;
    std::optional<int> size;
    std::vector<float> background{1, 1, 1};
  };
  auto o = std::make_shared<Opts>();
  auto* cmd = app.add_subcommand("render", "Render a Gaussian-splatting model at every camera of a transforms.json");
  cmd->add_option("--model", o->model, "model directory (point_cloud.ply inside) or a .ply file")->required();
  cmd->add_option("--transforms", o->transforms, "Blender-style transforms.json (with w/h, or give --size)")->required();
  cmd->add_option("--out", o->out, "output directory: one PNG per frame, named after its file_path")->required();
  cmd->add_option("--size", o->size, "image width in px (height keeps the aspect; square without w/h)")
      ->check(CLI::Range(8, 8192));
  cmd->add_option("--background", o->background, "background colour r g b in [0, 1]")->expected(3);
  cmd->callback([o, &global, &action] {
    action = [o, &global] {
      const Transforms tf = read_transforms(o->transforms);
      int width = tf.width.value_or(0), height = tf.height.value_or(tf.width.value_or(0));
      if (o->size) {
        height = width > 0 && height > 0 ? int(std::lround(double(*o->size) * height / width)) : *o->size;
        width = *o->size;
      }
      if (width <= 0 || height <= 0)
        fail_file(o->transforms, "has no 'w'/'h'; give the image size with --size");
      const splat::GaussianModel scene = splat::read_ply(model_ply_path(o->model));

      gpu::Context ctx(global.context_options());
      render::DeviceModel model(ctx);
      model.upload(scene);
      render::Renderer renderer(ctx);
      render::RenderOptions options;
      options.background = {o->background[0], o->background[1], o->background[2]};
      // A camera in pixels (fl_x ...) is at the file's w x h; --size scales it.
      if (tf.pixels && (!tf.width || !tf.height))
        fail_file(o->transforms, "gives the camera in pixels ('fl_x') but no 'w' and 'h' for it");
      const Intrinsics k = tf.pixels ? camera_of(tf, *tf.width, *tf.height).scaled_to(width, height)
                                     : Intrinsics::from_fov_x(tf.camera_angle_x, width, height);
      // Each frame is written under its file_path (folders kept, so test/Burrs/0 and
      // test/good/0 stay apart); a path that would leave --out keeps its file name only.
      std::vector<fs::path> names;
      for (const TransformsFrame& f : tf.frames) {
        fs::path name = fs::path(f.file_path).lexically_normal();
        if (name.is_absolute() || name.empty() || *name.begin() == "..") name = name.filename();
        name.replace_extension(".png");
        if (std::find(names.begin(), names.end(), name) != names.end())
          fail_file(o->transforms, "has two frames written as " + name.generic_string() + " (file_path \"" +
                                       f.file_path + "\"); every frame needs its own file_path");
        names.push_back(name);
      }
      remove_stale_temporaries(o->out, /*recursive=*/true);
      for (std::size_t i = 0; i < tf.frames.size(); ++i) {
        const TransformsFrame& f = tf.frames[i];
        render::RenderedImage img = renderer.render(model, k, f.pose(), options);
        const fs::path& name = names[i];
        write_png(fs::path(o->out) / name, img.rgb);
        spdlog::debug("render: {} ({} intersections)", name.string(), renderer.last_stats().intersections);
      }
      std::cout << "render: " << tf.frames.size() << " frames of " << scene.size() << " Gaussians at " << width << "x"
                << height << " on " << ctx.info().name << " -> " << o->out << "\n";
      return 0;
    };
  });
}

}  // namespace splatpose::cli
