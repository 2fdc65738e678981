#include "scoring/metrics/report.hpp"

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"

namespace splatpose::metrics {
namespace {

std::string escape(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (const char c : s) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&#39;"; break;
      default: out += c;
    }
  }
  return out;
}

// A relative path as a URL: '/' separators, everything but unreserved characters percent-encoded
// (so the result is also safe inside an HTML attribute).
std::string url_of(const std::filesystem::path& p) {
  std::string out;
  for (const unsigned char c : p.generic_string()) {
    if (std::isalnum(c) || c == '-' || c == '.' || c == '_' || c == '~' || c == '/') {
      out += char(c);
    } else {
      char buf[4];
      std::snprintf(buf, sizeof buf, "%%%02X", c);
      out += buf;
    }
  }
  return out;
}

std::string fmt(const char* format, double v) {
  if (std::isnan(v)) return "n/a";
  char buf[64];
  std::snprintf(buf, sizeof buf, format, v);
  return buf;
}
std::string metric(double v) { return fmt("%.4f", v); }
std::string score(double v) { return fmt("%.5g", v); }

bool anomalous(const ReportImage& im, double threshold) { return !std::isnan(threshold) && im.score >= threshold; }

// One plot: the curve in a square-ish frame with ticks; x from 0 to x_max, y from 0 to 1.
// Vertices closer than a quarter pixel to the last drawn one are skipped (a pixel PRO curve
// has millions), so the SVG stays small whatever the input.
std::string svg_plot(const std::string& title, const Curve& c, double x_max, const std::string& x_label,
                     const std::string& y_label, bool diagonal) {
  constexpr double W = 360, H = 320, L = 48, R = 12, T = 28, B = 40;
  const double pw = W - L - R, ph = H - T - B;
  const auto sx = [&](double x) { return L + pw * x / x_max; };
  const auto sy = [&](double y) { return T + ph * (1.0 - y); };
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(2);
  s << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << W << "\" height=\"" << H << "\" viewBox=\"0 0 "
    << W << ' ' << H << "\" role=\"img\" aria-label=\"" << escape(title) << "\">\n";
  s << "<text x=\"" << W / 2 << "\" y=\"18\" text-anchor=\"middle\" font-weight=\"bold\">" << escape(title)
    << "</text>\n";
  for (int i = 0; i <= 5; ++i) {
    const double fx = x_max * i / 5.0, fy = i / 5.0;
    s << "<line x1=\"" << sx(fx) << "\" y1=\"" << T << "\" x2=\"" << sx(fx) << "\" y2=\"" << T + ph
      << "\" stroke=\"#ddd\"/>"
      << "<text x=\"" << sx(fx) << "\" y=\"" << T + ph + 14 << "\" text-anchor=\"middle\" font-size=\"11\">"
      << fmt("%.2f", fx) << "</text>\n";
    s << "<line x1=\"" << L << "\" y1=\"" << sy(fy) << "\" x2=\"" << L + pw << "\" y2=\"" << sy(fy)
      << "\" stroke=\"#ddd\"/>"
      << "<text x=\"" << L - 4 << "\" y=\"" << sy(fy) + 4 << "\" text-anchor=\"end\" font-size=\"11\">"
      << fmt("%.1f", fy) << "</text>\n";
  }
  s << "<rect x=\"" << L << "\" y=\"" << T << "\" width=\"" << pw << "\" height=\"" << ph
    << "\" fill=\"none\" stroke=\"#444\"/>\n";
  s << "<text x=\"" << L + pw / 2 << "\" y=\"" << H - 6 << "\" text-anchor=\"middle\" font-size=\"12\">"
    << escape(x_label) << "</text>\n";
  s << "<text x=\"12\" y=\"" << T + ph / 2 << "\" text-anchor=\"middle\" font-size=\"12\" transform=\"rotate(-90 12 "
    << T + ph / 2 << ")\">" << escape(y_label) << "</text>\n";
  if (diagonal)
    s << "<line x1=\"" << sx(0) << "\" y1=\"" << sy(0) << "\" x2=\"" << sx(x_max) << "\" y2=\"" << sy(x_max)
      << "\" stroke=\"#999\" stroke-dasharray=\"4 3\"/>\n";
  if (!c.x.empty()) {
    s << "<polyline class=\"curve\" fill=\"none\" stroke=\"#c0392b\" stroke-width=\"2\" points=\"";
    double lx = -1e9, ly = -1e9;
    for (std::size_t i = 0; i < c.x.size(); ++i) {
      const double px = sx(std::min(c.x[i], x_max)), py = sy(std::clamp(c.y[i], 0.0, 1.0));
      const bool last = i + 1 == c.x.size();
      if (!last && std::abs(px - lx) < 0.25 && std::abs(py - ly) < 0.25) continue;
      s << px << ',' << py << ' ';
      lx = px;
      ly = py;
    }
    s << "\"/>\n";
  }
  s << "</svg>\n";
  return s.str();
}

