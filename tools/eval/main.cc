// rtls-eval: rebuilds both papers' experiments in simulation and writes each table as Markdown
// (all in one file) and CSV.
//   rtls-eval [--out DIR] [--seed N] [--quick] [--config-dir DIR]
//   rtls-eval --real DATA_DIR [--out DIR]: the public recordings instead (tools/eval/real.h),
//   one table in DIR/accuracy-real.md and its CSV.
#include <sys/stat.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>

#include "core/site.h"
#include "tools/eval/experiments.h"
#include "tools/eval/real.h"

namespace {

bool LoadSite(const std::string& path, rtls::core::Site* site) {
  std::ifstream in(path);
  if (!in) {
    std::cerr << "rtls-eval: cannot read " << path << "\n";
    return false;
  }
  std::stringstream text;
  text << in.rdbuf();
  const rtls::core::Status st = rtls::core::ParseSite(text.str(), site);
  if (!st.ok()) std::cerr << "rtls-eval: " << path << ": " << st.message() << "\n";
  return st.ok();
}

}  // namespace

int main(int argc, char** argv) {
  std::string out_dir = "eval-out";
  std::string config_dir = RTLS_CONFIG_DIR;
  rtls::eval::EvalOptions options;
  std::string real_dir;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::cerr << "rtls-eval: " << arg << " needs a value\n";
        std::exit(2);
      }
      return argv[++i];
    };
    if (arg == "--out")
      out_dir = value();
    else if (arg == "--seed")
      options.seed = std::strtoull(value().c_str(), nullptr, 10);
    else if (arg == "--quick")
      options.quick = true;
    else if (arg == "--config-dir")
      config_dir = value();
    else if (arg == "--real")
      real_dir = value();
    else {
      std::cerr << "usage: rtls-eval [--out DIR] [--seed N] [--quick] [--config-dir DIR]\n"
                   "       rtls-eval --real DATA_DIR [--out DIR]\n";
      return 2;
    }
  }
  if (!real_dir.empty()) {
    std::string log;
    const auto recordings = rtls::eval::LoadRealRecordings(real_dir, &log);
    std::cerr << log;
    if (recordings.empty()) {
      std::cerr << "rtls-eval: no recording found under " << real_dir << "\n";
      return 1;
    }
    ::mkdir(out_dir.c_str(), 0755);
    const rtls::eval::Table t = rtls::eval::RunReal(recordings, options).table;
    const std::string text = t.ToMarkdown();
    std::cout << text;
    std::ofstream(out_dir + "/accuracy-real.md") << text;
    std::ofstream(out_dir + "/" + t.id + ".csv") << t.ToCsv();
    std::cout << "written: " << out_dir << "/accuracy-real.md and " << t.id << ".csv\n";
    return 0;
  }
  rtls::core::Site agri, greenhouse;
  if (!LoadSite(config_dir + "/agri-warehouse.json", &agri) ||
      !LoadSite(config_dir + "/greenhouse.json", &greenhouse)) {
    return 1;
  }
  ::mkdir(out_dir.c_str(), 0755);
  std::vector<rtls::eval::Table> tables;
  tables.push_back(rtls::eval::RunRanging(options).table);
  tables.push_back(rtls::eval::RunStatic(agri, options).table);
  tables.push_back(rtls::eval::RunDynamic(agri, options).table);
  tables.push_back(rtls::eval::RunItems(agri, options).table);
  tables.push_back(rtls::eval::RunGreenhouseStatic(greenhouse, options).table);
  tables.push_back(rtls::eval::RunGreenhouseDynamic(greenhouse, options).table);
  std::ofstream md(out_dir + "/eval.md");
  for (const rtls::eval::Table& t : tables) {
    const std::string text = t.ToMarkdown();
    std::cout << text << "\n";
    md << text << "\n";
    std::ofstream(out_dir + "/" + t.id + ".csv") << t.ToCsv();
  }
  std::cout << "written: " << out_dir << "/eval.md and one CSV per table\n";
  return 0;
}
