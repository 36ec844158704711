#include "core/fix.h"

namespace rtls::core {

const char* FixSourceName(FixSource source) {
  switch (source) {
    case FixSource::kRanges:
      return "ranges";
    case FixSource::kTwr:
      return "twr";
    case FixSource::kTdoa:
      return "tdoa";
    case FixSource::kPosition:
      return "position";
  }
  return "ranges";
}

}  // namespace rtls::core
