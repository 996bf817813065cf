// Prometheus registry, text exposition 0.0.4 and a minimal HTTP/1.0 exposer for GET /metrics.
#include "common/metrics.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <sstream>
#include <stdexcept>

#include "common/error.h"
#include "common/log.h"

namespace d3flow {
namespace metrics {

void Counter::Inc(double v) {
  if (v < 0) throw std::invalid_argument("Counter::Inc: counters only go up (got " + std::to_string(v) + ")");
  std::lock_guard<std::mutex> l(mu_);
  value_ += v;
}
double Counter::Value() const {
  std::lock_guard<std::mutex> l(mu_);
  return value_;
}

void Gauge::Set(double v) {
  std::lock_guard<std::mutex> l(mu_);
  value_ = v;
}
void Gauge::Add(double v) {
  std::lock_guard<std::mutex> l(mu_);
  value_ += v;
}
double Gauge::Value() const {
  std::lock_guard<std::mutex> l(mu_);
  return value_;
}

Histogram::Histogram(std::vector<double> upper_bounds) : bounds_(std::move(upper_bounds)) {
  for (size_t i = 1; i < bounds_.size(); ++i) {
    if (!(bounds_[i] > bounds_[i - 1])) throw std::invalid_argument("Histogram: bucket bounds must increase");
  }
  counts_.assign(bounds_.size() + 1, 0);
}
void Histogram::Observe(double v) {
  std::lock_guard<std::mutex> l(mu_);
  size_t i = 0;
  while (i < bounds_.size() && v > bounds_[i]) ++i;
  ++counts_[i];
  sum_ += v;
  ++count_;
}
void Histogram::Snapshot(std::vector<uint64_t>* cumulative, double* sum, uint64_t* count) const {
  std::lock_guard<std::mutex> l(mu_);
  cumulative->resize(counts_.size());
  uint64_t acc = 0;
  for (size_t i = 0; i < counts_.size(); ++i) {
    acc += counts_[i];
    (*cumulative)[i] = acc;
  }
  *sum = sum_;
  *count = count_;
}

std::vector<double> DefaultBuckets() {
  std::vector<double> b;
  for (double v = 0.001; v < 70.0; v *= 2.0) b.push_back(v);
  return b;
}

namespace {

bool ValidName(const std::string& n, bool label) {
  if (n.empty()) return false;
  for (size_t i = 0; i < n.size(); ++i) {
    char c = n[i];
    bool ok = std::isalpha(static_cast<unsigned char>(c)) || c == '_' || (!label && c == ':') ||
              (i > 0 && std::isdigit(static_cast<unsigned char>(c)));
    if (!ok) return false;
  }
  return !(label && n.rfind("__", 0) == 0);
}

std::string EscapeLabel(const std::string& v) {
  std::string out;
  for (char c : v) {
    if (c == '\\') out += "\\\\";
    else if (c == '"') out += "\\\"";
    else if (c == '\n') out += "\\n";
    else out += c;
  }
  return out;
}
std::string EscapeHelp(const std::string& v) {
  std::string out;
  for (char c : v) {
    if (c == '\\') out += "\\\\";
    else if (c == '\n') out += "\\n";
    else out += c;
  }
  return out;
}

std::string FormatValue(double v) {
  if (std::isnan(v)) return "NaN";
  if (std::isinf(v)) return v > 0 ? "+Inf" : "-Inf";
  std::ostringstream s;
  s.precision(17);
  s << v;
  return s.str();
}

std::string LabelString(const Labels& labels, const std::string& extra_key = "", const std::string& extra_val = "") {
  if (labels.empty() && extra_key.empty()) return "";
  std::string s = "{";
  bool first = true;
  for (const auto& kv : labels) {
    if (!first) s += ",";
    first = false;
    s += kv.first + "=\"" + EscapeLabel(kv.second) + "\"";
  }
  if (!extra_key.empty()) {
    if (!first) s += ",";
    s += extra_key + "=\"" + extra_val + "\"";
  }
  return s + "}";
}

}  // namespace

Registry::Family* Registry::GetFamily(const std::string& name, const std::string& help, Type type,
                                      const Labels& labels) {
  if (!ValidName(name, false)) throw std::invalid_argument("metrics: invalid metric name '" + name + "'");
  for (const auto& kv : labels) {
    if (!ValidName(kv.first, true) || (type == Type::kHistogram && kv.first == "le")) {
      throw std::invalid_argument("metrics: invalid label name '" + kv.first + "' on " + name);
    }
  }
  auto it = families_.find(name);
  if (it == families_.end()) {
    Family f;
    f.type = type;
    f.help = help;
    it = families_.emplace(name, std::move(f)).first;
  } else if (it->second.type != type) {
    throw std::invalid_argument("metrics: " + name + " registered twice with different types");
  }
  return &it->second;
}

Counter* Registry::GetCounter(const std::string& name, const std::string& help, const Labels& labels) {
  std::lock_guard<std::mutex> l(mu_);
  auto* f = GetFamily(name, help, Type::kCounter, labels);
  auto& slot = f->counters[labels];
  if (!slot) slot = std::make_unique<Counter>();
  return slot.get();
}
Gauge* Registry::GetGauge(const std::string& name, const std::string& help, const Labels& labels) {
  std::lock_guard<std::mutex> l(mu_);
  auto* f = GetFamily(name, help, Type::kGauge, labels);
  auto& slot = f->gauges[labels];
  if (!slot) slot = std::make_unique<Gauge>();
  return slot.get();
}
Histogram* Registry::GetHistogram(const std::string& name, const std::string& help, const Labels& labels,
                                  const std::vector<double>& buckets) {
  std::lock_guard<std::mutex> l(mu_);
  auto* f = GetFamily(name, help, Type::kHistogram, labels);
  auto& slot = f->histograms[labels];
  if (!slot) slot = std::make_unique<Histogram>(buckets);
  return slot.get();
}

void Registry::AddCollector(const std::string& key, std::function<void()> fn) {
  std::lock_guard<std::mutex> l(collectors_mu_);
  collectors_.emplace(key, std::move(fn));
}

std::string Registry::Render() const {
  {
    std::lock_guard<std::mutex> c(collectors_mu_);
    for (const auto& kv : collectors_) {
      try {
        kv.second();
      } catch (...) {
        // a collector that fails leaves its series at their last values
      }
    }
  }
  std::lock_guard<std::mutex> l(mu_);
  std::ostringstream out;
  for (const auto& [name, f] : families_) {
    out << "# HELP " << name << " " << EscapeHelp(f.help) << "\n";
    switch (f.type) {
      case Type::kCounter:
        out << "# TYPE " << name << " counter\n";
        for (const auto& [labels, c] : f.counters) out << name << LabelString(labels) << " " << FormatValue(c->Value()) << "\n";
        break;
      case Type::kGauge:
        out << "# TYPE " << name << " gauge\n";
        for (const auto& [labels, g] : f.gauges) out << name << LabelString(labels) << " " << FormatValue(g->Value()) << "\n";
        break;
      case Type::kHistogram:
        out << "# TYPE " << name << " histogram\n";
        for (const auto& [labels, h] : f.histograms) {
          std::vector<uint64_t> cum;
          double sum = 0;
          uint64_t count = 0;
          h->Snapshot(&cum, &sum, &count);
          for (size_t i = 0; i < cum.size(); ++i) {
            std::string le = i < h->bounds().size() ? FormatValue(h->bounds()[i]) : "+Inf";
            out << name << "_bucket" << LabelString(labels, "le", le) << " " << cum[i] << "\n";
          }
          out << name << "_sum" << LabelString(labels) << " " << FormatValue(sum) << "\n";
          out << name << "_count" << LabelString(labels) << " " << count << "\n";
        }
        break;
    }
  }
  return out.str();
}

Registry& DefaultRegistry() {
  static Registry* r = new Registry();  // never destroyed: metrics may be touched during static teardown
  return *r;
}

// ---- HTTP exposer ------------------------------------------------------------------------------------------

MetricsServer::MetricsServer(const Registry* registry, const std::string& host, int port) : registry_(registry) {
  const std::string where = host + ":" + std::to_string(port);
  listen_fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
  if (listen_fd_ < 0) throw IoError(where, std::string("socket: ") + std::strerror(errno));
  int one = 1;
  ::setsockopt(listen_fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  if (::inet_pton(AF_INET, host == "localhost" ? "127.0.0.1" : host.c_str(), &addr.sin_addr) != 1) {
    ::close(listen_fd_);
    throw IoError(where, "not an IPv4 address");
  }
  if (::bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 || ::listen(listen_fd_, 16) != 0) {
    std::string err = std::strerror(errno);
    ::close(listen_fd_);
    throw IoError(where, "cannot listen for /metrics: " + err);
  }
  socklen_t len = sizeof(addr);
  ::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&addr), &len);
  port_ = ntohs(addr.sin_port);
  thread_ = std::thread([this] { Loop(); });
}

MetricsServer::~MetricsServer() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  if (listen_fd_ >= 0) ::close(listen_fd_);
}

