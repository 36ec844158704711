// Blocking WebSocket client on Boost.Beast whose every operation has a timeout (async operations on
// a tcp_stream with an expiry, run on a private io_context), so a stuck server fails the load run
// instead of hanging it. One thread per client.
#pragma once

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <optional>
#include <string>

namespace rtls::load {

class BlockingWs {
 public:
  // Connects to host:port and handshakes on `target`; on failure `error` says why.
  bool Connect(const std::string& host, int port, const std::string& target,
               const std::string& bearer, std::string* error) {
    namespace beast = boost::beast;
    namespace websocket = beast::websocket;
    boost::asio::ip::tcp::resolver resolver(ioc_);
    beast::error_code ec;
    const auto endpoints = resolver.resolve(host, std::to_string(port), ec);
    if (ec) return Fail("resolve " + host + ": " + ec.message(), error);
    Lowest().expires_after(std::chrono::seconds(5));
    Lowest().connect(endpoints, ec);
    if (ec)
      return Fail("connect " + host + ":" + std::to_string(port) + ": " + ec.message(), error);
    Lowest().socket().set_option(boost::asio::ip::tcp::no_delay(true), ec);
    if (!bearer.empty()) {
      ws_.set_option(websocket::stream_base::decorator([bearer](websocket::request_type& req) {
        req.set(beast::http::field::authorization, "Bearer " + bearer);
      }));
    }
    ws_.read_message_max(256u << 20);
    bool done = false;
    Lowest().expires_after(std::chrono::seconds(5));
    ws_.async_handshake(host + ":" + std::to_string(port), target, [&](beast::error_code e) {
      ec = e;
      done = true;
    });
    Run();
    if (!done || ec) return Fail("WebSocket handshake " + target + ": " + ec.message(), error);
    ws_.text(true);
    return true;
  }

  // The next message, or nullopt after `timeout` or an error (`error` says which).
  std::optional<std::string> Read(std::chrono::milliseconds timeout, std::string* error) {
    namespace beast = boost::beast;
    beast::error_code ec;
    bool done = false;
    Lowest().expires_after(timeout);
    ws_.async_read(buffer_, [&](beast::error_code e, std::size_t) {
      ec = e;
      done = true;
    });
    Run();
    if (!done || ec) {
      if (error != nullptr) *error = ec ? ec.message() : "no answer";
      return std::nullopt;
    }
    std::string text = beast::buffers_to_string(buffer_.data());
    buffer_.consume(buffer_.size());
    return text;
  }

  bool Write(const std::string& text, std::string* error) {
    namespace beast = boost::beast;
    beast::error_code ec;
    bool done = false;
    Lowest().expires_after(std::chrono::seconds(10));
    ws_.async_write(boost::asio::buffer(text), [&](beast::error_code e, std::size_t) {
      ec = e;
      done = true;
    });
    Run();
    if (!done || ec) {
      if (error != nullptr) *error = ec ? ec.message() : "write did not finish";
      return false;
    }
    return true;
  }

  // Safe from another thread: closes the socket on this client's own io_context, so that a Read
  // blocked in it returns (at once, or at its next call).
  void CloseFromAnyThread() {
    boost::asio::post(ioc_, [this] { Close(); });
  }

  void Close() {
    boost::beast::error_code ec;
    Lowest().socket().shutdown(boost::asio::ip::tcp::socket::shutdown_both, ec);
    Lowest().close();
  }

 private:
  static bool Fail(const std::string& why, std::string* error) {
    if (error != nullptr) *error = why;
    return false;
  }
  boost::beast::tcp_stream& Lowest() { return boost::beast::get_lowest_layer(ws_); }
  void Run() {
    ioc_.restart();
    ioc_.run();
  }

  boost::asio::io_context ioc_;
  boost::beast::websocket::stream<boost::beast::tcp_stream> ws_{ioc_};
  boost::beast::flat_buffer buffer_;
};

}  // namespace rtls::load
