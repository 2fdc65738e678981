// splatpose features: the device scorer's input and four taps for one image (cli.md).
#include <iostream>
#include <memory>

#include "cli/verbs.hpp"
#include "engine/core/error.hpp"
#include "engine/dataset/image.hpp"
#include "scoring/cnn/safetensors.hpp"
#include "scoring/scorer.hpp"

namespace splatpose::cli {

namespace fs = std::filesystem;

static scoring::NamedTensor named(const scoring::Tensor& t) {
  return {{t.channels, t.height, t.width}, t.data};
}

void add_features_verb(CLI::App& app, const GlobalOptions& global, Action& action) {
  struct Opts {
    std::string image, out, weights, backbone = "mobilenet_v2";
  };
  auto o = std::make_shared<Opts>();
  auto* cmd = app.add_subcommand("features", "Write the CNN scorer's input and taps for one image");
  cmd->add_option("--image", o->image, "RGB(A) image (PNG, ...); RGBA is composited onto white")->required();
  cmd->add_option("--out", o->out, "output .safetensors: float32 input [3,224,224] and tap0..tap3 [C,H,W]")->required();
  cmd->add_option("--weights", o->weights, "backbone weights (default: assets/weights/<backbone>.safetensors)");
  cmd->add_option("--backbone", o->backbone, "mobilenet_v2 (default) or efficientnet_b4")
      ->check(CLI::IsMember({"mobilenet_v2", "efficientnet_b4"}));
  cmd->callback([o, &global, &action] {
    action = [o, &global] {
      const Image rgb = to_rgb_over(read_image(o->image));
      gpu::Context ctx(global.context_options());
      scoring::Scorer scorer(ctx, scoring::ScorerOptions{o->weights, o->backbone});
      const scoring::DeviceFeatures f = scorer.features(rgb);
      scoring::SafetensorsFile file;
      file.tensors["input"] = named(f.input);
      const scoring::Network& net = scorer.network();
      for (size_t t = 0; t < net.taps.size(); ++t) {
        file.tensors["tap" + std::to_string(t)] = named(f.taps[t]);
        file.metadata["tap" + std::to_string(t)] = net.taps[t].name;
      }
      file.metadata["backbone"] = net.name;
      file.metadata["image"] = fs::path(o->image).filename().string();
      scoring::write_safetensors(o->out, file);
      if (!global.quiet) {
        std::cout << "features: " << o->image << " (" << rgb.width << "x" << rgb.height << ") through " << net.name
                  << " on " << ctx.info().name << " -> " << o->out << "\n";
        for (size_t t = 0; t < net.taps.size(); ++t)
          std::cout << "  tap" << t << " " << net.taps[t].name << " [" << f.taps[t].channels << "," << f.taps[t].height
                    << "," << f.taps[t].width << "]\n";
      }
      return 0;
    };
  });
}

}  // namespace splatpose::cli