void check_curve(const std::filesystem::path& path, const char* name, const Curve& c) {
  if (c.x.size() != c.y.size())
    fail_file(path, std::string(name) + " curve has " + std::to_string(c.x.size()) + " x but " +
                        std::to_string(c.y.size()) + " y values");
  for (std::size_t i = 0; i < c.x.size(); ++i)
    if (!std::isfinite(c.x[i]) || !std::isfinite(c.y[i]))
      fail_file(path, std::string(name) + " curve vertex " + std::to_string(i) + " is not finite");
}

std::string image_cell(const std::filesystem::path& p, const std::string& alt) {
  if (p.empty()) return "<td class=\"none\">-</td>";
  return "<td><a href=\"" + url_of(p) + "\"><img src=\"" + url_of(p) + "\" alt=\"" + escape(alt) +
         "\" width=\"160\"></a></td>";
}

// Score histogram: good and defective images in 20 bins (over [0, 1] when every score is in
// it, as pred_score is, else over the scores' range), the threshold as a dashed line.
std::string svg_histogram(const std::vector<ReportImage>& images, double threshold, const char* label0 = "good",
                          const char* label1 = "defective") {
  constexpr double W = 360, H = 320, L = 48, R = 12, T = 28, B = 40;
  constexpr int kBins = 20;
  const double pw = W - L - R, ph = H - T - B;
  double lo = 0, hi = 1;
  for (const ReportImage& im : images)
    if (im.score < 0 || im.score > 1) {
      lo = std::numeric_limits<double>::infinity(), hi = -lo;
      for (const ReportImage& j : images) lo = std::min(lo, j.score), hi = std::max(hi, j.score);
      if (!std::isnan(threshold)) lo = std::min(lo, threshold), hi = std::max(hi, threshold);
      if (!(hi > lo)) hi = lo + 1;
      break;
    }
  std::array<std::array<int, kBins>, 2> count{};
  for (const ReportImage& im : images) {
    const int bin = std::clamp(int((im.score - lo) / (hi - lo) * kBins), 0, kBins - 1);
    ++count[im.label != 0][std::size_t(bin)];
  }
  int top = 1;
  for (const auto& c : count) top = std::max(top, *std::max_element(c.begin(), c.end()));
  const auto sx = [&](double v) { return L + pw * (v - lo) / (hi - lo); };
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(2);
  s << "<svg class=\"histogram\" xmlns=\"http://www.w3.org/2000/svg\" width=\"" << W << "\" height=\"" << H
    << "\" viewBox=\"0 0 " << W << ' ' << H << "\" role=\"img\" aria-label=\"score histogram\">\n"
    << "<text x=\"" << W / 2 << "\" y=\"18\" text-anchor=\"middle\" font-weight=\"bold\">Scores (" << label0
    << " <tspan fill=\"#27ae60\">&#9632;</tspan>, " << label1 << " <tspan fill=\"#c0392b\">&#9632;</tspan>)</text>\n";
  const double bw = pw / kBins;
  for (int k = 0; k < 2; ++k)
    for (int b = 0; b < kBins; ++b) {
      const int n = count[std::size_t(k)][std::size_t(b)];
      if (n == 0) continue;
      const double bh = ph * n / top;
      s << "<rect x=\"" << L + b * bw + k * bw / 2 << "\" y=\"" << T + ph - bh << "\" width=\"" << bw / 2
        << "\" height=\"" << bh << "\" fill=\"" << (k ? "#c0392b" : "#27ae60") << "\"><title>" << n << "</title></rect>\n";
    }
  for (int i = 0; i <= 5; ++i) {
    const double v = lo + (hi - lo) * i / 5.0;
    s << "<text x=\"" << sx(v) << "\" y=\"" << T + ph + 14 << "\" text-anchor=\"middle\" font-size=\"11\">"
      << fmt("%.3g", v) << "</text>\n";
  }
  s << "<text x=\"" << L - 4 << "\" y=\"" << T + 4 << "\" text-anchor=\"end\" font-size=\"11\">" << top
    << "</text>\n<rect x=\"" << L << "\" y=\"" << T << "\" width=\"" << pw << "\" height=\"" << ph
    << "\" fill=\"none\" stroke=\"#444\"/>\n";
  if (!std::isnan(threshold))
    s << "<line class=\"threshold\" x1=\"" << sx(threshold) << "\" y1=\"" << T << "\" x2=\"" << sx(threshold)
      << "\" y2=\"" << T + ph << "\" stroke=\"#000\" stroke-dasharray=\"5 3\"/>\n";
  s << "<text x=\"" << L + pw / 2 << "\" y=\"" << H - 6 << "\" text-anchor=\"middle\" font-size=\"12\">score"
    << (std::isnan(threshold) ? "" : " (dashed: threshold)") << "</text>\n</svg>\n";
  return s.str();
}