void MetricsServer::Loop() {
  while (!stop_) {
    pollfd pfd{listen_fd_, POLLIN, 0};
    int r = ::poll(&pfd, 1, 100);
    if (r <= 0) continue;
    int fd = ::accept(listen_fd_, nullptr, nullptr);
    if (fd < 0) continue;
    try {
      // Read the request head (bounded: 8 KiB, 1 s).
      std::string req;
      char buf[1024];
      while (req.find("\r\n\r\n") == std::string::npos && req.size() < 8192) {
        pollfd cfd{fd, POLLIN, 0};
        if (::poll(&cfd, 1, 1000) <= 0) break;
        ssize_t n = ::recv(fd, buf, sizeof(buf), 0);
        if (n <= 0) break;
        req.append(buf, static_cast<size_t>(n));
      }
      std::string status = "200 OK", type = "text/plain; version=0.0.4; charset=utf-8", body;
      std::istringstream line(req.substr(0, req.find("\r\n")));
      std::string method, path;
      line >> method >> path;
      if (method != "GET") {
        status = "405 Method Not Allowed";
        body = "only GET\n";
      } else if (path == "/metrics") {
        body = registry_->Render();
      } else if (path == "/healthz" || path == "/") {
        type = "text/plain";
        body = "ok\n";
      } else {
        status = "404 Not Found";
        type = "text/plain";
        body = "not found\n";
      }
      std::string resp = "HTTP/1.0 " + status + "\r\nContent-Type: " + type +
                         "\r\nContent-Length: " + std::to_string(body.size()) + "\r\nConnection: close\r\n\r\n" + body;
      size_t off = 0;
      while (off < resp.size()) {
        ssize_t n = ::send(fd, resp.data() + off, resp.size() - off, MSG_NOSIGNAL);
        if (n <= 0) break;
        off += static_cast<size_t>(n);
      }
    } catch (const std::exception& e) {
      D3FLOW_LOG(kWarning) << "metrics server: " << e.what();
    }
    ::close(fd);
  }
}

}  // namespace metrics
}  // namespace d3flow
