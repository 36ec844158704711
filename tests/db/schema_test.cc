#include "db/schema.h"

#include <gtest/gtest.h>

#include "core/fix_json.h"
#include "db/export.h"
#include "db/sqlite.h"
#include "db/sqlite_track_store.h"
#include "db_test_util.h"

namespace rtls::db {
namespace {

using sqlite::Connection;
using sqlite::Statement;
using testing::TempDir;

std::int64_t TableCount(Connection& c, const std::string& name) {
  return c.QueryInt(
      ("SELECT count(*) FROM sqlite_schema WHERE type = 'table' AND name = '" + name + "'").c_str(),
      "test");
}

TEST(Schema, ANewFileGetsTheCurrentSchemaInWalMode) {
  TempDir dir;
  const std::string path = dir.File("new.db");
  {
    SqliteTrackStore store(path);
    EXPECT_EQ(store.SchemaVersion(), SqliteTrackStore::CurrentSchemaVersion());
  }
  Connection c(path, Connection::Mode::kReadOnly, 1000);
  for (const char* table :
       {"schema_version", "track_chunks", "track_log", "tags", "items", "raw_reports"}) {
    EXPECT_EQ(TableCount(c, table), 1) << table;
  }
  EXPECT_EQ(TableCount(c, "tracks"), 0);  // v3's table, converted and dropped by v4
  EXPECT_EQ(c.QueryText("PRAGMA journal_mode", "test"), "wal");
  // Chunks are found by (tag, t0): one tag's time range is one index range.
  const std::string sql =
      c.QueryText("SELECT sql FROM sqlite_schema WHERE name = 'track_chunks_tag_t0'", "test");
  EXPECT_NE(sql.find("UNIQUE INDEX"), std::string::npos) << sql;
  EXPECT_NE(sql.find("(tag, t0)"), std::string::npos) << sql;
}

TEST(Schema, AVersionThreeFileIsConvertedToChunksWithEveryRow) {
  TempDir dir;
  const std::string path = dir.File("v3.db");
  std::vector<core::Fix> rows;
  {
    Connection c(path, Connection::Mode::kReadWriteCreate, 1000);
    schema::MigrateTo(c, 3);
    // 150 rows of one tag (three chunks), 1 of another; every third with its JSON text stored.
    for (int i = 0; i < 151; ++i) {
      core::Fix f = testing::SampleFix(i < 150 ? "agv-1" : "agv-2", 1765600000.0 + 0.1 * i, i);
      f.cov(0, 2) = f.cov(1, 2) = f.cov(2, 0) = f.cov(2, 1) = f.cov(2, 2) = 0.0;
      f.item_state.clear();  // v3 files are older than the items' state in a fix
      f.item_level.reset();
      rows.push_back(f);
      std::string rejected;
      for (const std::string& id : f.rejected) rejected += (rejected.empty() ? "" : ",") + id;
      const std::string json = i % 3 == 0 ? "'" + core::FixToJson(f) + "'" : "NULL";
      char values[512];
      std::snprintf(values, sizeof values,
                    "'%s', %.17g, %.17g, %.17g, %.17g, %.17g, %.17g, %.17g, %s, %d, '%s', %.17g, "
                    "'%s', %d, %s",
                    f.tag.c_str(), f.t, f.pos.x(), f.pos.y(), f.pos.z(), f.cov(0, 0), f.cov(0, 1),
                    f.cov(1, 1), f.zone.empty() ? "NULL" : ("'" + f.zone + "'").c_str(), f.anchors,
                    rejected.c_str(), f.residual, core::FixSourceName(f.source), f.filtered ? 1 : 0,
                    json.c_str());
      c.Exec(("INSERT INTO tracks (tag, t, x, y, z, cov_xx, cov_xy, cov_yy, zone, anchors, "
              "rejected, residual, source, filtered, json) VALUES (" +
              std::string(values) + ")")
                 .c_str(),
             "test");
    }
  }
  SqliteTrackStore store(path);
  EXPECT_EQ(store.CountFixes(), 151);
  std::vector<core::Fix> got;
  store.ScanTracks({}, 0, 2e9, [&](const core::Fix& f) {
    got.push_back(f);
    return true;
  });
  ASSERT_EQ(got.size(), rows.size());
  for (std::size_t i = 0; i < rows.size(); ++i) testing::ExpectSameFix(got[i], rows[i]);
  Connection c(path, Connection::Mode::kReadOnly, 1000);
  EXPECT_EQ(TableCount(c, "tracks"), 0);
  EXPECT_EQ(c.QueryInt("SELECT count(*) FROM track_chunks WHERE tag = 'agv-1'", "test"), 3);
}

TEST(Schema, AVersionOneFileIsMigratedAndKeepsItsRows) {
  TempDir dir;
  const std::string path = dir.File("v1.db");
  {
    // A file as the first release wrote it: version 1, no cov_zz, no raw_reports.
    Connection c(path, Connection::Mode::kReadWriteCreate, 1000);
    schema::MigrateTo(c, 1);
    EXPECT_EQ(schema::ReadVersion(c), 1);
    EXPECT_EQ(TableCount(c, "raw_reports"), 0);
    c.Exec(
        "INSERT INTO tracks (tag, t, x, y, z, cov_xx, cov_xy, cov_yy, zone, anchors, rejected, "
        "residual, source, filtered, recv_t) VALUES ('agv-1', 1765600000.5, 1.5, 2.5, 0.6, 0.01, "
        "0.002, 0.03, 'Z1', 4, 'BS2', 0.02, 'twr', 1, 1765600000.6);"
        "INSERT INTO tags (id, kind, first_seen, last_seen) VALUES "
        "('agv-1', 'agv', 1765600000.5, 1765600000.5);"
        "INSERT INTO items (tag, x, y, z, sigma, since, shelf, zone, updated) VALUES "
        "('pallet-1', 1, 2, 0.5, 0.04, 1765600000, 'R01', NULL, 1765600001);",
        "test");
  }
  SqliteTrackStore store(path);
  // v5: an item row from before has no state or level; it reads as at_rest with none.
  const std::optional<ItemRecord> item = store.Item("pallet-1");
  ASSERT_TRUE(item.has_value());
  EXPECT_EQ(item->shelf, "R01");
  EXPECT_EQ(item->state, "at_rest");
  EXPECT_FALSE(item->level.has_value());
  EXPECT_EQ(store.SchemaVersion(), SqliteTrackStore::CurrentSchemaVersion());
  const TrackPage page = store.Track("agv-1", 0, 2e9, 10);
  ASSERT_EQ(page.points.size(), 1u);
  const core::Fix& f = page.points[0];
  EXPECT_EQ(f.t, 1765600000.5);
  EXPECT_EQ(f.pos, core::Vec3(1.5, 2.5, 0.6));
  EXPECT_EQ(f.cov(0, 0), 0.01);
  EXPECT_EQ(f.cov(1, 0), 0.002);
  EXPECT_EQ(f.cov(1, 1), 0.03);
  EXPECT_EQ(f.cov(2, 2), 0.0);  // the new columns default to 0
  EXPECT_EQ(f.zone, "Z1");
  EXPECT_EQ(f.anchors, 4);
  EXPECT_EQ(f.rejected, std::vector<std::string>{"BS2"});
  EXPECT_EQ(f.source, core::FixSource::kTwr);
  EXPECT_TRUE(f.filtered);
  EXPECT_EQ(store.Tags().at(0).kind, "agv");
  // A row from before v3 has no stored JSON text: the track answer encodes it from its columns.
  std::string json;
  const TrackJsonPage json_page = store.AppendTrackPoints("agv-1", 0, 2e9, 10, &json);
  EXPECT_EQ(json_page.points, 1u);
  EXPECT_EQ(json, core::FixToJson(f));
  std::string ndjson;
  ExportRequest request;
  request.format = ExportFormat::kNdjson;
  ExportTracks(store, request, [&](std::string_view chunk) {
    ndjson.append(chunk);
    return true;
  });
  EXPECT_EQ(ndjson, core::FixToJson(f) + "\n");
  // And the new table works.
  WriteBatch b;
  b.raw.push_back(RawReport{1, "agv-1", 2, "twr", "{}"});
  store.Write(b);
}

TEST(Schema, MigratingTwiceChangesNothing) {
  TempDir dir;
  const std::string path = dir.File("twice.db");
  { SqliteTrackStore first(path); }
  SqliteTrackStore second(path);
  EXPECT_EQ(second.SchemaVersion(), SqliteTrackStore::CurrentSchemaVersion());
}

TEST(Schema, AFileFromANewerBuildIsRefused) {
  TempDir dir;
  const std::string path = dir.File("newer.db");
  { SqliteTrackStore store(path); }
  {
    Connection c(path, Connection::Mode::kReadWrite, 1000);
    c.Exec("UPDATE schema_version SET version = 99", "test");
  }
  try {
    SqliteTrackStore store(path);
    FAIL() << "opened a version 99 file";
  } catch (const DbError& e) {
    EXPECT_NE(std::string(e.what()).find("newer"), std::string::npos) << e.what();
  }
}

TEST(Schema, AFileThatIsNotADatabaseIsRefusedWithSqlitesMessage) {
  TempDir dir;
  const std::string path = dir.File("junk.db");
  {
    std::FILE* f = std::fopen(path.c_str(), "wb");
    ASSERT_NE(f, nullptr);
    const std::string junk(8192, 'x');
    std::fwrite(junk.data(), 1, junk.size(), f);
    std::fclose(f);
  }
  try {
    SqliteTrackStore store(path);
    FAIL() << "opened junk";
  } catch (const DbError& e) {
    EXPECT_EQ(e.code() & 0xff, 26);  // SQLITE_NOTADB
    EXPECT_NE(std::string(e.what()).find("sqlite error 26"), std::string::npos) << e.what();
  }
}

TEST(Schema, AnUncommittedTransactionRollsBackInItsDestructor) {
  TempDir dir;
  const std::string path = dir.File("tx.db");
  Connection c(path, Connection::Mode::kReadWriteCreate, 1000);
  c.Exec("CREATE TABLE x (v INTEGER)", "test");
  {
    sqlite::Transaction tx(c);
    c.Exec("INSERT INTO x VALUES (1)", "test");
  }
  EXPECT_EQ(c.QueryInt("SELECT count(*) FROM x", "test"), 0);
  {
    sqlite::Transaction tx(c);
    c.Exec("INSERT INTO x VALUES (1)", "test");
    tx.Commit();
  }
  EXPECT_EQ(c.QueryInt("SELECT count(*) FROM x", "test"), 1);
}

}  // namespace
}  // namespace rtls::db
