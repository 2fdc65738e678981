// The HTML report: written atomically, holds the numbers and the SVG curves, and every image
// it refers to exists beside it; bad image paths are errors that leave nothing behind.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <sstream>

#include "engine/core/error.hpp"
#include "engine/dataset/image.hpp"
#include "scoring/metrics/report.hpp"
#include "testkit/testkit.hpp"

using namespace splatpose;
using namespace splatpose::metrics;
namespace fs = std::filesystem;

namespace {

std::string slurp(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

// The values of attribute `name` of every element that starts with `tag` (no std::regex: its
// recursion overflows the stack on a long points list under ASan).
std::vector<std::string> attributes(const std::string& html, const std::string& tag, const std::string& name) {
  std::vector<std::string> out;
  for (std::size_t at = html.find(tag); at != std::string::npos; at = html.find(tag, at + 1)) {
    const std::size_t end = html.find('>', at);
    const std::size_t a = html.find(" " + name + "=\"", at);
    if (a == std::string::npos || a > end) continue;
    const std::size_t v = a + name.size() + 3;
    out.push_back(html.substr(v, html.find('"', v) - v));
  }
  return out;
}

// A report folder with four PNGs per image under maps/<stem>_*.png.
ReportData make_report(const fs::path& dir) {
  ReportData d;
  d.object = "brick <01> & co";
  const std::vector<double> scores{0.10, 0.70, 0.30, 0.95, 0.55};
  const std::vector<int> labels{0, 0, 1, 1, 1};
  const std::vector<std::string> types{"good", "good", "Burrs", "Burrs", "Missing"};
  for (std::size_t i = 0; i < scores.size(); ++i) {
    ReportImage im;
    im.name = "test/" + types[i] + "/" + std::to_string(i) + ".png";
    im.type = types[i];
    im.score = scores[i];
    im.label = labels[i];
    const std::string stem = "maps/" + types[i] + " " + std::to_string(i);  // a space: URL-encoded
    im.query_png = stem + "_query.png";
    im.render_png = stem + "_render.png";
    im.heatmap_png = stem + "_heat.png";
    im.overlay_png = i == 4 ? fs::path() : fs::path(stem + "_overlay.png");  // one image without overlay
    for (const auto* p : {&im.query_png, &im.render_png, &im.heatmap_png, &im.overlay_png})
      if (!p->empty()) write_png(dir / *p, Image(4, 4, 3, 0.5f));
    d.images.push_back(im);
  }
  d.roc = roc_curve(scores, labels);
  d.image_auroc = roc_auc(scores, labels);  // 4 of 6 pairs
  d.pixel_auroc = 0.98771;
  d.aupro = 0.91234;
  // A PRO curve with many vertices, as pixel curves have.
  for (int i = 0; i <= 100000; ++i) d.pro.x.push_back(0.3 * i / 100000.0), d.pro.y.push_back(std::sqrt(i / 100000.0));
  d.per_type["Burrs"] = {1.0, 0.99111, 0.95222};
  d.per_type["Missing"] = {0.5, 0.97333, std::nan("")};
  d.threshold = 0.6;
  d.worst_count = 2;
  return d;
}

TEST(MetricsReport, HoldsNumbersCurvesAndExistingImages) {
  const fs::path dir = testkit::temp_dir("metrics_report");
  const ReportData d = make_report(dir);
  const fs::path out = dir / "report.html";
  write_report_html(out, d);
  const std::string html = slurp(out);

  EXPECT_EQ(html.rfind("<!DOCTYPE html>", 0), 0u);
  EXPECT_NE(html.find("</html>"), std::string::npos);
  EXPECT_NE(html.find("brick &lt;01&gt; &amp; co"), std::string::npos);  // escaped
  EXPECT_EQ(html.find("<01>"), std::string::npos);
  for (const char* number : {"0.6667", "0.9877", "0.9123", "0.9911", "0.9522", "0.9733", "n/a"})
    EXPECT_NE(html.find(number), std::string::npos) << number;
  EXPECT_NE(html.find("<td>Burrs + good</td><td class=\"num\">2 + 2</td>"), std::string::npos);
  EXPECT_NE(html.find("<td>Missing + good</td><td class=\"num\">1 + 2</td>"), std::string::npos);
  // 1 of 2 good images above 0.6; 2 of 3 defective ones below it.
  EXPECT_NE(html.find("1 of 2 good images flagged"), std::string::npos);
  EXPECT_NE(html.find("2 of 3 defective images missed"), std::string::npos);

  // Three inline SVG plots (ROC, PRO, histogram); the 100001-vertex PRO curve is thinned to
  // a drawable size.
  std::size_t svgs = 0;
  for (std::size_t at = html.find("<svg"); at != std::string::npos; at = html.find("<svg", at + 1)) ++svgs;
  EXPECT_EQ(svgs, 3u);
  // The histogram: scores in [0, 1], so 20 bins over it: 0.10, 0.70 good; 0.30, 0.55, 0.95
  // defective, one bar each; the threshold 0.6 at x = 48 + 300 x 0.6.
  const std::size_t hist = html.find("<svg class=\"histogram\"");
  ASSERT_NE(hist, std::string::npos);
  const std::string h = html.substr(hist, html.find("</svg>", hist) - hist);
  EXPECT_EQ(attributes(h, "<rect", "fill").size(), 6u) << h;  // 5 bars and the frame
  EXPECT_NE(h.find("<line class=\"threshold\" x1=\"228.00\""), std::string::npos) << h;
  EXPECT_NE(h.find("x=\"78.00\" y=\"28.00\" width=\"7.50\" height=\"252.00\" fill=\"#27ae60\""), std::string::npos)
      << "0.10 is bin 2 (x 48 + 2 x 15), good, the tallest bar (1 of 1) " << h;
  std::vector<std::size_t> point_counts;
  for (const std::string& pts : attributes(html, "<polyline class=\"curve\"", "points"))
    point_counts.push_back(std::count(pts.begin(), pts.end(), ','));
  ASSERT_EQ(point_counts.size(), 2u);
  EXPECT_EQ(point_counts[0], d.roc.x.size());  // ROC: few vertices, all drawn
  EXPECT_GT(point_counts[1], 100u);
  EXPECT_LT(point_counts[1], 3000u);

  // Worst false positive = the highest-scored good image (0.70) before the other good one;
  // worst false negative = the lowest-scored defective image (0.30).
  const auto fp_at = html.find("Worst false positives"), fn_at = html.find("Worst false negatives");
  ASSERT_NE(fp_at, std::string::npos);
  ASSERT_NE(fn_at, std::string::npos);
  const std::string fp_part = html.substr(fp_at, fn_at - fp_at);
  EXPECT_LT(fp_part.find("test/good/1.png"), fp_part.find("test/good/0.png"));
  const std::string fn_part = html.substr(fn_at, html.find("All images") - fn_at);
  EXPECT_LT(fn_part.find("test/Burrs/2.png"), fn_part.find("test/Missing/4.png"));
  EXPECT_EQ(fn_part.find("test/Burrs/3.png"), std::string::npos);  // only worst_count = 2 shown

  // Every referenced image exists in the report's folder.
  std::size_t images = 0;
  for (const std::string& url : attributes(html, "<img", "src")) {
    std::string path;
    for (std::size_t i = 0; i < url.size(); ++i) {  // undo the percent-encoding
      if (url[i] == '%' && i + 2 < url.size()) {
        path += char(std::stoi(url.substr(i + 1, 2), nullptr, 16));
        i += 2;
      } else {
        path += url[i];
      }
    }
    EXPECT_TRUE(fs::is_regular_file(dir / path)) << path;
    ++images;
  }
  EXPECT_EQ(images, 4u * 4u - 1u);  // 2 FP rows + 2 FN rows, one without overlay
  EXPECT_NE(html.find("%20"), std::string::npos);
  EXPECT_NE(html.find("class=\"none\">-</td>"), std::string::npos);
  // Nothing but the report and the images in the folder (no temporary left behind).
  for (const auto& f : testkit::list_files(dir)) EXPECT_TRUE(f == "report.html" || f.rfind("maps/", 0) == 0) << f;
}

// A worst case with a panel shows the panel alone; a panel that is not there is an error.
TEST(MetricsReport, WorstCasesShowTheirPanel) {
  const fs::path dir = testkit::temp_dir("metrics_report_panel");
  ReportData d = make_report(dir);
  d.images[2].panel_png = "panels/Burrs 2.png";  // the worst false negative (0.30)
  EXPECT_THROW(write_report_html(dir / "report.html", d), Error);
  write_png(dir / d.images[2].panel_png, Image(8, 4, 3, 0.5f));
  write_report_html(dir / "report.html", d);
  const std::string html = slurp(dir / "report.html");
  const auto fn_at = html.find("Worst false negatives");
  const std::string fn_part = html.substr(fn_at, html.find("All images") - fn_at);
  EXPECT_NE(fn_part.find("<td colspan=\"4\"><a href=\"panels/Burrs%202.png\">"), std::string::npos) << fn_part;
  EXPECT_EQ(fn_part.find("Burrs%202_query.png"), std::string::npos) << "the panel replaces the four images";
  EXPECT_NE(fn_part.find("Missing%204_query.png"), std::string::npos) << "a case without a panel keeps them";
}

TEST(MetricsReport, BadImagePathsAreErrorsAndWriteNothing) {
  const fs::path dir = testkit::temp_dir("metrics_report_bad");
  ReportData d = make_report(dir);
  d.images[1].heatmap_png = "maps/missing.png";
  const fs::path out = dir / "report.html";
  try {
    write_report_html(out, d);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("report.html: image maps/missing.png (of test/good/1.png) does not exist"),
              std::string::npos)
        << e.what();
  }
  d.images[1].heatmap_png = dir / "maps/good 1_heat.png";  // absolute
  EXPECT_THROW(write_report_html(out, d), Error);
  d.images[1].heatmap_png = "maps/good 1_heat.png";
  d.pro.y.pop_back();
  EXPECT_THROW(write_report_html(out, d), Error);
  EXPECT_FALSE(fs::exists(out));
}

}  // namespace

