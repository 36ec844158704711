#include "core/site.h"

namespace rtls::core {

const char* TagKindName(TagKind kind) {
  switch (kind) {
    case TagKind::kAgv: return "agv";
    case TagKind::kItem: return "item";
    case TagKind::kPerson: return "person";
    case TagKind::kReference: return "reference";
    case TagKind::kUnknown: return "unknown";
  }
  return "unknown";
}

int Site::AnchorIndex(const std::string& id) const {
  for (size_t i = 0; i < anchors.size(); ++i) {
    if (anchors[i].id == id) return static_cast<int>(i);
  }
  return -1;
}

const TagInfo* Site::FindTag(const std::string& id) const {
  for (const TagInfo& tag : tags) {
    if (tag.id == id) return &tag;
  }
  return nullptr;
}

}  // namespace rtls::core
