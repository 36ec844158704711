#include "db/track_chunk.h"

#include <lz4.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstring>
#include <iterator>
#include <limits>
#include <string>

#include "core/fix_json.h"
#include "db/error.h"

namespace rtls::db::chunk {
namespace {

// The item states a record names by number (index 0: none, not an item's fix).
constexpr const char* kItemStates[] = {"", "settling", "at_rest", "moving"};

// The number of an item state in a record; -1 for a name that is none of them.
int ItemStateCode(const std::string& state) {
  for (std::size_t i = 0; i < std::size(kItemStates); ++i) {
    if (state == kItemStates[i]) return static_cast<int>(i);
  }
  return -1;
}

constexpr std::size_t kHeader = 1 + 4;      // format, n
constexpr std::size_t kIndexEntry = 8 + 4;  // t, end

template <typename T>
void Put(T v, std::string* out) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  out->append(b, sizeof(T));
}

template <typename T>
T Load(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return v;
}

// Reads a T from the front of *in; false when too short.
template <typename T>
bool Take(std::string_view* in, T* v) {
  if (in->size() < sizeof(T)) return false;
  std::memcpy(v, in->data(), sizeof(T));
  in->remove_prefix(sizeof(T));
  return true;
}

bool TakeString(std::string_view* in, std::size_t n, std::string* s) {
  if (in->size() < n) return false;
  s->assign(in->data(), n);
  in->remove_prefix(n);
  return true;
}

void PutName(std::string_view s, std::size_t max, const char* what, std::string* out) {
  if (s.size() > max) {
    throw DbError(0, std::string("cannot store a ") + what + " of " + std::to_string(s.size()) +
                         " bytes (at most " + std::to_string(max) + ")");
  }
  if (max > 255) {
    Put(static_cast<std::uint16_t>(s.size()), out);
  } else {
    Put(static_cast<std::uint8_t>(s.size()), out);
  }
  out->append(s);
}

}  // namespace

void Builder::Clear() {
  ts_.clear();
  ends_.clear();
  texts_.clear();
}

void Builder::Add(double t, std::string_view json) {
  texts_.append(json);
  ts_.push_back(t);
  ends_.push_back(static_cast<std::uint32_t>(texts_.size()));
}

std::string_view Builder::Finish(bool compress) {
  out_.clear();
  const std::size_t index_end = kHeader + ts_.size() * kIndexEntry;
  const int bound = LZ4_compressBound(static_cast<int>(texts_.size()));
  out_.reserve(index_end + 4 + static_cast<std::size_t>(std::max(bound, 0)) + texts_.size());
  Put(compress ? kFormatLz4 : kFormatPlain, &out_);
  Put(static_cast<std::uint32_t>(ts_.size()), &out_);
  for (std::size_t i = 0; i < ts_.size(); ++i) {
    Put(ts_[i], &out_);
    Put(ends_[i], &out_);
  }
  if (compress && bound > 0) {
    Put(static_cast<std::uint32_t>(texts_.size()), &out_);
    out_.resize(index_end + 4 + static_cast<std::size_t>(bound));
    const int n = LZ4_compress_default(texts_.data(), out_.data() + index_end + 4,
                                       static_cast<int>(texts_.size()), bound);
    if (n > 0 && static_cast<std::size_t>(n) + 4 < texts_.size()) {
      out_.resize(index_end + 4 + static_cast<std::size_t>(n));
      return out_;
    }
    out_.resize(index_end);  // no gain: plain
  }
  out_[0] = static_cast<char>(kFormatPlain);
  out_.append(texts_);
  return out_;
}