// The camera rig from above (x, y) and from the side (x, z), one scale for both so the
// shapes are true; references grey, queries coloured by pose status.
std::string svg_rig(const std::vector<ReportData::Camera>& cameras) {
  constexpr double W = 360, H = 220, M = 24, size = W / 2 - M;  // two square views side by side
  double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
  for (const auto& c : cameras)
    for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], c.centre[std::size_t(a)]), hi[a] = std::max(hi[a], c.centre[std::size_t(a)]);
  double span = 1e-9;
  for (int a = 0; a < 3; ++a) span = std::max(span, hi[a] - lo[a]);
  const auto colour = [](const std::string& kind) {
    return kind == "reference" ? "#999" : kind == "pnp" ? "#27ae60" : kind == "given" ? "#2c6fbb" : "#e67e22";
  };
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(1);
  s << "<svg class=\"rig\" xmlns=\"http://www.w3.org/2000/svg\" width=\"" << W << "\" height=\"" << H
    << "\" role=\"img\" aria-label=\"camera rig\">\n<text x=\"" << W / 2
    << "\" y=\"18\" text-anchor=\"middle\" font-weight=\"bold\">Cameras: references <tspan fill=\"#999\">&#9679;</tspan>, "
       "queries <tspan fill=\"#27ae60\">&#9679;</tspan> pnp <tspan fill=\"#e67e22\">&#9679;</tspan> fallback</text>\n";
  const char* names[2] = {"from above (x, y)", "from the side (x, z)"};
  for (int view = 0; view < 2; ++view) {
    const double ox = M / 2 + view * (W / 2), oy = 32;
    const int b = view == 0 ? 1 : 2;  // the second axis of this view
    s << "<rect x=\"" << ox << "\" y=\"" << oy << "\" width=\"" << size << "\" height=\"" << size
      << "\" fill=\"none\" stroke=\"#ccc\"/><text x=\"" << ox + size / 2 << "\" y=\"" << oy + size + 16
      << "\" text-anchor=\"middle\" font-size=\"11\">" << names[view] << "</text>\n";
    const double cx = (lo[0] + hi[0]) / 2, cb = (lo[b] + hi[b]) / 2;
    for (const auto& c : cameras) {
      const double px = ox + size / 2 + (c.centre[0] - cx) / span * size;
      const double py = oy + size / 2 - (c.centre[std::size_t(b)] - cb) / span * size;
      s << "<circle cx=\"" << px << "\" cy=\"" << py << "\" r=\"" << (c.kind == "reference" ? 2 : 3) << "\" fill=\""
        << colour(c.kind) << "\"/>";
    }
    s << "\n";
  }
  s << "</svg>\n";
  return s.str();
}

// A report's image: relative to the report's folder and present there (write the images first).
void check_image(const std::filesystem::path& report, const std::filesystem::path& image, const std::string& of) {
  if (image.empty()) return;
  if (image.is_absolute())
    fail_file(report, "image path " + image.string() + " is absolute; the report needs paths relative to its folder");
  if (!std::filesystem::is_regular_file(report.parent_path() / image))
    fail_file(report, "image " + image.string() + " (of " + of + ") does not exist beside the report");
}

// The page up to <body> and its <h1>: one look for every report; `css` adds the page's own rules.
std::string page_head(const std::string& title, const char* css) {
  return "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>" + escape(title) +
         "</title>\n<style>\n"
         "body{font-family:sans-serif;margin:1.5em;color:#222}table{border-collapse:collapse;margin:.5em 0}"
         "td,th{border:1px solid #ccc;padding:4px 8px;text-align:left;vertical-align:top}"
         "th{background:#f3f3f3}td.num{text-align:right;font-variant-numeric:tabular-nums}" +
         std::string(css) + "\n</style>\n</head>\n<body>\n<h1>" + escape(title) + "</h1>\n";
}

