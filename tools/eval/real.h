// rtls-eval --real DIR: positioning on the public recordings in DIR (../shared/data, see its
// README), a plain per-epoch Gauss-Newton against ours (the Engine's robust per-epoch solve, its
// tracker, and the RTS smoother over its per-epoch fixes), 2D and 3D RMSE and CEP95 against each
// recording's truth. Loaders read the recordings' own formats; a recording that is absent is
// skipped (and named in the log). Deterministic: no randomness anywhere.
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "core/measurement.h"
#include "core/site.h"
#include "tools/eval/experiments.h"

namespace rtls::eval {

struct RealRecording {
  std::string name;                       // "inrol-3d-twr/model_test"
  core::Site site;                        // anchors, radio sigma; the tag listed where it is 2D
  std::string tag = "tag";                // the tag id the reports carry
  std::vector<core::RangeEpoch> reports;  // as the recording has them, in time order
  // Truth at a time (s, the reports' clock), nullopt outside it. For lias the clock offset
  // between the files is found on the naive fixes and folded in here.
  std::function<std::optional<core::Vec3>(double)> truth;
  bool three_d = false;        // the truth's height is the tag's: 3D errors are meaningful
  bool one_at_a_time = false;  // reports carry one range each (round-robin TWR)
  double epoch_window = 0.0;   // s: ranges grouped into epochs for the per-epoch solvers (0: as is)
  std::string note;            // what was assumed (sigma, height, lever arm, offset)
};

// Every recording found under `data_dir`; `log` gets one line per recording skipped or loaded.
std::vector<RealRecording> LoadRealRecordings(const std::string& data_dir, std::string* log);

// Ranges grouped into epochs: consecutive windows of `window` s, the newest range of each anchor,
// at the window's last range time. window <= 0: the reports as they are.
std::vector<core::RangeEpoch> GroupEpochs(const std::vector<core::RangeEpoch>& reports,
                                          double window);

struct RealRow {
  std::string recording;
  std::string method;
  int fixes = 0;    // fixes with truth
  int reports = 0;  // the input's reports (ranges or epochs) for the method
  double rmse_2d = 0.0, cep95_2d = 0.0;
  double rmse_3d = -1.0, cep95_3d = -1.0;  // -1: no height truth
};

struct RealResult {
  Table table;
  std::vector<RealRow> rows;
  // The row of `method` for `recording`, or nullptr.
  const RealRow* Find(const std::string& recording, const std::string& method) const;
};

// Method names in the rows: "naive", "ours-epoch", "ours-tracker", "ours-tracker@epochs" (its
// fixes at the naive epochs' times), "ours-smoother",
// and for one-at-a-time recordings "ours-tracker-0.2s" (the tracker on 0.2 s epochs).
RealResult RunReal(const std::vector<RealRecording>& recordings, const EvalOptions& options);

}  // namespace rtls::eval
