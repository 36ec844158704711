#include "tools/eval/real.h"

#include <sys/stat.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>

#include "core/engine.h"
#include "core/smoother.h"
#include "core/stats.h"
#include "core/toa_solver.h"
// The LIAS recording's loader is the tests' (header only, no test framework in it).
#include "tools/eval/lias_data.h"

namespace rtls::eval {
namespace {

using core::Vec3;

bool Exists(const std::string& path) {
  struct stat st {};
  return stat(path.c_str(), &st) == 0;
}

std::string Fmt(double v, const char* fmt = "%.3f", bool negative = false) {
  if ((v < 0.0 && !negative) || !std::isfinite(v)) return "-";
  char buf[32];
  std::snprintf(buf, sizeof buf, fmt, v);
  return buf;
}

// Positions at increasing times, interpolated linearly; nullopt outside or across a gap.
class Interpolated {
 public:
  void Add(double t, const Vec3& p) {
    t_.push_back(t);
    p_.push_back(p);
  }
  void Sort() {
    std::vector<size_t> idx(t_.size());
    for (size_t i = 0; i < idx.size(); ++i) idx[i] = i;
    std::sort(idx.begin(), idx.end(), [&](size_t a, size_t b) { return t_[a] < t_[b]; });
    std::vector<double> t;
    std::vector<Vec3> p;
    for (size_t i : idx) {
      if (!t.empty() && t_[i] <= t.back()) continue;
      t.push_back(t_[i]);
      p.push_back(p_[i]);
    }
    t_.swap(t);
    p_.swap(p);
  }
  bool empty() const { return t_.size() < 2; }
  std::optional<Vec3> At(double t, double max_gap) const {
    if (t_.size() < 2 || t < t_.front() || t > t_.back()) return std::nullopt;
    size_t hi = static_cast<size_t>(std::lower_bound(t_.begin(), t_.end(), t) - t_.begin());
    if (hi == 0) hi = 1;
    const size_t lo = hi - 1;
    const double dt = t_[hi] - t_[lo];
    if (dt <= 0.0 || dt > max_gap) return std::nullopt;
    const double f = (t - t_[lo]) / dt;
    return (1.0 - f) * p_[lo] + f * p_[hi];
  }