std::string worst_table(const std::vector<const ReportImage*>& rows, double threshold) {
  if (rows.empty()) return "<p>none</p>\n";
  std::ostringstream s;
  s << "<table class=\"worst\"><tr><th>image</th><th>score</th><th>query</th><th>render</th><th>heat map</th>"
       "<th>overlay</th></tr>\n";
  for (const ReportImage* im : rows) {
    const bool wrong = std::isnan(threshold) ? false : (anomalous(*im, threshold) != (im->label != 0));
    s << "<tr><td>" << escape(im->name) << "<br><small>" << escape(im->type) << "</small></td><td"
      << (wrong ? " class=\"wrong\"" : "") << '>' << score(im->score)
      << (std::isnan(threshold) ? "" : wrong ? "<br><small>misclassified</small>" : "<br><small>correct</small>")
      << "</td>";
    if (!im->panel_png.empty())
      s << "<td colspan=\"4\"><a href=\"" << url_of(im->panel_png) << "\"><img src=\"" << url_of(im->panel_png)
        << "\" alt=\"panel\" width=\"680\"></a></td>";
    else
      s << image_cell(im->query_png, "query") << image_cell(im->render_png, "render")
        << image_cell(im->heatmap_png, "heat map") << image_cell(im->overlay_png, "overlay");
    s << "</tr>\n";
  }
  s << "</table>\n";
  return s.str();
}

}  // namespace

void write_report_html(const std::filesystem::path& path, const ReportData& data) {
  check_curve(path, "ROC", data.roc);
  check_curve(path, "PRO", data.pro);
  for (const ReportImage& im : data.images)
    for (const auto* p : {&im.query_png, &im.render_png, &im.heatmap_png, &im.overlay_png, &im.panel_png})
      check_image(path, *p, im.name);

  std::vector<const ReportImage*> good, defective;
  for (const ReportImage& im : data.images) (im.label != 0 ? defective : good).push_back(&im);
  const auto rank = [](const ReportImage* im) { return std::isnan(im->raw) ? im->score : im->raw; };
  const auto by_score = [&](const ReportImage* a, const ReportImage* b) { return rank(a) < rank(b); };
  std::stable_sort(good.begin(), good.end(), [&](auto* a, auto* b) { return by_score(b, a); });
  std::stable_sort(defective.begin(), defective.end(), by_score);
  const std::size_t k = std::size_t(std::max(0, data.worst_count));
  const std::vector<const ReportImage*> worst_fp(good.begin(), good.begin() + std::min(k, good.size()));
  const std::vector<const ReportImage*> worst_fn(defective.begin(), defective.begin() + std::min(k, defective.size()));
  std::size_t fp = 0, fn = 0;
  for (auto* im : good) fp += anomalous(*im, data.threshold);
  for (auto* im : defective) fn += !anomalous(*im, data.threshold);

  std::map<std::string, std::size_t> type_count;
  for (const ReportImage& im : data.images) ++type_count[im.type];

  std::ostringstream h;
  const std::string title = "splatpose report: " + data.object;
  h << page_head(title,
                 "td.wrong{color:#c0392b;font-weight:bold}td.none{color:#999;text-align:center}"
                 ".plots svg{margin-right:1.5em;font-family:sans-serif}");
  h << "<p>" << data.images.size() << " test images: " << good.size() << " good, " << defective.size()
    << " defective.";
  if (std::isnan(data.threshold)) {
    h << " No threshold.";
  } else {
    h << " Threshold " << score(data.threshold) << " (score &ge; threshold = anomalous): " << fp << " of "
      << good.size() << " good images flagged (false positives), " << fn << " of " << defective.size()
      << " defective images missed (false negatives).";
  }
  h << "</p>\n";

  h << "<h2>Metrics</h2>\n<table class=\"metrics\"><tr><th>set</th><th>images</th><th>image AUROC</th>"
       "<th>pixel AUROC</th><th>AUPRO</th></tr>\n";
  h << "<tr><td>all</td><td class=\"num\">" << data.images.size() << "</td><td class=\"num\">"
    << metric(data.image_auroc) << "</td><td class=\"num\">" << metric(data.pixel_auroc)
    << "</td><td class=\"num\">" << metric(data.aupro) << "</td></tr>\n";
  for (const auto& [type, m] : data.per_type) {
    const auto n = type_count.find(type);
    h << "<tr><td>" << escape(type) << " + good</td><td class=\"num\">" << (n == type_count.end() ? 0 : n->second)
      << " + " << good.size() << "</td><td class=\"num\">" << metric(m[0]) << "</td><td class=\"num\">" << metric(m[1])
      << "</td><td class=\"num\">" << metric(m[2]) << "</td></tr>\n";
  }
  h << "</table>\n<p><small>Each defect type is scored together with all good images. AUPRO integrates "
       "per-region overlap up to FPR "
    << fmt("%.2f", data.pro.x.empty() ? 0.3 : data.pro.x.back()) << ", divided by that limit.</small></p>\n";

  const double pro_limit = data.pro.x.empty() ? 0.3 : std::max(data.pro.x.back(), 1e-9);
  h << "<h2>Curves</h2>\n<div class=\"plots\">\n"
    << svg_plot("ROC (image AUROC " + metric(data.image_auroc) + ")", data.roc, 1.0, "false-positive rate",
                "true-positive rate", true)
    << svg_plot("PRO (AUPRO " + metric(data.aupro) + ")", data.pro, pro_limit, "false-positive rate (pixels)",
                "per-region overlap", false)
    << svg_histogram(data.images, data.threshold) << (data.cameras.empty() ? "" : svg_rig(data.cameras)) << "</div>\n";

  h << "<h2>Worst false positives</h2>\n<p>The highest-scored good images.</p>\n"
    << worst_table(worst_fp, data.threshold);
  h << "<h2>Worst false negatives</h2>\n<p>The lowest-scored defective images.</p>\n"
    << worst_table(worst_fn, data.threshold);

  h << "<h2>All images</h2>\n<details><summary>" << data.images.size()
    << " images</summary>\n<table class=\"all\"><tr><th>image</th><th>type</th><th>score</th><th>label</th>"
       "<th>predicted</th></tr>\n";
  for (const ReportImage& im : data.images) {
    h << "<tr><td>" << escape(im.name) << "</td><td>" << escape(im.type) << "</td><td class=\"num\">"
      << score(im.score) << "</td><td>" << (im.label ? "defective" : "good") << "</td><td>"
      << (std::isnan(data.threshold) ? "-" : anomalous(im, data.threshold) ? "defective" : "good") << "</td></tr>\n";
  }
  h << "</table>\n</details>\n</body>\n</html>\n";
  write_text_atomically(path, h.str());
}

