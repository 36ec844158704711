#include "core/solution.h"

namespace rtls::core {

const char* SolveStatusName(SolveStatus status) {
  switch (status) {
    case SolveStatus::kOk:
      return "ok";
    case SolveStatus::kTooFewAnchors:
      return "too_few_anchors";
    case SolveStatus::kDegenerateGeometry:
      return "degenerate_geometry";
    case SolveStatus::kNotConverged:
      return "not_converged";
    case SolveStatus::kOutsideCoverage:
      return "outside_coverage";
    case SolveStatus::kInvalidInput:
      return "invalid_input";
  }
  return "invalid_input";
}

}  // namespace rtls::core
