// A static item's estimate between the engine (core::ItemEstimate) and the store (db::ItemRecord):
// the one place that copies its fields, both ways. A new item field is added here once.
#pragma once

#include <string>

#include "core/item_estimate.h"
#include "db/track_store.h"

namespace rtls::server {

// The row the writer stores for `tag`'s estimate made at `updated` (s).
db::ItemRecord ItemRecordOf(const std::string& tag, const core::ItemEstimate& item, double updated);
// The estimate a stored row holds (after a restart, before the engine re-estimates the item).
core::ItemEstimate ItemEstimateOf(const db::ItemRecord& record);

}  // namespace rtls::server