void write_series_svg(const std::filesystem::path& path, const std::string& title, const std::string& x_label,
                      const std::vector<double>& x, const std::vector<Series>& series) {
  if (x.empty()) fail_file(path, "no points to plot");
  for (const Series& s : series)
    if (s.y.size() != x.size())
      fail_file(path, s.name + " has " + std::to_string(s.y.size()) + " values for " + std::to_string(x.size()) + " x");
  constexpr double W = 360, H = 260, L = 56, R = 12, T = 28, B = 40;
  const double pw = W - L - R, ph = H - T - B;
  const auto [x_lo_it, x_hi_it] = std::minmax_element(x.begin(), x.end());
  const double x_lo = *x_lo_it, x_hi = *x_hi_it > *x_lo_it ? *x_hi_it : *x_lo_it + 1;
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(2);
  const double total_w = W * double(std::max<std::size_t>(1, series.size()));
  s << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << total_w << "\" height=\"" << H + 20
    << "\" font-family=\"sans-serif\">\n<text x=\"" << total_w / 2 << "\" y=\"16\" text-anchor=\"middle\" "
    << "font-weight=\"bold\">" << escape(title) << "</text>\n";
  for (std::size_t k = 0; k < series.size(); ++k) {
    const std::vector<double>& y = series[k].y;
    double y_lo = std::numeric_limits<double>::infinity(), y_hi = -y_lo;
    for (double v : y)
      if (std::isfinite(v)) y_lo = std::min(y_lo, v), y_hi = std::max(y_hi, v);
    if (!std::isfinite(y_lo)) y_lo = 0, y_hi = 1;
    if (!(y_hi > y_lo)) y_hi = y_lo + 1;
    const double ox = W * double(k), oy = 20;
    const auto sx = [&](double v) { return ox + L + pw * (v - x_lo) / (x_hi - x_lo); };
    const auto sy = [&](double v) { return oy + T + ph * (1.0 - (v - y_lo) / (y_hi - y_lo)); };
    s << "<g class=\"series\"><text x=\"" << ox + L + pw / 2 << "\" y=\"" << oy + 18 << "\" text-anchor=\"middle\">"
      << escape(series[k].name) << "</text>\n<rect x=\"" << ox + L << "\" y=\"" << oy + T << "\" width=\"" << pw
      << "\" height=\"" << ph << "\" fill=\"none\" stroke=\"#444\"/>\n";
    for (int i = 0; i <= 4; ++i) {
      const double xv = x_lo + (x_hi - x_lo) * i / 4.0, yv = y_lo + (y_hi - y_lo) * i / 4.0;
      s << "<text x=\"" << sx(xv) << "\" y=\"" << oy + T + ph + 14 << "\" text-anchor=\"middle\" font-size=\"11\">"
        << fmt("%.0f", xv) << "</text><text x=\"" << ox + L - 4 << "\" y=\"" << sy(yv) + 4
        << "\" text-anchor=\"end\" font-size=\"11\">" << fmt("%.3g", yv) << "</text>\n";
    }
    s << "<text x=\"" << ox + L + pw / 2 << "\" y=\"" << oy + H - 6 << "\" text-anchor=\"middle\" font-size=\"12\">"
      << escape(x_label) << "</text>\n<polyline fill=\"none\" stroke=\"#2c6fbb\" stroke-width=\"1.5\" points=\"";
    for (std::size_t i = 0; i < x.size(); ++i)
      if (std::isfinite(y[i])) s << sx(x[i]) << ',' << sy(y[i]) << ' ';
    s << "\"/></g>\n";
  }
  s << "</svg>\n";
  write_text_atomically(path, s.str());
}

