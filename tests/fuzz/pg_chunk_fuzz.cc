// Fuzz target: a PostgreSQL store chunk's columns as the store reads them back
// (db::pg::StoredChunk, db/pg_chunk.h). The input is the three column texts, ts, ends and json,
// separated by newlines. A chunk that parses has increasing times and texts that tile its json
// with one ',' between them; one that does not is refused; nothing reads out of bounds.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>

#include "db/pg_chunk.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string input(reinterpret_cast<const char*>(data), size);
  const std::size_t a = input.find('\n');
  if (a == std::string::npos) return 0;
  const std::size_t b = input.find('\n', a + 1);
  if (b == std::string::npos) return 0;
  const std::string_view all(input);
  const std::string_view ts = all.substr(0, a), ends = all.substr(a + 1, b - a - 1),
                         json = all.substr(b + 1);
  rtls::db::pg::StoredChunk chunk;
  if (!chunk.Parse(ts, ends, json)) return 0;
  if (chunk.size() == 0) std::abort();
  std::size_t length = 0;
  for (std::size_t i = 0; i < chunk.size(); ++i) {
    if (i > 0 && !(chunk.t(i) > chunk.t(i - 1))) std::abort();
    const std::string_view text = chunk.text(i);
    if (text.empty() || text.data() < json.data() ||
        text.data() + text.size() > json.data() + json.size()) {
      std::abort();
    }
    length += text.size() + (i > 0 ? 1 : 0);
  }
  if (length != json.size()) std::abort();
  return 0;
}
