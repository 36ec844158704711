// PgTrackStore against a PostgreSQL of the test's own (tests/db/pg_test_util.h; skipped with the
// reason when the postgresql-15 binaries are absent), side by side with SqliteTrackStore: the same
// fixes give the same tracks through the TrackStore interface and through export.
#include "db/pg_track_store.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "core/fix_json.h"
#include "db/export.h"
#include "db/open_track_store.h"
#include "db/pg.h"
#include "db/sqlite_track_store.h"
#include "db_test_util.h"
#include "pg_test_util.h"

namespace rtls::db {
namespace {

using testing::ExpectSameFix;
using testing::PgServer;
using testing::SampleFix;
using testing::TempDir;

constexpr double kT0 = 1765600000.125;  // 2025-12-13 04:26:40.125 UTC
constexpr double kDay = 86400.0;

// A fresh database's URI, or skips the test.
#define RTLS_PG_URI(uri)                                \
  PgServer& pg_server = PgServer::Shared();             \
  if (!pg_server.ok()) GTEST_SKIP() << pg_server.why(); \
  const std::string uri = pg_server.NewDatabase();      \
  ASSERT_FALSE(uri.empty()) << pg_server.why()

// Fixes of 5 tags at 10 Hz over 60 s, written in batches of ~100, with seeded positions, some
// sent twice (a redelivery) and some late (a batch holding fixes older than the last one).
std::vector<WriteBatch> Batches(unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> pos(-50.0, 50.0);
  std::vector<core::Fix> all;
  for (int i = 0; i < 600; ++i) {
    for (int k = 0; k < 5; ++k) {
      core::Fix f = SampleFix("tag-" + std::to_string(k), kT0 + 0.1 * i, i + k);
      f.pos = core::Vec3(pos(rng), pos(rng), 0.01 * pos(rng));
      all.push_back(f);
    }
  }
  std::shuffle(all.begin() + 1000, all.begin() + 1200, rng);  // late fixes inside a span
  std::vector<WriteBatch> out;
  for (std::size_t b = 0; b < all.size(); b += 100) {
    WriteBatch batch;
    batch.fixes.assign(all.begin() + static_cast<long>(b),
                       all.begin() + static_cast<long>(std::min(all.size(), b + 100)));
    if (b % 700 == 0) batch.fixes.push_back(all[b / 2]);  // a redelivered fix
    out.push_back(std::move(batch));
  }
  return out;
}

std::string Export(TrackStore& store, ExportFormat format) {
  ExportRequest request;
  request.format = format;
  request.chunk_bytes = 1000;
  std::string out;
  ExportTracks(store, request, [&](std::string_view chunk) {
    out.append(chunk);
    return true;
  });
  return out;
}

void ExpectWithinMm(const core::Fix& a, const core::Fix& b) {
  EXPECT_EQ(a.tag, b.tag);
  EXPECT_EQ(a.t, b.t) << a.tag;
  EXPECT_LE((a.pos - b.pos).norm(), 0.001) << a.tag << " at " << a.t;
}

TEST(PgTrackStore, TheSameFixesGiveTheSameTracksAsSqliteThroughTheInterfaceAndExport) {
  RTLS_PG_URI(uri);
  TempDir dir;
  SqliteOptions so;
  so.chunk_fixes = 16;
  SqliteTrackStore sqlite(dir.File("s.db"), so);
  PgOptions po;
  po.scan_page_rows = 97;  // scans cross many pages
  PgTrackStore pg(uri, po);
  for (const WriteBatch& b : Batches(7)) {
    sqlite.Write(b);
    pg.Write(b);
  }
  EXPECT_EQ(pg.CountFixes(), 3000);  // 600 x 5, the redelivered ones once
  EXPECT_EQ(pg.CountFixes(), sqlite.CountFixes());

  const std::vector<TagRecord> st = sqlite.Tags(), pt = pg.Tags();
  ASSERT_EQ(pt.size(), 5u);
  ASSERT_EQ(pt.size(), st.size());
  for (std::size_t i = 0; i < st.size(); ++i) {
    EXPECT_EQ(pt[i].id, st[i].id);
    EXPECT_EQ(pt[i].kind, st[i].kind);
    EXPECT_EQ(pt[i].first_seen, st[i].first_seen);
    EXPECT_EQ(pt[i].last_seen, st[i].last_seen);
  }

  // Tracks in pages of 250 (a page ends inside the range: next is the following t).
  for (const TagRecord& tag : st) {
    double from = kT0 - 1.0;
    int pages = 0;
    for (;;) {
      const TrackPage a = sqlite.Track(tag.id, from, kT0 + 1e4, 250);
      const TrackPage b = pg.Track(tag.id, from, kT0 + 1e4, 250);
      ASSERT_EQ(a.points.size(), b.points.size());
      for (std::size_t i = 0; i < a.points.size(); ++i) {
        ExpectWithinMm(a.points[i], b.points[i]);
        ExpectSameFix(a.points[i], b.points[i]);  // in fact exact: both keep every double
      }
      ASSERT_EQ(a.next.has_value(), b.next.has_value());
      ++pages;
      if (!a.next) break;
      EXPECT_EQ(*a.next, *b.next);
      from = *a.next;
    }
    EXPECT_EQ(pages, 3);  // 600 fixes a tag in pages of 250
    std::string ja, jb;
    sqlite.AppendTrackPoints(tag.id, kT0 + 5.0, kT0 + 7.0, 1000, &ja);
    pg.AppendTrackPoints(tag.id, kT0 + 5.0, kT0 + 7.0, 1000, &jb);
    EXPECT_FALSE(ja.empty());
    EXPECT_EQ(ja, jb);
  }

  const std::vector<core::Fix> la = sqlite.LatestFixes(), lb = pg.LatestFixes();
  ASSERT_EQ(la.size(), 5u);
  ASSERT_EQ(la.size(), lb.size());
  for (std::size_t i = 0; i < la.size(); ++i) ExpectSameFix(la[i], lb[i]);

  // Export: the same bytes in every format (the texts are the same AppendFixJson output).
  for (const ExportFormat format :
       {ExportFormat::kNdjson, ExportFormat::kCsv, ExportFormat::kGeoJson}) {
    const std::string a = Export(sqlite, format), b = Export(pg, format);
    EXPECT_GT(a.size(), 3000u * 50u) << ExportFormatName(format);
    EXPECT_EQ(a, b) << ExportFormatName(format);
  }
  // A parsed scan gives the same fixes too.
  std::vector<core::Fix> sa, sb;
  sqlite.ScanTracks({"tag-3", "tag-1"}, kT0 + 10, kT0 + 20, [&](const core::Fix& f) {
    sa.push_back(f);
    return true;
  });
  pg.ScanTracks({"tag-3", "tag-1"}, kT0 + 10, kT0 + 20, [&](const core::Fix& f) {
    sb.push_back(f);
    return true;
  });
  ASSERT_EQ(sa.size(), 2u * 101u);  // t0 + 10.0 ... t0 + 20.0 at 10 Hz, both ends included
  ASSERT_EQ(sa.size(), sb.size());
  for (std::size_t i = 0; i < sa.size(); ++i) ExpectSameFix(sa[i], sb[i]);
}

TEST(PgTrackStore, ARedeliveredFixIsStoredOnceAndALaterFixOfTheSameTimeReplacesIt) {
  RTLS_PG_URI(uri);
  PgTrackStore pg(uri);
  WriteBatch b;
  for (int i = 0; i < 10; ++i) b.fixes.push_back(SampleFix("a", kT0 + i, i));
  pg.Write(b);
  pg.Write(b);  // redelivery: same (tag, t)
  EXPECT_EQ(pg.CountFixes(), 10);
  // Within one batch the last of equal (tag, t) wins; across batches the later batch wins.
  WriteBatch again;
  core::Fix moved = SampleFix("a", kT0 + 3, 3);
  moved.pos.x() = 99.0;
  core::Fix moved2 = moved;
  moved2.pos.x() = 98.0;
  again.fixes = {moved, moved2};
  pg.Write(again);
  EXPECT_EQ(pg.CountFixes(), 10);
  const TrackPage page = pg.Track("a", kT0 + 3, kT0 + 3, 10);
  ASSERT_EQ(page.points.size(), 1u);
  EXPECT_EQ(page.points[0].pos.x(), 98.0);
  std::string json;
  pg.AppendTrackPoints("a", kT0 + 3, kT0 + 3, 10, &json);
  EXPECT_NE(json.find("\"x\":98,"), std::string::npos) << json;
}

// Counts over the SQL view users read: every fix and every distinct (tag, t).
std::pair<std::int64_t, std::int64_t> ViewCounts(const std::string& uri) {
  pg::Connection c(uri);
  const pg::Result r = c.Exec("SELECT count(*), count(DISTINCT (tag, t)) FROM fixes", "count");
  return {r.Int(0, 0), r.Int(0, 1)};
}

// Every fix of every tag as stored text, in order (the whole range, one page).
std::string AllTexts(TrackStore& store) {
  std::string out;
  for (const TagRecord& tag : store.Tags()) {
    out += tag.id + ":";
    store.AppendTrackPoints(tag.id, 0, 1e12, 1000000, &out);
    out += "\n";
  }
  return out;
}

// A bus redelivers whole batches, or the same fixes grouped otherwise (another node's consumer
// after a failover): each fix stays stored once, and the tracks are those of one delivery.
TEST(PgTrackStore, ARedeliveredBatchLeavesEachFixStoredExactlyOnce) {
  RTLS_PG_URI(uri_once);
  const std::string uri_again = pg_server.NewDatabase();
  ASSERT_FALSE(uri_again.empty()) << pg_server.why();
  PgTrackStore once(uri_once), again(uri_again);
  const std::vector<WriteBatch> batches = Batches(11);
  for (const WriteBatch& b : batches) once.Write(b);
  std::vector<core::Fix> all;
  for (const WriteBatch& b : batches) {
    again.Write(b);
    again.Write(b);  // redelivered at once
    all.insert(all.end(), b.fixes.begin(), b.fixes.end());
  }
  // Everything again, in batches of 333 from the end (each overlaps several stored chunks).
  for (std::size_t end = all.size(); end > 0;) {
    const std::size_t begin = end > 333 ? end - 333 : 0;
    WriteBatch b;
    b.fixes.assign(all.begin() + static_cast<long>(begin), all.begin() + static_cast<long>(end));
    again.Write(b);
    end = begin;
  }
  EXPECT_EQ(once.CountFixes(), 3000);
  EXPECT_EQ(again.CountFixes(), 3000);
  EXPECT_EQ(ViewCounts(uri_again), std::make_pair(std::int64_t{3000}, std::int64_t{3000}));
  const std::string a = AllTexts(once), b = AllTexts(again);
  EXPECT_GT(a.size(), 3000u * 100u);
  EXPECT_EQ(a, b);
}

// Two nodes writing the same tag at once (both consumers of a shard for a moment): the tag's
// bucket lock orders them, and each fix is stored once.
TEST(PgTrackStore, TwoWritersOfTheSameFixesAtOnceStoreEachOnce) {
  RTLS_PG_URI(uri);
  PgTrackStore a(uri), b(uri);
  std::vector<WriteBatch> batches;
  for (int k = 0; k < 40; ++k) {
    WriteBatch batch;
    for (int i = 0; i < 50; ++i) {
      for (const char* tag : {"x", "y"})
        batch.fixes.push_back(SampleFix(tag, kT0 + 0.1 * (k * 50 + i), i));
    }
    batches.push_back(std::move(batch));
  }
  std::string other_error;  // a throw on the thread is reported, not a terminate
  std::thread other([&] {
    try {
      for (auto it = batches.rbegin(); it != batches.rend(); ++it) b.Write(*it);
    } catch (const std::exception& e) {
      other_error = e.what();
    }
  });
  for (const WriteBatch& batch : batches) a.Write(batch);
  other.join();
  EXPECT_EQ(other_error, "");
  EXPECT_EQ(a.CountFixes(), 4000);
  EXPECT_EQ(ViewCounts(uri), std::make_pair(std::int64_t{4000}, std::int64_t{4000}));
  const TrackPage page = a.Track("x", 0, 1e12, 5000);
  ASSERT_EQ(page.points.size(), 2000u);
  for (std::size_t i = 1; i < page.points.size(); ++i) {
    ASSERT_LT(page.points[i - 1].t, page.points[i].t);
  }
}

// A writer that gets a fix of a tag at a time grows the tag's last chunk (PgOptions::merge_below)
// instead of storing a row a fix; the SQL view gives a row a fix with the contract's fields.
TEST(PgTrackStore, FixesWrittenOneAtATimeShareChunksAndTheViewGivesARowAFix) {
  RTLS_PG_URI(uri);
  PgOptions options;
  options.merge_below = 32;
  PgTrackStore pg(uri, options);
  std::vector<core::Fix> written;
  for (int i = 0; i < 100; ++i) {
    WriteBatch b;
    b.fixes.push_back(SampleFix("a", kT0 + 0.1 * i, i));
    written.push_back(b.fixes.back());
    pg.Write(b);
  }
  pg::Connection c(uri);
  const pg::Result chunks = c.Exec("SELECT count(*), max(n) FROM fix_chunks", "count chunks");
  EXPECT_LE(chunks.Int(0, 0), 100 / 32 + 1);
  EXPECT_LE(chunks.Int(0, 1), 32);
  const TrackPage page = pg.Track("a", 0, 1e12, 1000);
  ASSERT_EQ(page.points.size(), written.size());
  for (std::size_t i = 0; i < written.size(); ++i) ExpectSameFix(page.points[i], written[i]);
  const pg::Result rows = c.Exec(
      "SELECT tag, t, x, y, z, sigma_z, cov_xx, cov_xy, cov_yy, zone, anchors, rejected, source, "
      "filtered, json FROM fixes WHERE tag = 'a' ORDER BY t",
      "read the view");
  ASSERT_EQ(rows.rows(), 100);
  for (int i = 0; i < rows.rows(); ++i) {
    const core::Fix& f = written[static_cast<std::size_t>(i)];
    EXPECT_EQ(rows.Text(i, 0), "a");
    EXPECT_EQ(rows.Double(i, 1), f.t);
    EXPECT_EQ(rows.Double(i, 2), f.pos.x());
    EXPECT_EQ(rows.Double(i, 5), std::sqrt(f.cov(2, 2)));
    EXPECT_EQ(rows.Double(i, 7), f.cov(0, 1));
    EXPECT_EQ(rows.Text(i, 9), f.zone);  // "" for NULL
    EXPECT_EQ(rows.Int(i, 10), f.anchors);
    std::string rejected = "{";  // text[]'s output; these ids need no quotes
    for (const std::string& id : f.rejected) rejected += (rejected.size() > 1 ? "," : "") + id;
    EXPECT_EQ(rows.Text(i, 11), rejected + "}");
    EXPECT_EQ(rows.Text(i, 12), core::FixSourceName(f.source));
    EXPECT_EQ(rows.Bool(i, 13), f.filtered);
    EXPECT_EQ(rows.Text(i, 14), core::FixToJson(f));
  }
}

// A stored chunk whose columns disagree (edited by hand) is an error naming the tag, not a crash.
TEST(PgTrackStore, AMalformedStoredChunkIsAnErrorNamingItsTag) {
  RTLS_PG_URI(uri);
  PgTrackStore pg(uri);
  WriteBatch b;
  for (int i = 0; i < 5; ++i) b.fixes.push_back(SampleFix("bad-tag", kT0 + i * 0.1, i));
  pg.Write(b);
  pg::Connection c(uri);
  c.Exec("UPDATE fix_chunks SET ends = '{1,2}'", "break the chunk");
  try {
    pg.Track("bad-tag", 0, 1e12, 10);
    ADD_FAILURE() << "no throw";
  } catch (const DbError& e) {
    EXPECT_NE(std::string(e.what()).find("bad-tag"), std::string::npos) << e.what();
  }
  EXPECT_THROW(pg.LatestFixes(), DbError);
}

TEST(PgTrackStore, RetentionDropsWholeDayPartitionsAndTrimsTheDayOfTheCutoff) {
  RTLS_PG_URI(uri);
  PgTrackStore pg(uri);
  const double day0 = std::floor(kT0 / kDay) * kDay;  // 2025-12-13 00:00 UTC
  WriteBatch b;
  for (int d = 0; d < 3; ++d) {
    for (int h = 0; h < 24; ++h) b.fixes.push_back(SampleFix("a", day0 + d * kDay + h * 3600.0, h));
  }
  pg.Write(b);
  // The three days, and one created ahead of the newest.
  EXPECT_EQ(pg.Partitions(),
            (std::vector<std::string>{"fix_chunks_20251213", "fix_chunks_20251214",
                                      "fix_chunks_20251215", "fix_chunks_20251216"}));
  // Cutoff at day 2, 05:30: days 0 and 1 dropped whole (48 fixes), day 2's 00:00..05:00 (6).
  const double cutoff = day0 + 2 * kDay + 5.5 * 3600.0;
  EXPECT_EQ(pg.DeleteOlderThan(cutoff, 1000), 48 + 6);
  EXPECT_EQ(pg.Partitions(),
            (std::vector<std::string>{"fix_chunks_20251215", "fix_chunks_20251216"}));
  EXPECT_EQ(pg.CountFixes(), 18);
  const TrackPage page = pg.Track("a", 0, 1e12, 100);
  ASSERT_EQ(page.points.size(), 18u);
  EXPECT_EQ(page.points.front().t, day0 + 2 * kDay + 6 * 3600.0);
  EXPECT_EQ(pg.DeleteOlderThan(cutoff, 1000), 0);  // nothing older is left
  // A late fix into a dropped day makes its partition again.
  WriteBatch late;
  late.fixes.push_back(SampleFix("a", day0 + 100.0, 1));
  pg.Write(late);
  EXPECT_EQ(pg.CountFixes(), 19);
}

TEST(PgTrackStore, AWriterRecoversWhenAnotherNodesRetentionDroppedItsPartition) {
  RTLS_PG_URI(uri);
  PgTrackStore a(uri);
  PgTrackStore b(uri);
  WriteBatch first;
  first.fixes.push_back(SampleFix("a", kT0, 0));
  a.Write(first);
  EXPECT_EQ(b.DeleteOlderThan(kT0 + 3 * kDay, 100), 1);  // b drops the day a wrote to
  WriteBatch again;
  again.fixes.push_back(SampleFix("a", kT0 + 1, 1));
  // a still thinks the day's partition is there: its first try fails (the writer retries) ...
  EXPECT_THROW(a.Write(again), DbError);
  a.Write(again);  // ... and the retry reads the partitions again and makes it
  EXPECT_EQ(b.CountFixes(), 1);
}

TEST(PgTrackStore, AWriterReconnectsAfterItsConnectionWasLost) {
  RTLS_PG_URI(uri);
  PgTrackStore pg(uri);
  WriteBatch first;
  first.fixes.push_back(SampleFix("a", kT0, 0));
  pg.Write(first);
  {
    // The server ends every other session of the database (as a restart would).
    pg::Connection admin(uri);
    admin.Exec(
        "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = "
        "current_database() AND pid <> pg_backend_pid()",
        "terminate the store's sessions");
  }
  WriteBatch again;
  again.fixes.push_back(SampleFix("a", kT0 + 1, 1));
  // The first try finds the connection gone (the writer retries) ...
  EXPECT_THROW(pg.Write(again), DbError);
  pg.Write(again);  // ... and the retry opens it again
  EXPECT_EQ(pg.CountFixes(), 2);
}

// v1.1 sigma_z: a fix solved in 3D (cov zz > 0) keeps its z variance through Track, a scan and
// LatestFixes as in SqliteTrackStore (both read it from the stored text's sigma_z: the same
// double); one at a known height (zz 0) has none.
TEST(PgTrackStore, AFixSolvedIn3DKeepsItsZVarianceAsInSqlite) {
  RTLS_PG_URI(uri);
  TempDir dir;
  SqliteTrackStore sqlite(dir.File("s.db"));
  PgTrackStore pg(uri);
  WriteBatch b;
  b.fixes.push_back(SampleFix("a", kT0, 1));  // SampleFix: cov zz 0.004
  core::Fix flat = SampleFix("a", kT0 + 1, 2);
  flat.cov(2, 2) = 0.0;
  b.fixes.push_back(flat);
  sqlite.Write(b);
  pg.Write(b);
  const TrackPage ps = sqlite.Track("a", kT0, kT0 + 1, 10), pp = pg.Track("a", kT0, kT0 + 1, 10);
  ASSERT_EQ(pp.points.size(), 2u);
  ASSERT_EQ(ps.points.size(), 2u);
  EXPECT_NEAR(pp.points[0].cov(2, 2), 0.004, 1e-15);
  EXPECT_EQ(pp.points[0].cov(2, 2), ps.points[0].cov(2, 2));
  EXPECT_EQ(pp.points[1].cov(2, 2), 0.0);
  std::vector<core::Fix> scanned;
  pg.ScanTracks({"a"}, kT0, kT0, [&](const core::Fix& f) {
    scanned.push_back(f);
    return true;
  });
  ASSERT_EQ(scanned.size(), 1u);
  EXPECT_EQ(scanned[0].cov(2, 2), ps.points[0].cov(2, 2));
  const std::vector<core::Fix> latest = pg.LatestFixes();
  ASSERT_EQ(latest.size(), 1u);
  EXPECT_EQ(latest[0].t, kT0 + 1);
  EXPECT_EQ(latest[0].cov(2, 2), 0.0);
  ExpectSameFix(latest[0], sqlite.LatestFixes().at(0), /*full_cov=*/true);
}

TEST(PgTrackStore, RetentionWithinOneDayHonoursTheRowBudget) {
  RTLS_PG_URI(uri);
  PgTrackStore pg(uri);
  WriteBatch b;
  for (int i = 0; i < 50; ++i) b.fixes.push_back(SampleFix("a", kT0 + i, i));
  pg.Write(b);
  EXPECT_EQ(pg.DeleteOlderThan(kT0 + 30, 20), 20);  // budget spent: call again
  EXPECT_EQ(pg.DeleteOlderThan(kT0 + 30, 20), 10);  // < budget: nothing older is left
  EXPECT_EQ(pg.CountFixes(), 20);
}

TEST(PgTrackStore, TagKindsItemsAndRawReportsRoundTrip) {
  RTLS_PG_URI(uri);
  {
    PgTrackStore pg(uri);
    WriteBatch b;
    b.tags.push_back(TagRecord{"shelf-item", "item", 0, 0});
    b.fixes.push_back(SampleFix("agv-1", kT0, 1));
    ItemRecord item;
    item.tag = "shelf-item";
    item.pos = core::Vec3(1.5, 2.25, 0.75);
    item.sigma = 0.12;
    item.since = kT0 - 5;
    item.shelf = "R1";
    item.updated = kT0;
    item.state = "moving";
    item.level = 2;
    b.items.push_back(item);
    b.raw.push_back(RawReport{kT0, "agv-1", kT0, "ranges", "{\"tag\":\"agv-1\",\"x\":\"a\tb\"}"});
    pg.Write(b);
  }
  PgTrackStore pg(uri);  // reopened: the schema is there, nothing is lost
  const std::optional<TagRecord> tag = pg.Tag("shelf-item");
  ASSERT_TRUE(tag);
  EXPECT_EQ(tag->kind, "item");
  EXPECT_EQ(tag->first_seen, 0.0);  // no fix yet
  const std::optional<TagRecord> agv = pg.Tag("agv-1");
  ASSERT_TRUE(agv);
  EXPECT_EQ(agv->kind, "unknown");
  EXPECT_EQ(agv->first_seen, kT0);
  EXPECT_FALSE(pg.Tag("nobody"));
  const std::vector<ItemRecord> items = pg.Items();
  ASSERT_EQ(items.size(), 1u);
  EXPECT_EQ(items[0].pos, core::Vec3(1.5, 2.25, 0.75));
  EXPECT_EQ(items[0].shelf, "R1");
  EXPECT_EQ(items[0].zone, "");
  EXPECT_EQ(items[0].state, "moving");
  EXPECT_EQ(items[0].level, 2);
  ASSERT_TRUE(pg.Item("shelf-item"));
  EXPECT_EQ(pg.Item("shelf-item")->sigma, 0.12);
  // The raw report is retained until its recv_t is past the cutoff.
  EXPECT_EQ(pg.DeleteOlderThan(kT0 + 1, 100), 2);  // the fix and the raw report
}

TEST(PgTrackStore, NamesWithQuotesTabsAndBackslashesSurviveCopyAndArrays) {
  RTLS_PG_URI(uri);
  PgTrackStore pg(uri);
  core::Fix f = SampleFix("odd\t\"tag\\", kT0, 3);
  f.rejected = {"a,b", "c\"d", "e\\f", "{g}", ""};
  f.zone = "zone\nnew";
  f.residual = std::nan("");
  WriteBatch b;
  b.fixes.push_back(f);
  pg.Write(b);
  const TrackPage page = pg.Track(f.tag, kT0, kT0, 10);
  ASSERT_EQ(page.points.size(), 1u);
  EXPECT_EQ(page.points[0].tag, f.tag);
  EXPECT_EQ(page.points[0].rejected, f.rejected);
  EXPECT_EQ(page.points[0].zone, f.zone);
  EXPECT_TRUE(std::isnan(page.points[0].residual));
  std::string json;
  pg.AppendTrackPoints(f.tag, kT0, kT0, 10, &json);
  EXPECT_EQ(json, core::FixToJson(f));
}

TEST(OpenTrackStore, OpensSqliteFromItsUriAndRefusesAnUnknownScheme) {
  TempDir dir;
  const std::unique_ptr<TrackStore> store = OpenTrackStore("sqlite:" + dir.File("o.db"));
  WriteBatch b;
  b.fixes.push_back(SampleFix("a", kT0, 0));
  store->Write(b);
  EXPECT_EQ(store->CountFixes(), 1);
  EXPECT_NE(dynamic_cast<SqliteTrackStore*>(store.get()), nullptr);
  try {
    OpenTrackStore("mysql://x");
    ADD_FAILURE() << "no throw";
  } catch (const DbError& e) {
    EXPECT_NE(std::string(e.what()).find("mysql://x"), std::string::npos) << e.what();
  }
  std::string why;
  EXPECT_FALSE(ValidStoreUri("sqlite:", &why));
  EXPECT_NE(why.find("sqlite:FILE"), std::string::npos);
  EXPECT_EQ(RedactStoreUri("postgresql://u:secret@h:5432/db"), "postgresql://u:***@h:5432/db");
  EXPECT_EQ(RedactStoreUri("postgresql://h/db"), "postgresql://h/db");
}

// A password in a query parameter, or behind a mistyped scheme (ValidStoreUri's reason echoes the
// URI), is not printed either.
TEST(OpenTrackStore, RedactsAPasswordParameterAndOneBehindAnUnknownScheme) {
  EXPECT_EQ(RedactStoreUri("postgresql://u@h/db?sslmode=require&password=secret"),
            "postgresql://u@h/db?sslmode=require&password=***");
  EXPECT_EQ(RedactStoreUri("postgres://h/db?password=s1&password=s2&x=1"),
            "postgres://h/db?password=***&password=***&x=1");
  EXPECT_EQ(RedactStoreUri("postgresq://u:secret@h/db"), "postgresq://u:***@h/db");
  std::string why;
  EXPECT_FALSE(ValidStoreUri("postgresq://u:secret@h/db", &why));
  EXPECT_EQ(why.find("secret"), std::string::npos) << why;
  // The user info ends the authority: an '@' further on is not a password's end.
  EXPECT_EQ(RedactStoreUri("postgresql://h/db?application_name=a:b@c"),
            "postgresql://h/db?application_name=a:b@c");
  EXPECT_EQ(RedactStoreUri("sqlite:/var/a:b@c.db"), "sqlite:/var/a:b@c.db");
}

TEST(OpenTrackStore, OpensPostgresqlFromItsUriAndAnUnreachableOneIsATransientError) {
  RTLS_PG_URI(uri);
  const std::unique_ptr<TrackStore> store = OpenTrackStore(uri);
  EXPECT_NE(dynamic_cast<PgTrackStore*>(store.get()), nullptr);
  EXPECT_EQ(store->CountFixes(), 0);
  try {
    // Port 1 on loopback: nothing listens there.
    OpenTrackStore("postgresql://rtls@127.0.0.1:1/none?connect_timeout=2");
    ADD_FAILURE() << "no throw";
  } catch (const DbError& e) {
    EXPECT_TRUE(e.transient()) << e.what();
    EXPECT_NE(std::string(e.what()).find("cannot connect"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace rtls::db
