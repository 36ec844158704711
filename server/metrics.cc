#include "server/metrics.h"

#include "core/fix_json.h"

namespace rtls::server {

void AppendMetric(const char* name, const char* type, const char* help, double value,
                  std::string* out) {
  *out += "# HELP ";
  *out += name;
  *out += ' ';
  *out += help;
  *out += "\n# TYPE ";
  *out += name;
  *out += ' ';
  *out += type;
  *out += '\n';
  *out += name;
  *out += ' ';
  core::AppendJsonNumber(value, out);  // shortest round-trip text; Prometheus reads it as a float
  *out += '\n';
}

}  // namespace rtls::server