bool View::Parse(std::string_view bytes) {
  n_ = 0;
  if (bytes.size() < kHeader) return false;
  const auto format = static_cast<std::uint8_t>(bytes[0]);
  if (format != kFormatPlain && format != kFormatLz4) return false;
  const std::uint32_t n = Load<std::uint32_t>(bytes.data() + 1);
  const std::size_t index_bytes = static_cast<std::size_t>(n) * kIndexEntry;
  if ((bytes.size() - kHeader) < index_bytes) return false;
  index_ = bytes.data() + kHeader;
  const char* after_index = index_ + index_bytes;
  std::size_t rest = bytes.size() - kHeader - index_bytes;
  if (format == kFormatPlain) {
    texts_ = after_index;
    texts_size_ = rest;
  } else {
    if (rest < 4) return false;
    const std::uint32_t size = Load<std::uint32_t>(after_index);
    // A chunk of a few dozen texts is a few kB; a stated size far beyond any is a damaged one.
    if (size > (std::uint32_t{64} << 20) || rest - 4 > static_cast<std::size_t>(INT32_MAX)) {
      return false;
    }
    inflated_.resize(size);
    const int got = LZ4_decompress_safe(after_index + 4, inflated_.data(),
                                        static_cast<int>(rest - 4), static_cast<int>(size));
    if (got < 0 || static_cast<std::uint32_t>(got) != size) return false;
    texts_ = inflated_.data();
    texts_size_ = size;
  }
  // Ends must grow and stay inside the texts, times must increase: checked once here, so t() and
  // text() need no checks.
  std::uint32_t prev_end = 0;
  double prev_t = -std::numeric_limits<double>::infinity();
  for (std::uint32_t i = 0; i < n; ++i) {
    const double t = Load<double>(index_ + i * kIndexEntry);
    const std::uint32_t end = Load<std::uint32_t>(index_ + i * kIndexEntry + 8);
    if (!(t > prev_t) || end < prev_end || end > texts_size_) return false;
    prev_t = t;
    prev_end = end;
  }
  n_ = n;
  return true;
}

double View::t(std::size_t i) const { return Load<double>(index_ + i * kIndexEntry); }

std::string_view View::text(std::size_t i) const {
  const std::uint32_t begin = i == 0 ? 0 : Load<std::uint32_t>(index_ + (i - 1) * kIndexEntry + 8);
  const std::uint32_t end = Load<std::uint32_t>(index_ + i * kIndexEntry + 8);
  return std::string_view(texts_ + begin, end - begin);
}

std::size_t View::LowerBound(double t) const {
  std::size_t lo = 0, hi = n_;
  while (lo < hi) {
    const std::size_t mid = lo + (hi - lo) / 2;
    if (this->t(mid) < t) {
      lo = mid + 1;
    } else {
      hi = mid;
    }
  }
  return lo;
}

void AppendRecord(const core::Fix& f, std::string* out) {
  PutName(f.tag, 0xffff, "tag id", out);
  for (const double v :
       {f.t, f.pos.x(), f.pos.y(), f.pos.z(), f.cov(0, 0), f.cov(0, 1), f.cov(1, 1)}) {
    Put(v, out);
  }
  PutName(f.zone, 0xff, "zone id", out);
  Put(static_cast<std::int32_t>(f.anchors), out);
  if (f.rejected.size() > 0xff) throw DbError(0, "cannot store more than 255 rejected anchors");
  Put(static_cast<std::uint8_t>(f.rejected.size()), out);
  for (const std::string& id : f.rejected) PutName(id, 0xff, "rejected anchor id", out);
  Put(f.residual, out);
  Put(static_cast<std::uint8_t>(f.source), out);
  // Bit 0: filtered; bit 1: a z variance follows (a fix solved in 3D, contract v1.1 sigma_z);
  // bit 2: an item's state and level follow.
  const bool zz = core::HasSigmaZ(f);
  const int state = ItemStateCode(f.item_state);
  if (state < 0) throw DbError(0, "cannot store the item state \"" + f.item_state + "\"");
  const bool item = !f.item_state.empty();
  Put(static_cast<std::uint8_t>((f.filtered ? 1 : 0) | (zz ? 2 : 0) | (item ? 4 : 0)), out);
  if (zz) Put(f.cov(2, 2), out);
  if (item) {
    if (f.item_level && (*f.item_level < 0 || *f.item_level > 0x7fff)) {
      throw DbError(0, "cannot store the item level " + std::to_string(*f.item_level));
    }
    Put(static_cast<std::uint8_t>(state), out);
    Put(static_cast<std::int16_t>(f.item_level ? *f.item_level : -1), out);
  }
}

