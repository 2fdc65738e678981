// How visible are an object's defects? study_defects OBJ [OBJ...]
//
// For every defective query with a clean twin (synth --clean-twins), the mean CIEDE2000
// between the query and its twin over the defect's mask, and per defect type the
// distribution (min, 10th, 25th, 50th percentile) and how many fall under 1, 2 and 3
// (1 is about a just-noticeable difference). A study: numbers, not pass/fail.
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "assets/synth/visibility.hpp"
#include "engine/core/error.hpp"
#include "engine/dataset/image.hpp"
#include "engine/dataset/madsim.hpp"

using namespace splatpose;
namespace fs = std::filesystem;

int main(int argc, char** argv) {
  try {
    if (argc < 2) throw Error("usage: study_defects OBJ [OBJ...]");
    std::map<std::string, std::vector<double>> all;
    for (int i = 1; i < argc; ++i) {
      const MadSimObject object = open_madsim(argv[i]);
      for (const QueryImage& q : object.queries) {
        if (!q.mask_path) continue;
        const fs::path twin = object.root / "ground_truth" / "clean" / fs::path(q.name).lexically_relative("test");
        if (!fs::exists(twin)) throw Error(twin.string() + ": no clean twin (synth --clean-twins)");
        const Image image = to_rgb_over(read_image(q.image_path));
        const Image clean = to_rgb_over(read_image(twin));
        Image mask = read_image(*q.mask_path);
        if (mask.channels != 1) throw Error(q.mask_path->string() + ": expected a one-channel mask");
        const double de = synth::mean_ciede2000(image, clean, mask);
        all[q.type].push_back(de);
        std::printf("%s %s %.2f\n", argv[i], q.name.c_str(), de);
      }
    }
    std::printf("%-8s %5s %6s %6s %6s %6s %5s %5s %5s\n", "type", "n", "min", "p10", "p25", "p50", "<1", "<2", "<3");
    for (auto& [type, v] : all) {
      std::sort(v.begin(), v.end());
      auto pct = [&](double p) { return v[std::min(v.size() - 1, std::size_t(p * v.size()))]; };
      auto under = [&](double t) { return std::count_if(v.begin(), v.end(), [t](double x) { return x < t; }); };
      std::printf("%-8s %5zu %6.2f %6.2f %6.2f %6.2f %5ld %5ld %5ld\n", type.c_str(), v.size(), v.front(), pct(0.1),
                  pct(0.25), pct(0.5), long(under(1)), long(under(2)), long(under(3)));
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "study_defects: %s\n", e.what());
    return 1;
  }
}