// Coordinates by hand: panel 360 x 260, plot from x 56 (width 292), y 48 (height 192); x
// 0..10 and y 1..3 span it corner to corner. A series of another length is an error.
TEST(MetricsReport, SeriesSvgScalesEachPanelToItsData) {
  const fs::path dir = testkit::temp_dir("series_svg");
  write_series_svg(dir / "c.svg", "t <1>", "iteration", {0, 10}, {{"loss", {1, 3}}, {"psnr", {20, 20}}});
  const std::string svg = slurp(dir / "c.svg");
  EXPECT_NE(svg.find("points=\"56.00,240.00 348.00,48.00 \""), std::string::npos) << svg;
  // A flat series spans y_lo .. y_lo + 1: both points on the bottom edge, in the second panel.
  EXPECT_NE(svg.find("points=\"416.00,240.00 708.00,240.00 \""), std::string::npos) << svg;
  EXPECT_NE(svg.find("t &lt;1&gt;"), std::string::npos);
  EXPECT_THROW(write_series_svg(dir / "d.svg", "t", "x", {0, 1, 2}, {{"loss", {1, 2}}}), Error);
  EXPECT_FALSE(fs::exists(dir / "d.svg"));
}

// detect --report: images by score, highest first, then those not scored; the verdicts and
// the panel of each; a missing panel is an error naming it.
TEST(MetricsReport, BatchReportOrdersByScore) {
  const fs::path dir = testkit::temp_dir("batch_report");
  write_png(dir / "panels" / "a.png", Image(8, 4, 3, 0.5f));
  BatchReport r{"MODEL", 0.5, {}};
  r.images.push_back({"low.png", 0.2, false, "", "panels/a.png"});
  r.images.push_back({"bad.png", std::nullopt, std::nullopt, "bad.png: not a PNG", ""});
  r.images.push_back({"high.png", 0.9, true, "", "panels/a.png"});
  // Clamped scores tie at 1: the raw score ranks them.
  r.images.push_back({"top-b.png", 1.0, true, "", "panels/a.png", 5.0});
  r.images.push_back({"top-a.png", 1.0, true, "", "panels/a.png", 9.0});
  write_batch_report_html(dir / "report.html", r);
  const std::string html = slurp(dir / "report.html");
  EXPECT_NE(html.find("5 images: 3 anomalous, 1 good, 1 not scored."), std::string::npos) << html;
  EXPECT_LT(html.find("top-a.png"), html.find("top-b.png"));
  EXPECT_LT(html.find("top-b.png"), html.find("high.png"));
  EXPECT_LT(html.find("high.png"), html.find("low.png"));
  EXPECT_LT(html.find("low.png"), html.find("bad.png"));
  EXPECT_NE(html.find("not scored: bad.png: not a PNG"), std::string::npos);
  EXPECT_NE(html.find("<svg class=\"histogram\""), std::string::npos);
  r.images[0].panel_png = "panels/missing.png";
  EXPECT_THROW(write_batch_report_html(dir / "report2.html", r), Error);
  EXPECT_FALSE(fs::exists(dir / "report2.html"));
}

