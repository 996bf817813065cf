// Counts the dispatcher ops (RecordFunction FUNCTION scope, nested ops included: what core/slam/profile.cc counts)
// of a callable per part of the DBA step (the "dba::*" user scopes of core/ba/dba.cc); "total" is all of them,
// "other" those outside every part; "views" and "compute" split the ops outside the assembly into view/metadata
// ops and the rest (IsViewOp). DBA_OPS_NAMES=1 also counts "part:op name".
#pragma once

#include <ATen/record_function.h>

#include <cstdlib>
#include <cstring>
#include <iostream>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace d3flow {
namespace ba {
namespace testing {

inline thread_local std::vector<std::string> t_parts;
inline thread_local std::map<std::string, int64_t>* t_counts = nullptr;

struct PartMarker : at::ObserverContext {};

// Ops that only make a view or read metadata (no kernel, no allocation): counted apart as "views" so that the
// remaining "compute" count approximates kernel launches and allocations (on CPU, batched matmuls add a select and
// a resolve_conj per batch entry, which CUDA's single bmm call does not).
inline bool IsViewOp(const char* name) {
  static const char* const kViews[] = {"aten::as_strided", "aten::select", "aten::resolve_conj", "aten::resolve_neg",
                                       "aten::view", "aten::_reshape_alias", "aten::reshape", "aten::narrow",
                                       "aten::slice", "aten::expand", "aten::expand_as", "aten::permute",
                                       "aten::transpose", "aten::unsqueeze", "aten::squeeze", "aten::diagonal",
                                       "aten::_unsafe_view", "aten::to", "aten::detach", "aten::alias",
                                       "aten::contiguous", "aten::t", "aten::unbind", "aten::split",
                                       "aten::flatten", "aten::view_as", "aten::lift_fresh"};
  for (const char* v : kViews)
    if (std::strcmp(name, v) == 0) return true;
  return false;
}

inline std::unique_ptr<at::ObserverContext> OnOpStart(const at::RecordFunction& fn) {
  if (t_counts == nullptr) return nullptr;
  if (fn.scope() == at::RecordScope::USER_SCOPE) {
    if (std::strncmp(fn.name(), "dba::", 5) != 0) return nullptr;
    t_parts.push_back(fn.name());
    return std::make_unique<PartMarker>();
  }
  ++(*t_counts)[t_parts.empty() ? "other" : t_parts.back()];
  ++(*t_counts)["total"];
  if (t_parts.empty() || t_parts.back() != "dba::assembly") ++(*t_counts)[IsViewOp(fn.name()) ? "views" : "compute"];
  if (std::getenv("DBA_OPS_NAMES") != nullptr && !t_parts.empty() && t_parts.back() != "dba::assembly")
    ++(*t_counts)[t_parts.back() + ":" + fn.name()];
  return nullptr;
}
inline void OnOpEnd(const at::RecordFunction& fn, at::ObserverContext* ctx) {
  if (ctx != nullptr && fn.scope() == at::RecordScope::USER_SCOPE && !t_parts.empty()) t_parts.pop_back();
}

template <typename F>
std::map<std::string, int64_t> CountOps(F&& f) {
  std::map<std::string, int64_t> counts;
  auto handle = at::addThreadLocalCallback(at::RecordFunctionCallback(&OnOpStart, &OnOpEnd)
                                               .scopes({at::RecordScope::FUNCTION, at::RecordScope::USER_SCOPE}));
  t_counts = &counts;
  f();
  t_counts = nullptr;
  at::removeCallback(handle);
  return counts;
}

inline int64_t Get(const std::map<std::string, int64_t>& c, const char* k) { return c.count(k) ? c.at(k) : 0; }

inline void PrintOps(const std::string& what, const std::map<std::string, int64_t>& c) {
  std::cout << what << ":";
  for (const auto& [k, v] : c) std::cout << " " << k << "=" << v;
  std::cout << " | without assembly=" << Get(c, "total") - Get(c, "dba::assembly") << "\n";
}

}  // namespace testing
}  // namespace ba
}  // namespace d3flow
