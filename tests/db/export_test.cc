#include "db/export.h"

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <sstream>

#include "core/fix_json.h"
#include "db/sqlite_track_store.h"
#include "db_test_util.h"

namespace rtls::db {
namespace {

using testing::ExpectSameFix;
using testing::SampleFix;
using testing::TempDir;

constexpr double kT0 = 1765600000.125;

// Two tags written interleaved; the export must come out ordered by tag, then t.
std::vector<core::Fix> Stored() {
  std::vector<core::Fix> fixes;
  for (int i = 0; i < 40; ++i) {
    fixes.push_back(SampleFix("agv-2", kT0 + 0.1 * i, i));
    fixes.push_back(SampleFix("agv-1", kT0 + 0.1 * i, i + 1));
  }
  return fixes;
}

std::vector<core::Fix> Expected(const std::string& tag, double from, double to) {
  std::vector<core::Fix> out;
  for (const core::Fix& f : Stored()) {
    if ((tag.empty() || f.tag == tag) && f.t >= from && f.t <= to) out.push_back(f);
  }
  std::stable_sort(out.begin(), out.end(), [](const core::Fix& a, const core::Fix& b) {
    return a.tag != b.tag ? a.tag < b.tag : a.t < b.t;
  });
  return out;
}

class ExportTest : public ::testing::Test {
 protected:
  ExportTest() : store_(dir_.File("e.db")) {
    WriteBatch b;
    b.fixes = Stored();
    store_.Write(b);
  }
  std::string Run(ExportRequest request, ExportResult* result = nullptr) {
    std::string out;
    const ExportResult r = ExportTracks(store_, request, [&](std::string_view chunk) {
      out.append(chunk);
      return true;
    });
    if (result != nullptr) *result = r;
    return out;
  }
  TempDir dir_;
  SqliteTrackStore store_;
};

core::Fix FromJson(const nlohmann::json& j) {
  core::Fix f;
  f.tag = j.at("tag").get<std::string>();
  f.t = j.at("t").get<double>();
  f.pos = core::Vec3(j.at("x").get<double>(), j.at("y").get<double>(), j.at("z").get<double>());
  f.cov(0, 0) = j.at("cov")[0].get<double>();
  f.cov(0, 1) = f.cov(1, 0) = j.at("cov")[1].get<double>();
  f.cov(1, 1) = j.at("cov")[2].get<double>();
  f.zone = j.at("zone").is_null() ? "" : j.at("zone").get<std::string>();
  f.anchors = j.at("anchors").get<int>();
  f.rejected = j.at("rejected").get<std::vector<std::string>>();
  f.residual = j.at("residual").get<double>();
  const std::string source = j.at("source").get<std::string>();
  f.source = source == "twr"    ? core::FixSource::kTwr
             : source == "tdoa" ? core::FixSource::kTdoa
                                : core::FixSource::kRanges;
  f.filtered = j.at("filtered").get<bool>();
  if (j.contains("item")) {
    f.item_state = j.at("item").at("state").get<std::string>();
    if (!j.at("item").at("level").is_null()) f.item_level = j.at("item").at("level").get<int>();
  }
  return f;
}

std::vector<std::string> Split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::string field;
  std::istringstream in(s);
  while (std::getline(in, field, sep)) out.push_back(field);
  if (!s.empty() && s.back() == sep) out.push_back("");
  return out;
}

TEST_F(ExportTest, NdjsonIsOneContractFixALineEqualToTheStoredTrack) {
  ExportRequest request;
  request.format = ExportFormat::kNdjson;
  ExportResult result;
  const std::string text = Run(request, &result);
  const std::vector<core::Fix> expected = Expected("", -1e300, 1e300);
  std::istringstream in(text);
  std::string line;
  std::size_t n = 0;
  while (std::getline(in, line)) {
    ASSERT_LT(n, expected.size());
    const nlohmann::json j = nlohmann::json::parse(line);
    // Exactly the contract's members; v1.1 adds sigma_z to a fix solved in 3D (cov zz > 0), and
    // the extension `item` to an item's fix.
    EXPECT_EQ(j.size(), 12u + (core::HasSigmaZ(expected[n]) ? 1u : 0u) +
                            (expected[n].item_state.empty() ? 0u : 1u))
        << line;
    EXPECT_EQ(j.contains("sigma_z"), core::HasSigmaZ(expected[n])) << line;
    ExpectSameFix(FromJson(j), expected[n], /*full_cov=*/false);
    ++n;
  }
  EXPECT_EQ(n, expected.size());
  EXPECT_EQ(result.rows, static_cast<std::int64_t>(expected.size()));
  EXPECT_EQ(result.bytes, static_cast<std::int64_t>(text.size()));
  EXPECT_FALSE(result.aborted);
}

TEST_F(ExportTest, CsvHasTheContractsHeaderAndOneRowPerFix) {
  ExportRequest request;
  request.format = ExportFormat::kCsv;
  request.tags = {"agv-1"};
  request.from = kT0 + 1.0;
  request.to = kT0 + 2.0;
  const std::vector<std::string> lines = Split(Run(request), '\n');
  ASSERT_FALSE(lines.empty());
  EXPECT_EQ(lines[0], "tag,t,x,y,z,cov_xx,cov_xy,cov_yy,zone,anchors,residual,source,filtered");
  const std::vector<core::Fix> expected = Expected("agv-1", kT0 + 1.0, kT0 + 2.0);
  ASSERT_EQ(lines.size(), expected.size() + 2);  // header, rows, and "" after the last newline
  EXPECT_EQ(lines.back(), "");
  for (std::size_t i = 0; i < expected.size(); ++i) {
    const std::vector<std::string> f = Split(lines[i + 1], ',');
    ASSERT_EQ(f.size(), 13u) << lines[i + 1];
    core::Fix got;
    got.tag = f[0];
    got.t = std::stod(f[1]);
    got.pos = core::Vec3(std::stod(f[2]), std::stod(f[3]), std::stod(f[4]));
    got.cov(0, 0) = std::stod(f[5]);
    got.cov(0, 1) = got.cov(1, 0) = std::stod(f[6]);
    got.cov(1, 1) = std::stod(f[7]);
    got.zone = f[8];
    got.anchors = std::stoi(f[9]);
    got.residual = std::stod(f[10]);
    got.source = f[11] == "twr"    ? core::FixSource::kTwr
                 : f[11] == "tdoa" ? core::FixSource::kTdoa
                                   : core::FixSource::kRanges;
    got.filtered = f[12] == "true";
    // CSV does not carry `rejected` or an item's state and level (the contract's columns).
    got.rejected = expected[i].rejected;
    got.item_state = expected[i].item_state;
    got.item_level = expected[i].item_level;
    ExpectSameFix(got, expected[i], /*full_cov=*/false);
  }
}

TEST_F(ExportTest, GeoJsonIsAFeatureCollectionOfPointsInTheLocalFrame) {
  ExportRequest request;
  request.format = ExportFormat::kGeoJson;
  const nlohmann::json doc = nlohmann::json::parse(Run(request));
  EXPECT_EQ(doc.at("type"), "FeatureCollection");
  EXPECT_EQ(doc.at("frame").at("units"), "m");
  const std::vector<core::Fix> expected = Expected("", -1e300, 1e300);
  ASSERT_EQ(doc.at("features").size(), expected.size());
  for (std::size_t i = 0; i < expected.size(); ++i) {
    const nlohmann::json& feature = doc["features"][i];
    EXPECT_EQ(feature.at("type"), "Feature");
    EXPECT_EQ(feature.at("geometry").at("type"), "Point");
    const nlohmann::json& c = feature["geometry"]["coordinates"];
    ASSERT_EQ(c.size(), 3u);
    nlohmann::json flat = feature.at("properties");
    flat["x"] = c[0];
    flat["y"] = c[1];
    flat["z"] = c[2];
    ExpectSameFix(FromJson(flat), expected[i], /*full_cov=*/false);
  }
}

TEST_F(ExportTest, AnEmptySelectionIsStillAValidDocument) {
  ExportRequest request;
  request.tags = {"nobody"};
  request.format = ExportFormat::kGeoJson;
  const nlohmann::json doc = nlohmann::json::parse(Run(request));
  EXPECT_TRUE(doc.at("features").empty());
  request.format = ExportFormat::kCsv;
  EXPECT_EQ(Run(request),
            "tag,t,x,y,z,cov_xx,cov_xy,cov_yy,zone,anchors,residual,source,filtered\n");
  request.format = ExportFormat::kNdjson;
  EXPECT_EQ(Run(request), "");
}

TEST_F(ExportTest, OutputComesInChunksOfAboutTheRequestedSize) {
  ExportRequest request;
  request.format = ExportFormat::kNdjson;
  request.chunk_bytes = 1024;
  std::vector<std::size_t> sizes;
  std::string joined;
  ExportTracks(store_, request, [&](std::string_view chunk) {
    sizes.push_back(chunk.size());
    joined.append(chunk);
    return true;
  });
  ASSERT_GT(sizes.size(), 5u);
  // Each chunk but the last is handed on at the first row that takes it past 1024 bytes, and a row
  // here is < 400 bytes.
  for (std::size_t i = 0; i + 1 < sizes.size(); ++i) {
    EXPECT_GE(sizes[i], 1024u);
    EXPECT_LT(sizes[i], 1024u + 400u);
  }
  request.chunk_bytes = 64 * 1024;
  EXPECT_EQ(joined, Run(request));  // the chunking changes nothing in the bytes
}

TEST_F(ExportTest, AWriterThatReturnsFalseStopsTheExport) {
  ExportRequest request;
  request.chunk_bytes = 1024;
  int calls = 0;
  const ExportResult result = ExportTracks(store_, request, [&](std::string_view) {
    ++calls;
    return false;  // the client went away
  });
  EXPECT_EQ(calls, 1);
  EXPECT_TRUE(result.aborted);
  EXPECT_LT(result.rows, 80);
}

TEST_F(ExportTest, ATransformSeesEachTagsWholeSequenceInOrder) {
  ExportRequest request;
  request.format = ExportFormat::kNdjson;
  std::vector<std::string> seen_tags;
  request.transform = [&](std::vector<core::Fix>* track) {
    ASSERT_FALSE(track->empty());
    seen_tags.push_back(track->front().tag);
    for (std::size_t i = 1; i < track->size(); ++i) EXPECT_LT((*track)[i - 1].t, (*track)[i].t);
    EXPECT_EQ(track->size(), 40u);
    for (core::Fix& f : *track) f.filtered = true;  // e.g. a smoother's output
    track->resize(10);
  };
  ExportResult result;
  const std::string text = Run(request, &result);
  EXPECT_EQ(seen_tags, (std::vector<std::string>{"agv-1", "agv-2"}));
  EXPECT_EQ(result.rows, 20);
  EXPECT_EQ(text.find("\"filtered\":false"), std::string::npos);
}

TEST(ExportFormat, NamesAndContentTypesMatchTheContract) {
  EXPECT_EQ(ParseExportFormat("csv"), ExportFormat::kCsv);
  EXPECT_EQ(ParseExportFormat("geojson"), ExportFormat::kGeoJson);
  EXPECT_EQ(ParseExportFormat("ndjson"), ExportFormat::kNdjson);
  EXPECT_FALSE(ParseExportFormat("xml").has_value());
  EXPECT_STREQ(ExportContentType(ExportFormat::kNdjson), "application/x-ndjson");
  EXPECT_STREQ(ExportFormatName(ExportFormat::kGeoJson), "geojson");
}

}  // namespace
}  // namespace rtls::db
