// Fuzz target: the store's text parsers outside SQL: a --store URI (db::ValidStoreUri and
// db::RedactStoreUri, db/open_track_store.h) and PostgreSQL's text form of a text[] as the
// PostgreSQL store reads its `rejected` column (db::pg::ParseTextArray, db/pg.h). A URI is
// valid with one of the schemes or refused with a reason; redacting is idempotent and never
// grows the URI by more than its "***". An array reads to elements that write back
// (AppendArrayLiteral) to a literal that reads to the same elements; nothing reads out of bounds.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>
#include <vector>

#include "db/open_track_store.h"
#include "db/pg.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);

  std::string why;
  if (rtls::db::ValidStoreUri(text, &why)) {
    const bool sqlite = text.rfind("sqlite:", 0) == 0 && text.size() > 7;
    const bool pg = text.rfind("postgresql://", 0) == 0 || text.rfind("postgres://", 0) == 0;
    if (!sqlite && !pg) std::abort();
  } else if (why.empty()) {
    std::abort();
  }
  const std::string redacted = rtls::db::RedactStoreUri(text);
  if (redacted.size() > text.size() + 3) std::abort();
  if (rtls::db::RedactStoreUri(redacted) != redacted) std::abort();

  const std::vector<std::string> elements = rtls::db::pg::ParseTextArray(text);
  std::string literal;
  rtls::db::pg::AppendArrayLiteral(elements, &literal);
  if (rtls::db::pg::ParseTextArray(literal) != elements) std::abort();
  return 0;
}
