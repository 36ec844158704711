// LD_PRELOAD shim for tests/server/fault_test.cc: while the file named by RTLS_FAULT_EROFS_FLAG
// exists, file writes (pwrite64, ftruncate64, fdatasync: what SQLite's unix VFS calls) fail with
// EROFS, as on a filesystem remounted read-only (ext4's errors=remount-ro after an I/O error).
// Needs neither root nor a mount, so the test also runs as root, whom chmod would not stop.
// Sockets and stdout (write, send) are not touched.
#include <dlfcn.h>
#include <errno.h>
#include <stdlib.h>
#include <sys/types.h>
#include <unistd.h>

#include <cstring>

namespace {

bool ReadOnlyNow() {
  static const char* const flag = getenv("RTLS_FAULT_EROFS_FLAG");
  return flag != nullptr && access(flag, F_OK) == 0;
}

// The next definition of `name` (libc's), as a function pointer of type F.
template <typename F>
F Next(const char* name) {
  void* sym = dlsym(RTLD_NEXT, name);
  F f = nullptr;
  static_assert(sizeof f == sizeof sym, "function and object pointers differ in size");
  std::memcpy(&f, &sym, sizeof f);
  return f;
}

}  // namespace

extern "C" {

ssize_t pwrite64(int fd, const void* buf, size_t n, off64_t offset) {
  static const auto real = Next<ssize_t (*)(int, const void*, size_t, off64_t)>("pwrite64");
  if (ReadOnlyNow()) {
    errno = EROFS;
    return -1;
  }
  return real(fd, buf, n, offset);
}

int ftruncate64(int fd, off64_t length) noexcept {
  static const auto real = Next<int (*)(int, off64_t)>("ftruncate64");
  if (ReadOnlyNow()) {
    errno = EROFS;
    return -1;
  }
  return real(fd, length);
}

int fdatasync(int fd) {
  static const auto real = Next<int (*)(int)>("fdatasync");
  if (ReadOnlyNow()) {
    errno = EROFS;
    return -1;
  }
  return real(fd);
}

}  // extern "C"