void write_batch_report_html(const std::filesystem::path& path, const BatchReport& data) {
  for (const BatchImage& im : data.images) check_image(path, im.panel_png, im.name);
  std::vector<const BatchImage*> order;
  std::vector<ReportImage> scored;  // for the histogram: label 1 = flagged
  std::size_t flagged = 0, failed = 0;
  for (const BatchImage& im : data.images) {
    order.push_back(&im);
    if (!im.score) {
      ++failed;
      continue;
    }
    const bool anomalous = im.anomalous.value_or(false);
    flagged += anomalous;
    ReportImage r;
    r.score = *im.score;
    r.label = anomalous ? 1 : 0;
    scored.push_back(r);
  }
  // Highest score first; images that could not be scored last, in input order.
  std::stable_sort(order.begin(), order.end(), [](const BatchImage* a, const BatchImage* b) {
    if (a->score.has_value() != b->score.has_value()) return a->score.has_value();
    const auto rank = [](const BatchImage* im) { return std::isnan(im->raw) ? *im->score : im->raw; };
    return a->score && rank(a) > rank(b);
  });
  std::ostringstream h;
  const std::string title = "splatpose detect: " + data.model;
  h << page_head(title, "td.flag{color:#c0392b;font-weight:bold}") << "<p>" << data.images.size() << " images: " << flagged << " anomalous, "
    << scored.size() - flagged << " good, " << failed << " not scored.";
  if (std::isnan(data.threshold))
    h << " No threshold: no verdicts.";
  else
    h << " Threshold " << score(data.threshold) << " (score &ge; threshold = anomalous).";
  h << "</p>\n";
  if (!scored.empty()) h << svg_histogram(scored, data.threshold, "good", "anomalous");
  h << "<h2>Images, highest score first</h2>\n<table><tr><th>image</th><th>score</th><th>verdict</th><th>panel</th></tr>\n";
  for (const BatchImage* im : order) {
    h << "<tr><td>" << escape(im->name) << "</td>";
    if (!im->score) {
      h << "<td>-</td><td class=\"flag\">not scored: " << escape(im->error) << "</td><td></td></tr>\n";
      continue;
    }
    const bool anomalous = im->anomalous.value_or(false);
    const char* verdict = !im->anomalous ? "-" : anomalous ? "anomalous" : "good";
    h << "<td class=\"num\">" << score(*im->score) << "</td><td" << (anomalous ? " class=\"flag\"" : "") << ">"
      << verdict << "</td><td>";
    if (!im->panel_png.empty())
      h << "<a href=\"" << url_of(im->panel_png) << "\"><img src=\"" << url_of(im->panel_png) << "\" alt=\"panel\" width=\""
        << (anomalous ? 680 : 340) << "\"></a>";
    h << "</td></tr>\n";
  }
  h << "</table>\n</body>\n</html>\n";
  write_text_atomically(path, h.str());
}

}  // namespace splatpose::metrics