 private:
  std::vector<double> t_;
  std::vector<Vec3> p_;
};

core::Site MakeSite(const std::string& name, const std::vector<std::pair<std::string, Vec3>>& a,
                    double sigma, double tag_height) {
  core::Site s;
  s.name = name;
  s.tag_height = tag_height;
  core::Vec2 lo(1e300, 1e300), hi(-1e300, -1e300);
  for (const auto& [id, pos] : a) {
    s.anchors.push_back(core::Anchor{id, pos, 0.0});
    lo = lo.cwiseMin(pos.head<2>());
    hi = hi.cwiseMax(pos.head<2>());
  }
  s.bounds_min = lo - core::Vec2(60, 60);
  s.bounds_max = hi + core::Vec2(60, 60);
  s.radio.range_sigma = sigma;
  return s;
}

std::vector<std::string> Words(const std::string& line, char sep = ' ') {
  std::vector<std::string> out;
  std::string w;
  std::istringstream in(line);
  if (sep == ' ') {
    while (in >> w) out.push_back(w);
  } else {
    while (std::getline(in, w, sep)) out.push_back(w);
  }
  return out;
}

double Num(const std::string& s) {
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  return end == s.c_str() ? std::nan("") : v;
}

core::RangeEpoch OneRange(const std::string& tag, double t, const std::string& anchor, double d) {
  core::RangeEpoch e;
  e.tag = tag;
  e.t = t;
  core::Range r;
  r.anchor = anchor;
  r.d = d;
  e.ranges.push_back(r);
  return e;
}

// --- LIAS-CUHKSZ planar (tag 0 of the dynamic fast run) ---
bool LoadLias(const std::string& dir, RealRecording* rec) {
  namespace lias = ::rtls::eval::lias;
  const std::string uwb = dir + "/" + lias::kDynamicFastUwb;
  const std::string mocap = dir + "/" + lias::kDynamicFastMocap;
  if (!Exists(uwb) || !Exists(mocap)) return false;
  auto truth =
      std::make_shared<lias::Truth>(lias::LoadMocap(mocap), lias::QuatOrder::kWxyzBodyFlipped);
  if (truth->empty()) return false;
  std::vector<double> z;
  for (double t = truth->begin_time(); t < truth->end_time(); t += 0.5) {
    if (const auto p = truth->TagAt(t, 0)) z.push_back(p->z());
  }
  if (z.empty()) return false;
  std::nth_element(z.begin(), z.begin() + static_cast<std::ptrdiff_t>(z.size() / 2), z.end());
  const double height = z[z.size() / 2];
  std::vector<std::pair<std::string, Vec3>> anchors;
  for (int j = 0; j < lias::kAnchors; ++j) {
    anchors.emplace_back("A" + std::to_string(j), lias::Anchors()[static_cast<size_t>(j)]);
  }
  rec->name = "lias-planar-twr/dynamic_fast";
  rec->site = MakeSite("lias", anchors, 0.2, height);
  // Anchors and tag in one plane: the tag's height is known (the trolley's), solved in 2D.
  rec->site.tags.push_back(core::TagInfo{rec->tag, core::TagKind::kUnknown, height, std::nullopt});
  for (const auto& row : lias::LoadUwb(uwb)) {
    if (row.shifted) continue;
    core::RangeEpoch e;
    e.tag = rec->tag;
    e.t = row.t;
    for (int j = 0; j < lias::kAnchors; ++j) {
      const double d = row.Range(j, 0);
      if (!std::isfinite(d)) continue;
      core::Range r;
      r.anchor = anchors[static_cast<size_t>(j)].first;
      r.d = d;
      e.ranges.push_back(r);
    }
    if (!e.ranges.empty()) rec->reports.push_back(std::move(e));
  }
  rec->truth = [truth](double t) { return truth->TagAt(t, 0); };
  rec->three_d = false;
  rec->note =
      "tag 0, 8 anchors per epoch at 100 Hz, sigma 0.2 m (scatter and the anchors' bias spread), "
      "2D at the trolley's median "
      "height " +
      Fmt(height) +
      " m; no per-anchor bias correction (the tracker learns the tag's common offset)";
  return true;
}

// --- INRoL 3D round robin ---
bool LoadInrol(const std::string& dir, const std::string& sequence, const std::string& pose_file,
               RealRecording* rec) {
  const std::string base = dir + "/inrol-3d-twr/" + sequence + "/";
  std::ifstream anchors_in(base + "anchor.txt"), uwb_in(base + "uwb.txt"),
      pose_in(base + pose_file);
  if (!anchors_in || !uwb_in || !pose_in) return false;
  std::vector<std::pair<std::string, Vec3>> anchors;
  std::string line;
  while (std::getline(anchors_in, line)) {
    if (line.empty() || line[0] == '#') continue;
    const auto w = Words(line);
    if (w.size() < 4) continue;
    anchors.emplace_back(w[0], Vec3(Num(w[1]), Num(w[2]), Num(w[3])));
  }
  rec->name = "inrol-3d-twr/" + sequence;
  rec->site = MakeSite("inrol", anchors, 0.1, 1.0);
  while (std::getline(uwb_in, line)) {
    if (line.empty() || line[0] == '#') continue;
    const auto w = Words(line);
    if (w.size() < 4) continue;
    const double t = Num(w[1]), d = Num(w[3]);
    if (!std::isfinite(t) || !std::isfinite(d)) continue;
    rec->reports.push_back(OneRange(rec->tag, t, w[2], d));
  }
  std::stable_sort(rec->reports.begin(), rec->reports.end(),
                   [](const core::RangeEpoch& a, const core::RangeEpoch& b) { return a.t < b.t; });
  // The tag antenna in the tracked body (config/parameter.yaml, T_mocap_tag's translation).
  const Vec3 lever(-0.02164556, 0.00558012, 0.02639973);
  auto truth = std::make_shared<Interpolated>();
  while (std::getline(pose_in, line)) {
    if (line.empty() || line[0] == '#') continue;
    const auto w = Words(line);
    if (w.size() < 8) continue;
    Eigen::Quaterniond q(Num(w[7]), Num(w[4]), Num(w[5]), Num(w[6]));  // file: qx qy qz qw
    q.normalize();
    truth->Add(Num(w[0]), Vec3(Num(w[1]), Num(w[2]), Num(w[3])) + q * lever);
  }
  truth->Sort();
  if (truth->empty() || rec->reports.empty()) return false;
  rec->truth = [truth](double t) { return truth->At(t, 0.05); };
  rec->three_d = true;
  rec->one_at_a_time = true;
  rec->epoch_window = 0.1;
  rec->note =
      "one range a report, 8 anchors on two levels, sigma 0.1 m, 3D; epochs for the "
      "per-epoch solvers: 0.1 s windows; truth with the tag's lever arm";
  return true;
}

// --- Hanyang outdoor drive (LOS or NLOS), 4 anchors in a cluster, RTK truth ---
bool LoadHanyang(const std::string& dir, const std::string& which, RealRecording* rec) {
  const std::string base = dir + "/hanyang-outdoor-twr/dynamic/" + which + "_Trajectory_A_Case_1/";
  if (!Exists(base + "trajectory.csv")) return false;
  struct Row {
    std::int64_t ns;
    std::string anchor;
    double d, rssi, fp;
  };
  std::vector<Row> rows;
  std::vector<std::pair<std::string, Vec3>> anchors;
  for (const char* a : {"A3", "A5", "A9", "A12"}) {
    std::ifstream in(base + a + ".csv");
    if (!in) return false;
    std::string line;
    bool first = true;
    std::getline(in, line);  // header
    while (std::getline(in, line)) {
      const auto w = Words(line, ',');
      if (w.size() < 9) continue;
      const std::string id = std::string("A") + w[2];
      if (first) {
        anchors.emplace_back(id, Vec3(Num(w[3]), Num(w[4]), Num(w[5])));
        first = false;
      }
      rows.push_back(
          Row{std::strtoll(w[0].c_str(), nullptr, 10), id, Num(w[6]), Num(w[7]), Num(w[8])});
    }
  }
  if (rows.empty()) return false;
  std::sort(rows.begin(), rows.end(), [](const Row& a, const Row& b) { return a.ns < b.ns; });
  const std::int64_t t0 = rows.front().ns;
  rec->name = "hanyang-outdoor-twr/" + which;
  // The README: a tag height of about 1.0-1.2 m fits the ranges; RTK gives no tag height.
  rec->site = MakeSite("hanyang", anchors, 0.15, 1.1);
  rec->site.tags.push_back(core::TagInfo{rec->tag, core::TagKind::kUnknown, 1.1, std::nullopt});
  for (const Row& r : rows) {
    if (!std::isfinite(r.d)) continue;
    core::RangeEpoch e = OneRange(rec->tag, static_cast<double>(r.ns - t0) * 1e-9, r.anchor, r.d);
    e.ranges[0].rssi = r.rssi;
    e.ranges[0].fp_rssi = r.fp;
    rec->reports.push_back(std::move(e));
  }
  auto truth = std::make_shared<Interpolated>();
  std::ifstream in(base + "trajectory.csv");
  std::string line;
  std::getline(in, line);
  while (std::getline(in, line)) {
    const auto w = Words(line, ',');
    if (w.size() < 3) continue;
    truth->Add((Num(w[0]) - static_cast<double>(t0)) * 1e-9, Vec3(Num(w[1]), Num(w[2]), 1.1));
  }
  truth->Sort();
  if (truth->empty()) return false;
  rec->truth = [truth](double t) { return truth->At(t, 0.5); };
  rec->three_d = false;
  rec->one_at_a_time = true;
  rec->epoch_window = 0.1;
  rec->note =
      "one range a report (~10 Hz per anchor), 4 anchors in a 1.9 x 1.7 m cluster, the "
      "tag out to 50 m; sigma 0.15 m, 2D at 1.1 m; rssi - fp_rssi given";
  return true;
}

// --- Labyrinth (TU Chemnitz), 2D, 4 anchors, one range at a time ---
bool LoadLabyrinth(const std::string& dir, RealRecording* rec) {
  std::ifstream in(dir + "/labyrinth-2d-twr/Indoor_UWB_Input.txt");
  std::ifstream gt(dir + "/labyrinth-2d-twr/Indoor_UWB_GT.txt");
  if (!in || !gt) return false;
  std::map<std::string, Vec3> anchors;
  std::string line;
  while (std::getline(in, line)) {
    const auto w = Words(line);
    if (w.size() < 7 || w[0] != "range2") continue;
    const std::string id = "L" + w[6];
    anchors.emplace(id, Vec3(Num(w[4]), Num(w[5]), 0.0));
    rec->reports.push_back(OneRange(rec->tag, Num(w[1]), id, Num(w[2])));
  }
  auto truth = std::make_shared<Interpolated>();
  while (std::getline(gt, line)) {
    const auto w = Words(line);
    if (w.size() < 4 || w[0] != "point2") continue;
    truth->Add(Num(w[1]), Vec3(Num(w[2]), Num(w[3]), 0.0));
  }
  truth->Sort();
  if (truth->empty() || rec->reports.empty()) return false;
  std::vector<std::pair<std::string, Vec3>> a(anchors.begin(), anchors.end());
  rec->name = "labyrinth-2d-twr";
  rec->site = MakeSite("labyrinth", a, 0.15, 0.0);
  rec->site.tags.push_back(core::TagInfo{rec->tag, core::TagKind::kUnknown, 0.0, std::nullopt});
  rec->truth = [truth](double t) { return truth->At(t, 1.0); };
  rec->three_d = false;
  rec->one_at_a_time = true;
  rec->epoch_window = 0.55;  // one round of the 4 anchors at 7.8 ranges/s
  rec->note =
      "one range a report, 4 anchors, 2D (anchors and tag in one plane), sigma 0.15 m; "
      "epochs for the per-epoch solvers: 0.55 s windows (one round)";
  return true;
}

struct Est {
  double t;
  Vec3 pos;
  core::Mat3 cov;
};

// Errors of estimates against the recording's truth at `offset`.
RealRow Score(const RealRecording& rec, const std::string& method, const std::vector<Est>& est,
              int reports, double offset) {
  RealRow row;
  row.recording = rec.name;
  row.method = method;
  row.reports = reports;
  std::vector<double> e2, e3;
  for (const Est& e : est) {
    const auto p = rec.truth(e.t + offset);
    if (!p) continue;
    e2.push_back((e.pos - *p).head<2>().norm());
    if (rec.three_d) e3.push_back((e.pos - *p).norm());
  }
  row.fixes = static_cast<int>(e2.size());
  const core::ErrorStats s2 = core::ComputeErrorStats(e2);
  row.rmse_2d = s2.rmse;
  row.cep95_2d = s2.cep95;
  if (rec.three_d) {
    const core::ErrorStats s3 = core::ComputeErrorStats(e3);
    row.rmse_3d = s3.rmse;
    row.cep95_3d = s3.cep95;
  }
  return row;
}

// A plain Gauss-Newton per epoch: every range, no outlier handling; 3D where the Engine would
// solve the tag in 3D, else 2D at the tag's height.
std::vector<Est> Naive(const RealRecording& rec, const std::vector<core::RangeEpoch>& epochs) {
  const core::TagInfo* info = rec.site.FindTag(rec.tag);
  const bool three_d = !(info && info->height);
  const double height = info && info->height ? *info->height : rec.site.tag_height;
  std::vector<Est> out;
  std::vector<core::RangeObservation> obs;
  for (const core::RangeEpoch& e : epochs) {
    obs.clear();
    for (const core::Range& r : e.ranges) {
      const int a = rec.site.AnchorIndex(r.anchor);
      if (a < 0) continue;
      obs.push_back(core::RangeObservation{rec.site.anchors[static_cast<size_t>(a)].pos, r.d,
                                           rec.site.radio.range_sigma, false});
    }
    const int n = static_cast<int>(obs.size());
    const core::SolverOptions plain;
    const core::Solution s = three_d ? core::SolveToa3D(obs.data(), n, plain)
                                     : core::SolveToa2D(obs.data(), n, height, plain);
    if (s.ok()) out.push_back(Est{e.t, s.pos, s.cov});
  }
  return out;
}

std::vector<Est> RunEngine(const RealRecording& rec, const std::vector<core::RangeEpoch>& input,
                           const core::EngineOptions& options) {
  core::Engine engine(rec.site, options);
  std::vector<Est> out;
  core::EngineOutput o;
  for (const core::RangeEpoch& e : input) {
    o.fixes.clear();
    o.events.clear();
    if (!engine.Push(e, e.t, &o).ok()) continue;
    for (const core::Fix& f : o.fixes) out.push_back(Est{f.t, f.pos, f.cov});
  }
  return out;
}

// The clock offset (truth time = report time + offset) minimising the naive fixes' 2D RMSE.
double BestOffset(const RealRecording& rec, const std::vector<Est>& naive) {
  auto rmse = [&](double off) {
    double sum = 0.0;
    int n = 0;
    for (size_t i = 0; i < naive.size(); i += 3) {
      const auto p = rec.truth(naive[i].t + off);
      if (!p) continue;
      sum += (naive[i].pos - *p).head<2>().squaredNorm();
      ++n;
    }
    return n > 100 ? std::sqrt(sum / n) : 1e9;
  };
  double best = 0.0, best_rmse = rmse(0.0);
  for (int k = -50; k <= 50; ++k) {
    const double r = rmse(0.02 * k);
    if (r < best_rmse) best_rmse = r, best = 0.02 * k;
  }
  const double coarse = best;
  for (int k = -10; k <= 10; ++k) {
    const double r = rmse(coarse + 0.002 * k);
    if (r < best_rmse) best_rmse = r, best = coarse + 0.002 * k;
  }
  return best;
}

}  // namespace

std::vector<core::RangeEpoch> GroupEpochs(const std::vector<core::RangeEpoch>& reports,
                                          double window) {
  if (window <= 0.0) return reports;
  std::vector<core::RangeEpoch> out;
  core::RangeEpoch cur;
  double start = 0.0;
  for (const core::RangeEpoch& r : reports) {
    if (!cur.ranges.empty() && r.t - start >= window) {
      out.push_back(cur);
      cur.ranges.clear();
    }
    if (cur.ranges.empty()) {
      start = r.t;
      cur.tag = r.tag;
    }
    for (const core::Range& x : r.ranges) {
      auto it = std::find_if(cur.ranges.begin(), cur.ranges.end(),
                             [&](const core::Range& y) { return y.anchor == x.anchor; });
      if (it != cur.ranges.end()) {
        *it = x;
      } else {
        cur.ranges.push_back(x);
      }
    }
    cur.t = r.t;
  }
  if (!cur.ranges.empty()) out.push_back(cur);
  return out;
}

std::vector<RealRecording> LoadRealRecordings(const std::string& data_dir, std::string* log) {
  std::vector<RealRecording> out;
  auto add = [&](const char* what, bool ok, RealRecording&& rec) {
    if (ok) {
      *log += "loaded " + rec.name + ": " + std::to_string(rec.reports.size()) + " reports\n";
      out.push_back(std::move(rec));
    } else {
      *log +=
          std::string("skipped ") + what + ": not found or not readable under " + data_dir + "\n";
    }
  };
  {
    RealRecording r;
    const bool ok = LoadLias(data_dir, &r);
    add("lias-planar-twr", ok, std::move(r));
  }
  for (const auto& [seq, pose] : {std::pair<const char*, const char*>{"model_test", "tag_pose.txt"},
                                  {"filtering_state_estimation1", "imu_pose.txt"}}) {
    RealRecording r;
    const bool ok = LoadInrol(data_dir, seq, pose, &r);
    add((std::string("inrol-3d-twr/") + seq).c_str(), ok, std::move(r));
  }
  for (const char* which : {"LOS", "NLOS"}) {
    RealRecording r;
    const bool ok = LoadHanyang(data_dir, which, &r);
    add((std::string("hanyang-outdoor-twr/") + which).c_str(), ok, std::move(r));
  }
  {
    RealRecording r;
    const bool ok = LoadLabyrinth(data_dir, &r);
    add("labyrinth-2d-twr", ok, std::move(r));
  }
  return out;
}

const RealRow* RealResult::Find(const std::string& recording, const std::string& method) const {
  for (const RealRow& r : rows) {
    if (r.recording == recording && r.method == method) return &r;
  }
  return nullptr;
}

RealResult RunReal(const std::vector<RealRecording>& recordings, const EvalOptions& options) {
  (void)options;  // deterministic: no seed is used
  RealResult res;
  res.table.id = "real_recordings";
  res.table.title = "Real recordings: naive per-epoch Gauss-Newton vs ours";
  res.table.header = {"recording", "method",     "reports",   "fixes",
                      "2D RMSE m", "2D CEP95 m", "3D RMSE m", "3D CEP95 m"};
  std::string notes;
  for (const RealRecording& rec : recordings) {
    const std::vector<core::RangeEpoch> epochs = GroupEpochs(rec.reports, rec.epoch_window);
    const int n_reports = static_cast<int>(rec.reports.size());
    const int n_epochs = static_cast<int>(epochs.size());
    const std::vector<Est> naive = Naive(rec, epochs);
    // Only the LIAS and Hanyang files keep truth on another clock.
    double offset = 0.0;
    if (rec.name.rfind("lias", 0) == 0 || rec.name.rfind("hanyang", 0) == 0) {
      offset = BestOffset(rec, naive);
    }
    core::EngineOptions engine_options;
    core::EngineOptions epoch_options = engine_options;
    epoch_options.tracking = false;
    const std::vector<Est> ours_epoch = RunEngine(rec, epochs, epoch_options);
    const std::vector<Est> ours_tracker = RunEngine(rec, rec.reports, engine_options);

    // The smoother over our per-epoch fixes (the history export's).
    std::vector<core::TrackPoint> points;
    bool three_d = false;
    for (const Est& e : ours_epoch) {
      points.push_back(core::TrackPoint{e.t, e.pos, e.cov});
      three_d = three_d || e.cov(2, 2) > 0.0;
    }
    core::SmootherOptions so;
    so.tracker = engine_options.tracker;
    const core::TagInfo* info = rec.site.FindTag(rec.tag);
    so.tracker.height = info && info->height ? *info->height : rec.site.tag_height;
    so.three_d = three_d;
    if (three_d) {
      // A fix from a 2D fallback in a 3D track has no height: give it the tracker's treatment.
      for (core::TrackPoint& p : points) {
        if (!(p.cov(2, 2) > 0.0)) p.cov(2, 2) = 1.5 * 1.5;
      }
    }
    std::vector<Est> smoothed;
    const std::vector<core::SmoothedPoint> sp = core::SmoothTrack(points, so);
    for (const core::SmoothedPoint& p : sp) {
      if (p.valid) smoothed.push_back(Est{p.t, p.pos, p.cov});
    }

    res.rows.push_back(Score(rec, "naive", naive, n_epochs, offset));
    res.rows.push_back(Score(rec, "ours-epoch", ours_epoch, n_epochs, offset));
    res.rows.push_back(Score(rec, "ours-tracker", ours_tracker, n_reports, offset));
    // The tracker at the naive epochs' times (a one-range-a-report track has a fix at each).
    std::vector<Est> at_epochs;
    {
      size_t j = 0;
      for (const Est& e : naive) {
        while (j < ours_tracker.size() && ours_tracker[j].t < e.t) ++j;
        if (j < ours_tracker.size() && ours_tracker[j].t == e.t)
          at_epochs.push_back(ours_tracker[j]);
      }
    }
    res.rows.push_back(Score(rec, "ours-tracker@epochs", at_epochs, n_epochs, offset));
    if (rec.one_at_a_time) {
      const std::vector<core::RangeEpoch> e02 = GroupEpochs(rec.reports, 0.2);
      res.rows.push_back(Score(rec, "ours-tracker-0.2s", RunEngine(rec, e02, engine_options),
                               static_cast<int>(e02.size()), offset));
    }
    res.rows.push_back(Score(rec, "ours-smoother", smoothed, n_epochs, offset));
    notes += "- " + rec.name + ": " + rec.note +
             (offset != 0.0 ? "; truth clock offset " + Fmt(offset, "%+.3f", true) +
                                  " s (found on "
                                  "the naive fixes)"
                            : std::string()) +
             ".\n";
  }
  for (const RealRow& r : res.rows) {
    res.table.rows.push_back({r.recording, r.method, std::to_string(r.reports),
                              std::to_string(r.fixes), Fmt(r.rmse_2d), Fmt(r.cep95_2d),
                              Fmt(r.rmse_3d), Fmt(r.cep95_3d)});
  }
  res.table.note =
      "naive: a plain Gauss-Newton per epoch (every range, no outlier handling; 3D where the "
      "tag is 3D). ours-epoch: the Engine's robust per-epoch solve (tracking off). "
      "ours-tracker: the Engine as the server runs it, fed the recording's reports as they are "
      "(one range a report where the recording ranges one anchor at a time: range updates). "
      "ours-tracker@epochs: its fixes at the naive epochs' times (the same instants as naive). "
      "ours-tracker-0.2s: the same Engine fed 0.2 s epochs (the newest range of each anchor). "
      "ours-smoother: the RTS smoother over ours-epoch's fixes. Errors at each method's fix "
      "times against the truth there; reports = the method's input count. Default Engine "
      "options for every recording.\n" +
      notes;
  return res;
}

}  // namespace rtls::eval
