// Drives Debian's headless chromium from a test through the DevTools
// protocol over a pipe (--remote-debugging-pipe: NUL-terminated JSON on fds
// 3 and 4), for tests of the monitor page:
//
//   HeadlessBrowser browser;                  // finds chromium
//   ASSERT_TRUE(browser.found()) << browser.missing_message();
//   browser.start();                          // launches it (own profile dir)
//   auto page = browser.open("http://127.0.0.1:8080/");
//   ASSERT_TRUE(page.wait_for("document.getElementById('round').textContent > 0", 10s));
//   const std::string dom = page.dom();       // outerHTML now
//   const std::vector<uint8_t> png = page.screenshot();
//
// Why not `chromium --dump-dom --virtual-time-budget=...`: virtual time does
// not advance while a fetch is pending, and a server-sent-events stream is
// always pending, so a page that streams never finishes; --timeout dumps at
// an arbitrary point. Polling the live page is deterministic.
//
// Chromium is $DXCT_CHROMIUM when set, else /usr/bin/chromium (the Debian
// package `chromium`, installed by scripts/setup.sh). It runs in its own
// process group with a temporary --user-data-dir; the destructor closes it,
// kills that group (by its id) and removes the directory. POSIX only.
// Used by tests/web/test_monitor_browser.cpp.
#pragma once

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

namespace dxct::test_support {

// Standard base64 (RFC 4648) to bytes; whitespace and padding ignored.
inline std::vector<uint8_t> decode_base64(const std::string& text) {
  std::vector<uint8_t> out;
  out.reserve(text.size() * 3 / 4);
  uint32_t bits = 0;
  int count = 0;
  for (const char c : text) {
    int v;
    if (c >= 'A' && c <= 'Z') v = c - 'A';
    else if (c >= 'a' && c <= 'z') v = c - 'a' + 26;
    else if (c >= '0' && c <= '9') v = c - '0' + 52;
    else if (c == '+') v = 62;
    else if (c == '/') v = 63;
    else continue;
    bits = (bits << 6) | static_cast<uint32_t>(v);
    if (++count == 4) {
      out.push_back(static_cast<uint8_t>(bits >> 16));
      out.push_back(static_cast<uint8_t>(bits >> 8));
      out.push_back(static_cast<uint8_t>(bits));
      bits = 0;
      count = 0;
    }
  }
  if (count == 3) {
    out.push_back(static_cast<uint8_t>(bits >> 10));
    out.push_back(static_cast<uint8_t>(bits >> 2));
  } else if (count == 2) {
    out.push_back(static_cast<uint8_t>(bits >> 4));
  }
  return out;
}

class HeadlessBrowser {
 public:
  using Json = nlohmann::json;
  using Milliseconds = std::chrono::milliseconds;

  struct WindowSize {
    int width = 1280;
    int height = 900;
  };

  HeadlessBrowser() {
    if (const char* env = std::getenv("DXCT_CHROMIUM"); env && *env)
      path_ = env;
    else
      path_ = "/usr/bin/chromium";
  }
  ~HeadlessBrowser() { close(); }
  HeadlessBrowser(const HeadlessBrowser&) = delete;
  HeadlessBrowser& operator=(const HeadlessBrowser&) = delete;

  const std::string& path() const { return path_; }
  bool found() const { return ::access(path_.c_str(), X_OK) == 0; }
  std::string missing_message() const {
    return "chromium not found at " + path_ +
           " (or not executable): install the Debian package `chromium` "
           "(apt-get install chromium; scripts/setup.sh installs it), or set "
           "DXCT_CHROMIUM to a chromium binary";
  }