bool ReadRecord(std::string_view* in, core::Fix* f) {
  std::uint16_t tag_len = 0;
  if (!Take(in, &tag_len) || !TakeString(in, tag_len, &f->tag)) return false;
  double v[7];
  for (double& x : v) {
    if (!Take(in, &x)) return false;
  }
  f->t = v[0];
  f->pos = core::Vec3(v[1], v[2], v[3]);
  f->cov << v[4], v[5], 0.0, v[5], v[6], 0.0, 0.0, 0.0, 0.0;
  std::uint8_t zone_len = 0;
  if (!Take(in, &zone_len) || !TakeString(in, zone_len, &f->zone)) return false;
  std::int32_t anchors = 0;
  std::uint8_t n_rejected = 0;
  if (!Take(in, &anchors) || !Take(in, &n_rejected)) return false;
  f->anchors = anchors;
  f->rejected.resize(n_rejected);
  for (std::string& id : f->rejected) {
    std::uint8_t len = 0;
    if (!Take(in, &len) || !TakeString(in, len, &id)) return false;
  }
  std::uint8_t source = 0, filtered = 0;
  if (!Take(in, &f->residual) || !Take(in, &source) || !Take(in, &filtered)) return false;
  if (source > static_cast<std::uint8_t>(core::FixSource::kPosition) || filtered > 7) return false;
  f->source = static_cast<core::FixSource>(source);
  f->filtered = (filtered & 1) != 0;
  if (filtered & 2) {
    double zz = 0.0;
    if (!Take(in, &zz) || !std::isfinite(zz) || !(zz >= std::numeric_limits<double>::min())) {
      return false;
    }
    f->cov(2, 2) = zz;
  }
  f->item_state.clear();
  f->item_level.reset();
  if (filtered & 4) {
    std::uint8_t state = 0;
    std::int16_t level = 0;
    if (!Take(in, &state) || !Take(in, &level) || state < 1 || state >= std::size(kItemStates) ||
        level < -1) {
      return false;
    }
    f->item_state = kItemStates[state];
    if (level >= 0) f->item_level = level;
  }
  return true;
}

namespace {

// A cursor over the text ParseFixJson reads.
class Reader {
 public:
  explicit Reader(std::string_view s) : p_(s.data()), end_(s.data() + s.size()) {}

  bool Lit(std::string_view lit) {
    if (static_cast<std::size_t>(end_ - p_) < lit.size() ||
        std::memcmp(p_, lit.data(), lit.size()) != 0) {
      return false;
    }
    p_ += lit.size();
    return true;
  }

  bool Number(double* v) {
    if (Lit("null")) {
      *v = std::numeric_limits<double>::quiet_NaN();
      return true;
    }
    const auto res = std::from_chars(p_, end_, *v);
    if (res.ec != std::errc() || res.ptr == p_) return false;
    p_ = res.ptr;
    return true;
  }

  bool Int(int* v) {
    const auto res = std::from_chars(p_, end_, *v);
    if (res.ec != std::errc() || res.ptr == p_) return false;
    p_ = res.ptr;
    return true;
  }

  // A JSON string with the escapes AppendJsonString writes.
  bool String(std::string* s) {
    if (!Lit("\"")) return false;
    s->clear();
    for (;;) {
      const char* q = p_;
      while (q < end_ && *q != '"' && *q != '\\') ++q;
      s->append(p_, q);
      p_ = q;
      if (p_ == end_) return false;
      if (*p_++ == '"') return true;
      if (p_ == end_) return false;
      const char e = *p_++;
      switch (e) {
        case '"':
          s->push_back('"');
          break;
        case '\\':
          s->push_back('\\');
          break;
        case 'n':
          s->push_back('\n');
          break;
        case 'r':
          s->push_back('\r');
          break;
        case 't':
          s->push_back('\t');
          break;
        case 'u': {
          unsigned code = 0;
          if (end_ - p_ < 4) return false;
          const auto res = std::from_chars(p_, p_ + 4, code, 16);
          if (res.ptr != p_ + 4 || code > 0x1f) return false;  // only control characters
          s->push_back(static_cast<char>(code));
          p_ += 4;
          break;
        }
        default:
          return false;
      }
    }
  }

