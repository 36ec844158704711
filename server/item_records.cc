#include "server/item_records.h"

namespace rtls::server {

db::ItemRecord ItemRecordOf(const std::string& tag, const core::ItemEstimate& item,
                            double updated) {
  db::ItemRecord rec;
  rec.tag = tag;
  rec.pos = item.pos;
  rec.sigma = item.sigma;
  rec.since = item.since;
  rec.shelf = item.shelf;
  rec.zone = item.zone;
  rec.updated = updated;
  rec.state = item.state;
  rec.level = item.level;
  return rec;
}

core::ItemEstimate ItemEstimateOf(const db::ItemRecord& record) {
  core::ItemEstimate est;
  est.pos = record.pos;
  est.sigma = record.sigma;
  est.since = record.since;
  est.shelf = record.shelf;
  est.zone = record.zone;
  est.state = record.state;
  est.level = record.level;
  return est;
}

}  // namespace rtls::server