// The rig: centres by hand. x 0..1, y 0..0.5, z 0..1: span 1, views 156 px at x 12 and 192,
// y 32; from above the centre (0.5, 0.25) is at (90, 110).
TEST(MetricsReport, RigShowsReferencesAndLocalisedQueries) {
  const fs::path dir = testkit::temp_dir("metrics_report_rig");
  ReportData d = make_report(dir);
  d.cameras = {{{0, 0, 0}, "reference"}, {{1, 0, 1}, "reference"}, {{0.5, 0.5, 0.5}, "pnp"}};
  write_report_html(dir / "report.html", d);
  const std::string html = slurp(dir / "report.html");
  const std::size_t rig = html.find("<svg class=\"rig\"");
  ASSERT_NE(rig, std::string::npos);
  const std::string svg = html.substr(rig, html.find("</svg>", rig) - rig);
  EXPECT_EQ(attributes(svg, "<circle", "cx").size(), 6u);  // three cameras in each view
  EXPECT_NE(svg.find("cx=\"12.0\" cy=\"149.0\" r=\"2\" fill=\"#999\""), std::string::npos) << svg;
  EXPECT_NE(svg.find("cx=\"90.0\" cy=\"71.0\" r=\"3\" fill=\"#27ae60\""), std::string::npos) << svg;
  // From the side (x, z): the reference at (1, 1) is the top right corner of the second view.
  EXPECT_NE(svg.find("cx=\"348.0\" cy=\"32.0\""), std::string::npos) << svg;
}