  // Launches chromium (pages of `size`, 1280 x 900 by default); throws
  // std::runtime_error when it does not answer.
  void start() { start(WindowSize{}); }
  void start(WindowSize size) {
    if (pid_ > 0) throw std::logic_error("HeadlessBrowser::start() called twice");
    size_ = size;
    std::random_device device;
    profile_ = std::filesystem::temp_directory_path() /
               ("dxct_chromium_" + std::to_string(::getpid()) + "_" + std::to_string(device()));
    std::filesystem::create_directories(profile_);
    const std::filesystem::path err_file = profile_ / "stderr.txt";
    std::vector<std::string> argv = {
        path_,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--no-first-run",
        "--no-default-browser-check",
        "--disable-extensions",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
        "--mute-audio",
        "--force-color-profile=srgb",
        "--force-device-scale-factor=1",
        "--window-size=" + std::to_string(size.width) + "," + std::to_string(size.height),
        "--remote-debugging-pipe",
        "--user-data-dir=" + profile_.string(),
        "about:blank",
    };
    int fds[2];
    if (::socketpair(AF_UNIX, SOCK_STREAM, 0, fds) != 0)
      throw std::runtime_error("socketpair() failed: " + std::string(std::strerror(errno)));
    const pid_t pid = ::fork();
    if (pid < 0) throw std::runtime_error("fork() failed");
    if (pid == 0) {
      ::setpgid(0, 0);  // own group, so its helper processes go with it
      // Chromium reads commands from fd 3 and writes answers to fd 4.
      ::dup2(fds[1], 3);
      ::dup2(fds[1], 4);
      const int null_fd = ::open("/dev/null", O_RDONLY);
      if (null_fd >= 0) ::dup2(null_fd, STDIN_FILENO);
      const int err = ::open(err_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      if (err >= 0) {
        ::dup2(err, STDOUT_FILENO);
        ::dup2(err, STDERR_FILENO);
      }
      for (int fd = 5; fd < 1024; ++fd) ::close(fd);
      if (fds[1] != 3 && fds[1] != 4) ::close(fds[1]);
      std::vector<char*> cargv;
      for (auto& a : argv) cargv.push_back(a.data());
      cargv.push_back(nullptr);
      ::execv(path_.c_str(), cargv.data());
      ::_exit(127);
    }
    ::setpgid(pid, pid);
    ::close(fds[1]);
    pid_ = pid;
    fd_ = fds[0];
    // The first answer proves it runs.
    command("Browser.getVersion", Json::object(), "", Milliseconds(15000));
  }

  // One page (a tab) of the browser.
  class Page {
   public:
    Page(HeadlessBrowser& browser, std::string target_id, std::string session_id)
        : browser_(&browser), target_id_(std::move(target_id)), session_(std::move(session_id)) {}

    // The value of a JavaScript expression (returnByValue); throws when it throws.
    Json evaluate(const std::string& expression, Milliseconds limit = Milliseconds(5000)) {
      const Json answer = browser_->command(
          "Runtime.evaluate", {{"expression", expression}, {"returnByValue", true}}, session_,
          limit);
      if (answer.contains("exceptionDetails"))
        throw std::runtime_error("page script `" + expression +
                                 "` threw: " + answer["exceptionDetails"].dump());
      return answer["result"].value("value", Json());
    }

    // Polls `expression` every 50 ms until it is truthy; false after `limit`.
    // While it throws (e.g. the page is still loading) it counts as false.
    bool wait_for(const std::string& expression, Milliseconds limit) {
      const std::string guarded =
          "(() => { try { return !!(" + expression + "); } catch (e) { return false; } })()";
      const auto deadline = std::chrono::steady_clock::now() + limit;
      while (true) {
        if (evaluate(guarded) == true) return true;
        if (std::chrono::steady_clock::now() >= deadline) return false;
        std::this_thread::sleep_for(Milliseconds(50));
      }
    }

    // The document's HTML as it is now (what --dump-dom prints).
    std::string dom() { return evaluate("document.documentElement.outerHTML").get<std::string>(); }

    // A PNG of the viewport.
    std::vector<uint8_t> screenshot() {
      const Json answer =
          browser_->command("Page.captureScreenshot", {{"format", "png"}}, session_,
                            Milliseconds(10000));
      return decode_base64(answer.at("data").get<std::string>());
    }

    void close() {
      if (!browser_) return;
      browser_->command("Target.closeTarget", {{"targetId", target_id_}}, "",
                        Milliseconds(5000));
      browser_ = nullptr;
    }

   private:
    HeadlessBrowser* browser_;
    std::string target_id_;
    std::string session_;
  };

  // Opens `url` in a new tab of the window size given to start().
  Page open(const std::string& url) {
    const Json target =
        command("Target.createTarget", {{"url", "about:blank"}}, "", Milliseconds(10000));
    const std::string target_id = target.at("targetId");
    const Json attached = command("Target.attachToTarget",
                                  {{"targetId", target_id}, {"flatten", true}}, "",
                                  Milliseconds(10000));
    const std::string session = attached.at("sessionId");
    command("Emulation.setDeviceMetricsOverride",
            {{"width", size_.width},
             {"height", size_.height},
             {"deviceScaleFactor", 1},
             {"mobile", false}},
            session, Milliseconds(5000));
    command("Page.navigate", {{"url", url}}, session, Milliseconds(10000));
    return Page(*this, target_id, session);
  }

  // Sends one DevTools command (to `session`, or the browser when empty) and
  // returns its result; throws on an error answer, a timeout or a dead browser.
  Json command(const std::string& method, const Json& params, const std::string& session,
               Milliseconds limit) {
    if (fd_ < 0) throw std::logic_error("HeadlessBrowser: start() first");
    const int id = ++next_id_;
    Json message = {{"id", id}, {"method", method}, {"params", params}};
    if (!session.empty()) message["sessionId"] = session;
    std::string text = message.dump();
    text.push_back('\0');
    for (size_t sent = 0; sent < text.size();) {
      const ssize_t n = ::send(fd_, text.data() + sent, text.size() - sent, MSG_NOSIGNAL);
      if (n < 0) {
        if (errno == EINTR) continue;
        throw std::runtime_error("chromium went away (" + method + "): " + stderr_tail());
      }
      sent += static_cast<size_t>(n);
    }
    const auto deadline = std::chrono::steady_clock::now() + limit;
    while (true) {
      // Answers and events are NUL-terminated; events (no "id") are skipped.
      for (size_t end; (end = inbox_.find('\0')) != std::string::npos;) {
        const std::string one = inbox_.substr(0, end);
        inbox_.erase(0, end + 1);
        Json answer = Json::parse(one, nullptr, false);
        if (answer.is_discarded() || !answer.contains("id") || answer["id"] != id) continue;
        if (answer.contains("error"))
          throw std::runtime_error("chromium refused " + method + ": " + answer["error"].dump());
        return answer.value("result", Json::object());
      }
      const auto left = std::chrono::duration_cast<Milliseconds>(
          deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0)
        throw std::runtime_error("chromium did not answer " + method + " within " +
                                 std::to_string(limit.count()) + " ms: " + stderr_tail());
      pollfd pfd{fd_, POLLIN, 0};
      const int ready = ::poll(&pfd, 1, static_cast<int>(left.count()));
      if (ready < 0 && errno != EINTR) throw std::runtime_error("poll() failed");
      if (ready <= 0) continue;
      char buffer[65536];
      const ssize_t n = ::recv(fd_, buffer, sizeof buffer, 0);
      if (n <= 0)
        throw std::runtime_error("chromium closed the DevTools pipe (" + method +
                                 "): " + stderr_tail());
      inbox_.append(buffer, static_cast<size_t>(n));
    }
  }

  // The last few KiB of chromium's stderr, for failure messages.
  std::string stderr_tail() const {
    std::ifstream err(profile_ / "stderr.txt");
    const std::string text((std::istreambuf_iterator<char>(err)), {});
    return text.size() > 4096 ? text.substr(text.size() - 4096) : text;
  }

  // Closes chromium (Browser.close, then SIGKILL to its group) and removes
  // the profile. Idempotent.
  void close() {
    if (pid_ > 0) {
      try {
        command("Browser.close", Json::object(), "", Milliseconds(3000));
      } catch (const std::exception&) {
        // Dead or stuck: killed below.
      }
      int status = 0;
      const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(3);
      while (::waitpid(pid_, &status, WNOHANG) == 0) {
        if (std::chrono::steady_clock::now() > deadline) {
          ::kill(-pid_, SIGKILL);
          ::waitpid(pid_, &status, 0);
          break;
        }
        std::this_thread::sleep_for(Milliseconds(20));
      }
      ::kill(-pid_, SIGKILL);  // helpers left in its group, if any
      pid_ = -1;
    }
    if (fd_ >= 0) {
      ::close(fd_);
      fd_ = -1;
    }
    if (!profile_.empty()) {
      std::error_code ec;
      std::filesystem::remove_all(profile_, ec);
      profile_.clear();
    }
  }

 private:
  std::string path_;
  WindowSize size_;
  std::filesystem::path profile_;
  pid_t pid_ = -1;
  int fd_ = -1;
  int next_id_ = 0;
  std::string inbox_;
};

}  // namespace dxct::test_support
