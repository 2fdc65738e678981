#include "assets/synth/synth.hpp"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <exception>
#include <mutex>
#include <nlohmann/json.hpp>
#include <thread>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"
#include "engine/dataset/image.hpp"
#include "engine/dataset/transforms.hpp"
#include "assets/synth/object.hpp"
#include "assets/synth/plan.hpp"
#include "assets/synth/visibility.hpp"
#include "assets/synth/render.hpp"

namespace splatpose::synth {
namespace fs = std::filesystem;

namespace {

struct Preset {
  const char* name;
  int size, views, queries;
};
constexpr Preset kPresets[] = {{"tiny", 96, 40, 8}, {"madsim", 800, 210, 75}};
constexpr int kMaxAttempts = 60;
constexpr char kMarker[] = "synth.json";  // identifies a folder this generator made

struct Resolved {
  int size, views, queries;
};

Resolved resolve(const SynthOptions& o) {
  const Preset* preset = nullptr;
  for (const Preset& p : kPresets)
    if (o.preset == p.name) preset = &p;
  if (!preset) throw Error("unknown preset '" + o.preset + "' (known: tiny, madsim)");
  Resolved r{o.size.value_or(preset->size), o.views.value_or(preset->views), o.queries.value_or(preset->queries)};
  if (r.size < 16) throw Error("--size must be at least 16 px (got " + std::to_string(r.size) + ")");
  if (r.size > 8192) throw Error("--size must be at most 8192 px (got " + std::to_string(r.size) + ")");
  if (r.views < 1 || r.views > kRigViews)
    throw Error("--views must lie in 1.." + std::to_string(kRigViews) + " (got " + std::to_string(r.views) + ")");
  if (r.queries < 0) throw Error("--queries must not be negative (got " + std::to_string(r.queries) + ")");
  if (r.queries > 100000) throw Error("--queries must be at most 100000 (got " + std::to_string(r.queries) + ")");
  if (o.threads < 0) throw Error("--threads must not be negative");
  if (o.out.empty()) throw Error("--out is required");
  rig_span(o.rig);  // an unknown rig fails here, before any work
  if (!o.shape.empty() && std::find(shape_names().begin(), shape_names().end(), o.shape) == shape_names().end()) {
    std::string list;
    for (const auto& n : shape_names()) list += (list.empty() ? "" : ", ") + n;
    throw Error("unknown shape '" + o.shape + "' (known: " + list + ")");
  }
  return r;
}

// Area-weighted downscale (or nearest upscale) for contact-sheet thumbnails.
Image thumbnail(const Image& src, int side) {
  Image out(side, side, src.channels, 0.0f);
  const double s = double(src.width) / side;
  for (int y = 0; y < side; ++y)
    for (int x = 0; x < side; ++x) {
      const double x0 = x * s, x1 = (x + 1) * s, y0 = y * s, y1 = (y + 1) * s;
      double wsum = 0;
      std::vector<double> acc(src.channels, 0.0);
      for (int sy = int(y0); sy < std::min(src.height, int(std::ceil(y1))); ++sy)
        for (int sx = int(x0); sx < std::min(src.width, int(std::ceil(x1))); ++sx) {
          const double w = (std::min(x1, sx + 1.0) - std::max(x0, double(sx))) *
                           (std::min(y1, sy + 1.0) - std::max(y0, double(sy)));
          if (w <= 0) continue;
          wsum += w;
          for (int c = 0; c < src.channels; ++c) acc[c] += w * src.at(sx, sy, c);
        }
      for (int c = 0; c < src.channels; ++c) out.at(x, y, c) = float(acc[c] / std::max(wsum, 1e-12));
    }
  return out;
}

// Query with its mask tinted red, for the contact sheet.
Image overlay(const Image& rgb, const Image& mask) {
  Image out = rgb;
  for (int y = 0; y < rgb.height; ++y)
    for (int x = 0; x < rgb.width; ++x)
      if (mask.at(x, y, 0) > 0) {
        out.at(x, y, 0) = 0.35f * out.at(x, y, 0) + 0.65f;
        out.at(x, y, 1) *= 0.35f;
        out.at(x, y, 2) *= 0.35f;
      }
  return out;
}

void paste(Image& sheet, const Image& tile, int col, int row, int side, int pad) {
  const int ox = pad + col * (side + pad), oy = pad + row * (side + pad);
  for (int y = 0; y < side; ++y)
    for (int x = 0; x < side; ++x)
      for (int c = 0; c < 3; ++c) sheet.at(ox + x, oy + y, c) = tile.at(x, y, c);
}

std::string hex_colour(Vec3 linear) {
  static const char* digits = "0123456789abcdef";
  std::string s = "#";
  for (int k = 0; k < 3; ++k) {
    const int v = int(std::lround(linear_to_srgb(linear[k]) * 255.0f));
    s += digits[v >> 4];
    s += digits[v & 15];
  }
  return s;
}

struct Job {
  int type = -1;  // index into kQueryTypes, -1 = reference view
  int index = 0;  // query n, or reference slot
};

// The folder is made beside `out` and renamed over it when complete.
fs::path check_out(const fs::path& requested) {
  fs::path out = fs::absolute(requested).lexically_normal();
  if (out.filename().empty()) out = out.parent_path();
  std::error_code ec;
  if (fs::exists(out, ec)) {
    if (!fs::is_directory(out, ec)) fail_file(out, "exists and is not a directory");
    if (!fs::is_empty(out, ec) && !fs::exists(out / kMarker, ec))
      fail_file(out, "exists, is not empty and is not an earlier synth output; refusing to replace it");
  }
  return out;
}

}  // namespace

const std::vector<std::string>& synth_rigs() {
  static const std::vector<std::string> rigs = {"sphere", "hemisphere"};
  return rigs;
}

const std::vector<std::string>& synth_shapes() { return shape_names(); }

const std::vector<std::string>& synth_presets() {
  static const std::vector<std::string> names = {"tiny", "madsim"};
  return names;
}

// Burrs copy their host's material (plan.cpp), so scaling the scene covers defects too.
static LegoObject with_specular_scaled(LegoObject object, float scale) {
  if (scale == 1.0f) return object;
  std::vector<Primitive> prims = object.scene.prims();
  for (Primitive& p : prims) p.specular *= scale;
  object.scene = Scene(std::move(prims));
  return object;
}

SynthSummary generate_object(const SynthOptions& options) {
  const auto start = std::chrono::steady_clock::now();
  const Resolved r = resolve(options);
  const fs::path out = check_out(options.out);
  const fs::path tmp = out.parent_path() / (out.filename().string() + ".synth-tmp-" + std::to_string(::getpid()));
  std::error_code ec;
  fs::remove_all(tmp, ec);
  // Earlier runs into `out` killed before their rename (only theirs: the parent is the user's).
  remove_stale_temporaries(out.parent_path(), /*recursive=*/false, out.filename().string() + ".synth-tmp-");
  fs::create_directories(tmp, ec);
  if (ec) fail_file(tmp, "cannot create folder (" + ec.message() + ")");

  SynthSummary summary;
  try {
    const LegoObject object = with_specular_scaled(build_object(options.seed, options.shape), options.specular);
    const int size = r.size;
    const Intrinsics K = intrinsics_for(size);
    const RigSpan span = rig_span(options.rig);
    const std::vector<int> rig = select_rig_views(r.views, span);
    const int views = int(rig.size()), nq = r.queries, ntypes = int(kQueryTypes.size());

    std::vector<Pose> ref_poses(views);
    for (int k = 0; k < views; ++k)
      ref_poses[k] = look_at(rig_centre(rig[k], object.rig_radius, span), Eigen::Vector3d::Zero());

    // Queries first (they may redraw), interleaving types; then references.
    std::vector<Job> jobs;
    for (int n = 0; n < nq; ++n)
      for (int t = 0; t < ntypes; ++t) jobs.push_back({t, n});
    for (int k = 0; k < views; ++k) jobs.push_back({-1, k});

    // Contact sheet slots: 8 references, 8 good queries, 4 (query, mask) pairs per defect type.
    constexpr int kCols = 8;
    const int side = std::min(size, 128);
    std::vector<int> sheet_refs;
    for (int k = 0; k < std::min(kCols, views); ++k) sheet_refs.push_back(k * views / std::min(kCols, views));
    std::vector<Image> ref_thumbs(views);
    std::vector<std::vector<Image>> query_thumbs(ntypes, std::vector<Image>(kCols));

    std::vector<std::vector<Pose>> query_poses(ntypes, std::vector<Pose>(nq));
    std::vector<std::vector<DefectRecord>> records(ntypes, std::vector<DefectRecord>(nq));

    std::atomic<int> next{0}, done{0};
    std::atomic<bool> failed{false};
    std::exception_ptr error;
    std::mutex mutex;
    const int total = int(jobs.size());

    auto work = [&]() {
      while (!failed) {
        const int j = next++;
        if (j >= total) return;
        try {
          const Job job = jobs[j];
          if (job.type < 0) {
            View view{K, ref_poses[job.index]};
            RenderOutput ro = render_view(object, view);
            write_png(tmp / "train" / "good" / (std::to_string(job.index) + ".png"), ro.rgb);
            if (std::find(sheet_refs.begin(), sheet_refs.end(), job.index) != sheet_refs.end())
              ref_thumbs[job.index] = thumbnail(ro.rgb, side);
          } else {
            const std::string& type = kQueryTypes[job.type];
            const bool good = type == "good";
            QueryPlan plan;
            RenderOutput ro;
            Image clean;
            double visibility = 0;
            bool accepted = false;
            // A defect must show in its image: of acceptable size, and different enough
            // from the same view without it (defect_visibility), whatever it sits on.
            for (int attempt = 0; attempt < kMaxAttempts && !accepted; ++attempt) {
              plan = draw_query(object, options.seed, type, job.index, attempt, size, span);
              ro = render_view(object, plan.view, good ? nullptr : &plan.defect);
              if (good) {
                accepted = true;
              } else if (defect_size_ok(ro.mask_pixels, size)) {
                clean = render_view(object, plan.view).rgb;
                visibility = mean_ciede2000(ro.rgb, clean, ro.mask);
                accepted = visibility >= kMinDefectVisibility;
              }
            }
            const std::string name = std::to_string(job.index);
            if (!accepted)
              fail_file(tmp / "test" / type / (name + ".png"),
                        "no visible defect of acceptable size after " + std::to_string(kMaxAttempts) + " draws");
            write_png(tmp / "test" / type / (name + ".png"), ro.rgb);
            if (options.clean_twins)
              write_png(tmp / "ground_truth" / "clean" / type / (name + ".png"), good ? ro.rgb : clean);
            if (!good) write_png(tmp / "ground_truth" / type / (name + "_mask.png"), ro.mask);
            query_poses[job.type][job.index] = plan.view.pose;
            records[job.type][job.index] = {"test/" + type + "/" + name + ".png", type,
                                            double(ro.mask_pixels) / (double(size) * size), plan.attempt + 1,
                                            visibility};
            if (good && job.index < kCols) query_thumbs[job.type][job.index] = thumbnail(ro.rgb, side);
            if (!good && job.index < kCols / 2) {
              query_thumbs[job.type][2 * job.index] = thumbnail(ro.rgb, side);
              query_thumbs[job.type][2 * job.index + 1] = thumbnail(overlay(ro.rgb, ro.mask), side);
            }
          }
          const int d = ++done;
          if (options.progress) {
            std::lock_guard<std::mutex> lock(mutex);
            options.progress(d, total);
          }
        } catch (...) {
          std::lock_guard<std::mutex> lock(mutex);
          if (!error) error = std::current_exception();
          failed = true;
        }
      }
    };
    int threads = options.threads > 0 ? options.threads : int(std::thread::hardware_concurrency());
    threads = std::clamp(threads, 1, std::max(1, total));
    std::vector<std::thread> pool;
    for (int i = 1; i < threads; ++i) pool.emplace_back(work);
    work();
    for (std::thread& t : pool) t.join();
    if (error) std::rethrow_exception(error);

    // Reference rig and true query poses.
    Transforms tf;
    tf.camera_angle_x = camera_angle_x();
    tf.width = size;
    tf.height = size;
    for (int k = 0; k < views; ++k)
      tf.frames.push_back({"train/good/" + std::to_string(k), blender_c2w_from_pose(ref_poses[k])});
    write_transforms(tmp / "transforms.json", tf);
    if (nq > 0) {
      Transforms qp = tf;
      qp.frames.clear();
      for (int t = 0; t < ntypes; ++t)
        for (int n = 0; n < nq; ++n)
          qp.frames.push_back({"test/" + kQueryTypes[t] + "/" + std::to_string(n) + ".png",
                               blender_c2w_from_pose(query_poses[t][n])});
      write_transforms(tmp / "ground_truth" / "query_poses.json", qp);
    }

    // Contact sheet: a row of references, a row of good queries, a row per defect type.
    constexpr int kPad = 4;
    const int rows = nq > 0 ? 1 + ntypes : 1;
    Image sheet(kPad + kCols * (side + kPad), kPad + rows * (side + kPad), 3, 0.82f);
    for (size_t i = 0; i < sheet_refs.size(); ++i) paste(sheet, ref_thumbs[sheet_refs[i]], int(i), 0, side, kPad);
    for (int t = 0; t < ntypes && nq > 0; ++t)
      for (int c = 0; c < kCols; ++c)
        if (!query_thumbs[t][c].empty()) paste(sheet, query_thumbs[t][c], c, 1 + t, side, kPad);
    write_png(tmp / "contact_sheet.png", sheet);

    // What was made, for people and tests (no timings: the file is part of the output).
    nlohmann::json meta;
    meta["generator"] = "splatpose synth";
    meta["seed"] = options.seed;
    meta["preset"] = options.preset;
    meta["size"] = size;
    meta["references"] = views;
    meta["queries_per_type"] = nq;
    meta["shape"] = object.shape;
    meta["specular"] = options.specular;
    meta["parts"] = object.parts.size();
    meta["rig"] = options.rig;
    meta["rig_radius"] = object.rig_radius;
    meta["colours"] = nlohmann::json::array();
    for (Vec3 c : object.palette) meta["colours"].push_back(hex_colour(c));
    meta["defects"] = nlohmann::json::array();
    for (int t = 0; t < ntypes; ++t)
      for (int n = 0; n < nq; ++n) {
        if (kQueryTypes[t] == "good") continue;
        const DefectRecord& d = records[t][n];
        meta["defects"].push_back({{"name", d.name},
                                   {"fraction", d.fraction},
                                   {"attempts", d.attempts},
                                   {"ciede2000", d.visibility}});
        summary.defects.push_back(d);
      }
    write_text_atomically(tmp / kMarker, meta.dump(2) + "\n");

    // Swap the finished folder in.
    if (fs::exists(out, ec)) {
      fs::remove_all(out, ec);
      if (ec) fail_file(out, "cannot replace the earlier output (" + ec.message() + ")");
    }
    fs::rename(tmp, out, ec);
    if (ec) fail_file(out, "cannot move the finished object into place (" + ec.message() + ")");

    summary.out = out;
    summary.contact_sheet = out / "contact_sheet.png";
    summary.references = views;
    summary.queries = nq * ntypes;
    summary.size = size;
    summary.shape = object.shape;
    summary.parts = int(object.parts.size());
    summary.colours = int(object.palette.size());
    summary.rig_radius = object.rig_radius;
  } catch (...) {
    fs::remove_all(tmp, ec);
    throw;
  }
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

}  // namespace splatpose::synth