  bool AtEnd() const { return p_ == end_; }

 private:
  const char* p_;
  const char* end_;
};

}  // namespace

bool ParseFixJson(std::string_view json, core::Fix* f) {
  Reader r(json);
  double x = 0, y = 0, z = 0, xx = 0, xy = 0, yy = 0;
  if (!r.Lit("{\"tag\":") || !r.String(&f->tag) || !r.Lit(",\"t\":") || !r.Number(&f->t) ||
      !r.Lit(",\"x\":") || !r.Number(&x) || !r.Lit(",\"y\":") || !r.Number(&y) ||
      !r.Lit(",\"z\":") || !r.Number(&z)) {
    return false;
  }
  double zz = 0.0;
  if (r.Lit(",\"sigma_z\":")) {
    double sz = 0.0;
    if (!r.Number(&sz) || !std::isfinite(sz) || !(sz > 0.0)) return false;
    zz = sz * sz;
    if (!std::isfinite(zz) || !(zz >= std::numeric_limits<double>::min())) return false;
  }
  if (!r.Lit(",\"cov\":[") || !r.Number(&xx) || !r.Lit(",") || !r.Number(&xy) || !r.Lit(",") ||
      !r.Number(&yy) || !r.Lit("],\"zone\":")) {
    return false;
  }
  f->pos = core::Vec3(x, y, z);
  f->cov << xx, xy, 0.0, xy, yy, 0.0, 0.0, 0.0, zz;
  if (r.Lit("null")) {
    f->zone.clear();
  } else if (!r.String(&f->zone)) {
    return false;
  }
  if (!r.Lit(",\"anchors\":") || !r.Int(&f->anchors) || !r.Lit(",\"rejected\":[")) return false;
  std::size_t n = 0;
  if (!r.Lit("]")) {
    do {
      if (n == f->rejected.size()) f->rejected.emplace_back();
      if (!r.String(&f->rejected[n++])) return false;
    } while (r.Lit(","));
    if (!r.Lit("]")) return false;
  }
  f->rejected.resize(n);
  if (!r.Lit(",\"residual\":") || !r.Number(&f->residual) || !r.Lit(",\"source\":\"")) {
    return false;
  }
  if (r.Lit("ranges\"")) {
    f->source = core::FixSource::kRanges;
  } else if (r.Lit("twr\"")) {
    f->source = core::FixSource::kTwr;
  } else if (r.Lit("tdoa\"")) {
    f->source = core::FixSource::kTdoa;
  } else if (r.Lit("position\"")) {
    f->source = core::FixSource::kPosition;
  } else {
    return false;
  }
  if (r.Lit(",\"filtered\":true")) {
    f->filtered = true;
  } else if (r.Lit(",\"filtered\":false")) {
    f->filtered = false;
  } else {
    return false;
  }
  f->item_state.clear();
  f->item_level.reset();
  if (r.Lit(",\"item\":{\"state\":")) {
    if (!r.String(&f->item_state) || f->item_state.empty() || ItemStateCode(f->item_state) < 0 ||
        !r.Lit(",\"level\":")) {
      return false;
    }
    if (!r.Lit("null")) {
      int level = -1;
      if (!r.Int(&level) || level < 0 || level > 0x7fff) return false;
      f->item_level = level;
    }
    if (!r.Lit("}")) return false;
  }
  return r.Lit("}") && r.AtEnd();
}

}  // namespace rtls::db::chunk
