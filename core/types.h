// Basic value types shared by every part of the core. Units: metres, seconds.
#pragma once

#include <Eigen/Core>
#include <string>
#include <utility>

namespace rtls::core {

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Mat2 = Eigen::Matrix2d;
using Mat3 = Eigen::Matrix3d;

// Speed of light in air is within 0.03 % of vacuum; UWB ranging uses the vacuum value, as the
// DW1000 does.
inline constexpr double kSpeedOfLight = 299792458.0;

// The result of an operation on data that may be bad: ok, or a message naming what is wrong.
// Core code returns these instead of throwing (STYLE.md, Errors). [[nodiscard]]: a Status that
// nobody reads is an error nobody sees.
class [[nodiscard]] Status {
 public:
  Status() = default;
  static Status Ok() { return Status(); }
  static Status Error(std::string message) { return Status(std::move(message)); }
  bool ok() const { return message_.empty(); }
  explicit operator bool() const { return ok(); }
  const std::string& message() const { return message_; }

 private:
  explicit Status(std::string message) : message_(std::move(message)) {
    if (message_.empty()) message_ = "error";
  }
  std::string message_;
};

}  // namespace rtls::core
