// Fuzz target: the store URI of --store (db::ValidStoreUri and db::RedactStoreUri,
// db/open_track_store.h). A URI is valid with one of the schemes or refused with a reason;
// redacting is idempotent and grows the URI by at most a "***" a password; nothing reads out of
// bounds. (The PostgreSQL store reads a fix back from its JSON text with chunk::ParseFixJson,
// which the chunk target covers.)
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>

#include "db/open_track_store.h"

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
  std::size_t passwords = 1;  // user:PASSWORD@ and each password= parameter
  for (std::size_t p = text.find("password="); p != std::string::npos;
       p = text.find("password=", p + 1)) {
    ++passwords;
  }
  if (redacted.size() > text.size() + 3 * passwords) std::abort();
  if (rtls::db::RedactStoreUri(redacted) != redacted) std::abort();
  return 0;
}
