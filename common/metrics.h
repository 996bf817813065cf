// Prometheus metrics: a registry of counters, gauges and histograms (with labels) rendered in the text
// exposition format 0.0.4, and an HTTP exposer serving GET /metrics (civetweb when available, else a small
// built-in single-threaded HTTP/1.0 server). Thread-safe; torch-free.
//
// Naming (docs/architecture.md §9): prefix d3flow_, base units (seconds, bytes), counters end in _total, no per-job
// labels. Register once, keep the returned pointer (owned by the registry, valid for its lifetime):
//   auto* steps = registry.GetCounter("d3flow_train_steps_total", "Optimiser steps taken");
//   steps->Inc();
//   auto* loss = registry.GetGauge("d3flow_train_loss", "Loss terms of the last step", {{"term", "geo"}});
//   auto* step_s = registry.GetHistogram("d3flow_train_step_seconds", "Step wall time", {}, DefaultBuckets());
//   MetricsServer server(&registry, "127.0.0.1", 9100);  // port 0 picks a free port: server.port()
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace d3flow {
namespace metrics {

using Labels = std::map<std::string, std::string>;

class Counter {
 public:
  void Inc(double v = 1.0);
  double Value() const;

 private:
  mutable std::mutex mu_;
  double value_ = 0.0;
};

class Gauge {
 public:
  void Set(double v);
  void Add(double v);
  double Value() const;

 private:
  mutable std::mutex mu_;
  double value_ = 0.0;
};

class Histogram {
 public:
  explicit Histogram(std::vector<double> upper_bounds);
  void Observe(double v);
  // Cumulative counts per bucket (last = +Inf), sum and count.
  void Snapshot(std::vector<uint64_t>* cumulative, double* sum, uint64_t* count) const;
  const std::vector<double>& bounds() const { return bounds_; }

 private:
  std::vector<double> bounds_;
  mutable std::mutex mu_;
  std::vector<uint64_t> counts_;
  double sum_ = 0.0;
  uint64_t count_ = 0;
};

// Exponential buckets from 1 ms to ~65 s, for durations in seconds.
std::vector<double> DefaultBuckets();

class Registry {
 public:
  // Returns the series for (name, labels), creating the family on first use. Throws std::invalid_argument
  // for an invalid metric/label name or when a name is reused with another type or help text.
  Counter* GetCounter(const std::string& name, const std::string& help, const Labels& labels = {});
  Gauge* GetGauge(const std::string& name, const std::string& help, const Labels& labels = {});
  Histogram* GetHistogram(const std::string& name, const std::string& help, const Labels& labels = {},
                          const std::vector<double>& buckets = DefaultBuckets());
  // Text exposition format 0.0.4 (families sorted by name; HELP and TYPE lines; escaped label values).
  // Runs the collectors first.
  std::string Render() const;
  // A function run at the start of every Render (outside the registry lock) to refresh series it registered
  // before, e.g. the process_* gauges read from /proc (common/process_metrics.h). `key` names it: adding the
  // same key again is a no-op (several servers in one process share one registry).
  void AddCollector(const std::string& key, std::function<void()> fn);

 private:
  enum class Type { kCounter, kGauge, kHistogram };
  struct Family {
    Type type;
    std::string help;
    std::map<Labels, std::unique_ptr<Counter>> counters;
    std::map<Labels, std::unique_ptr<Gauge>> gauges;
    std::map<Labels, std::unique_ptr<Histogram>> histograms;
  };
  Family* GetFamily(const std::string& name, const std::string& help, Type type, const Labels& labels);
  mutable std::mutex mu_;
  std::map<std::string, Family> families_;
  mutable std::mutex collectors_mu_;  // held while collectors run (one Render refreshes at a time)
  std::map<std::string, std::function<void()>> collectors_;
};

// The process-wide registry used by the trainer and the server.
Registry& DefaultRegistry();

// Serves `GET /metrics` (Content-Type text/plain; version=0.0.4) and `GET /healthz` on host:port until
// destroyed. Throws d3flow::IoError naming host:port if it cannot bind.
class MetricsServer {
 public:
  MetricsServer(const Registry* registry, const std::string& host, int port);
  ~MetricsServer();
  MetricsServer(const MetricsServer&) = delete;
  MetricsServer& operator=(const MetricsServer&) = delete;
  int port() const { return port_; }

 private:
  void Loop();
  const Registry* registry_;
  int listen_fd_ = -1;
  int port_ = 0;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace metrics
}  // namespace d3flow
