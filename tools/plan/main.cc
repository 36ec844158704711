// rtls-plan --site FILE --add N [--target-cep95 M] [--height H] [--out FILE]
// Proposes up to N anchors (tools/plan/planner.h), prints each zone's predicted accuracy before
// and after, and writes the site file with the proposed anchors (default: planned-site.json).
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>

#include "core/site.h"
#include "tools/plan/planner.h"

namespace {

int Usage(const char* why) {
  std::fprintf(
      stderr,
      "rtls-plan: %s\nusage: rtls-plan --site FILE --add N [--target-cep95 M] [--height H] "
      "[--max-links K] [--out FILE]\n",
      why);
  return 2;
}

bool Number(const char* text, double* out) {
  char* end = nullptr;
  *out = std::strtod(text, &end);
  return end != text && *end == '\0';
}

}  // namespace

int main(int argc, char** argv) {
  std::string site_path, out_path = "planned-site.json";
  rtls::plan::PlanOptions options;
  bool have_add = false;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    const bool has_value = i + 1 < argc;
    double v = 0.0;
    if (arg == "--site" && has_value) {
      site_path = argv[++i];
    } else if (arg == "--out" && has_value) {
      out_path = argv[++i];
    } else if (arg == "--add" && has_value) {
      if (!Number(argv[++i], &v) || v < 0 || v != static_cast<int>(v))
        return Usage("--add: expected a count >= 0");
      options.add = static_cast<int>(v);
      have_add = true;
    } else if (arg == "--target-cep95" && has_value) {
      if (!Number(argv[++i], &v) || !(v > 0)) return Usage("--target-cep95: expected metres > 0");
      options.target_cep95 = v;
    } else if (arg == "--height" && has_value) {
      if (!Number(argv[++i], &v) || !(v > 0)) return Usage("--height: expected metres > 0");
      options.mount_height = v;
    } else if (arg == "--max-links" && has_value) {
      if (!Number(argv[++i], &v) || v < 0) return Usage("--max-links: expected a count >= 0");
      options.prediction.max_links = static_cast<int>(v);
    } else {
      return Usage(("unknown or incomplete argument " + arg).c_str());
    }
  }
  if (site_path.empty()) return Usage("--site: a site file is required");
  if (!have_add) return Usage("--add: how many anchors to propose at most");
  std::ifstream in(site_path);
  if (!in) return Usage(("--site " + site_path + ": cannot open").c_str());
  std::stringstream text;
  text << in.rdbuf();
  rtls::core::Site site;
  if (const rtls::core::Status s = rtls::core::ParseSite(text.str(), &site); !s.ok()) {
    std::fprintf(stderr, "rtls-plan: %s: %s\n", site_path.c_str(), s.message().c_str());
    return 1;
  }
  const auto t0 = std::chrono::steady_clock::now();
  rtls::plan::PlanResult result;
  if (const rtls::core::Status s = rtls::plan::PlanAnchors(site, options, &result); !s.ok()) {
    std::fprintf(stderr, "rtls-plan: %s\n", s.message().c_str());
    return 1;
  }
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf(
      "site %s: %zu anchors, %zu candidate mounting points; proposed %zu anchors in %.1f s\n",
      site.name.c_str(), site.anchors.size(), result.candidates.size(), result.added.size(), secs);
  for (std::size_t i = 0; i < result.added.size(); ++i) {
    const auto& a = result.added[i];
    std::printf("  + %s at (%.1f, %.1f, %.1f)  %s\n", a.id.c_str(), a.pos.x(), a.pos.y(), a.pos.z(),
                result.added_where[i].c_str());
  }
  std::printf("%-8s %12s %10s %12s %10s\n", "zone", "cep95 before", "covered", "cep95 after",
              "covered");
  for (std::size_t z = 0; z < result.before.size(); ++z) {
    const auto& b = result.before[z];
    const auto& a = result.after[z];
    std::printf("%-8s %10.3f m %9.0f %% %10.3f m %9.0f %%\n", b.id.c_str(), b.cep95,
                100.0 * b.coverage, a.cep95, 100.0 * a.coverage);
  }
  std::ofstream out(out_path);
  out << rtls::core::SiteToJson(result.site, 2) << "\n";
  if (!out) {
    std::fprintf(stderr, "rtls-plan: --out %s: cannot write\n", out_path.c_str());
    return 1;
  }
  std::printf("wrote %s\n", out_path.c_str());
  return 0;
}
