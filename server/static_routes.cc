// The web page's files at "/" from web_root (none when it is "" or not a folder).
#include <sys/stat.h>

#include <string>

#include "server/routes.h"

namespace rtls::server {
namespace {

bool IsDirectory(const std::string& path) {
  struct stat st {};
  return !path.empty() && stat(path.c_str(), &st) == 0 && S_ISDIR(st.st_mode);
}

}  // namespace

void RegisterStaticRoutes(const RouteContext& rc) {
  httplib::Server& svr = *rc.svr;
  svr.set_file_extension_and_mimetype_mapping("mjs", "text/javascript");
  svr.set_file_extension_and_mimetype_mapping("js", "text/javascript");
  svr.set_file_extension_and_mimetype_mapping("map", "application/json");
  svr.set_file_extension_and_mimetype_mapping("geojson", "application/geo+json");
  svr.set_file_extension_and_mimetype_mapping("webmanifest", "application/manifest+json");
  svr.set_file_extension_and_mimetype_mapping("ico", "image/x-icon");
  svr.set_file_extension_and_mimetype_mapping("woff2", "font/woff2");
  // httplib refuses paths with ".." segments itself (detail::is_valid_path) before the mount.
  if (IsDirectory(rc.ctx->web_root)) {
    svr.set_mount_point("/", rc.ctx->web_root,
                        {{"Cache-Control", "no-cache"}, {"X-Content-Type-Options", "nosniff"}});
  }
}

}  // namespace rtls::server
