// ServerOptions::Validate.
#include "server/options.h"

#include <sstream>

#include "common/error.h"

namespace d3flow {
namespace server {
namespace {

template <typename T>
std::string Str(const T& v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

}  // namespace

void ServerOptions::Validate() const {
  const char* kOwner = "ServerOptions";
#define D3FLOW_SRV_CHECK(cond, field) D3FLOW_CHECK_OPTION(cond, kOwner, #field, Str(field))
  D3FLOW_SRV_CHECK(!address.empty() && address.find(':') != std::string::npos, address);
  D3FLOW_SRV_CHECK(metrics_port >= -1 && metrics_port <= 65535, metrics_port);
  D3FLOW_SRV_CHECK(workers >= 1 && workers <= 64, workers);
  D3FLOW_SRV_CHECK(queue_capacity >= 0 && queue_capacity <= 10000, queue_capacity);
  D3FLOW_SRV_CHECK(max_concurrent_uploads >= 1, max_concurrent_uploads);
  D3FLOW_SRV_CHECK(max_frames_per_job >= 1 && max_frames_per_job <= 100000, max_frames_per_job);
  D3FLOW_SRV_CHECK(max_image_width >= 8 && max_image_width <= 16384, max_image_width);
  D3FLOW_SRV_CHECK(max_image_height >= 8 && max_image_height <= 16384, max_image_height);
  D3FLOW_SRV_CHECK(max_message_bytes >= 1024 && max_message_bytes <= (256 << 20), max_message_bytes);
  D3FLOW_SRV_CHECK(default_job_deadline_s > 0, default_job_deadline_s);
  D3FLOW_SRV_CHECK(max_job_deadline_s >= default_job_deadline_s, max_job_deadline_s);
  D3FLOW_SRV_CHECK(result_ttl_s > 0, result_ttl_s);
  D3FLOW_SRV_CHECK(drain_grace_s >= 0, drain_grace_s);
  D3FLOW_SRV_CHECK(restart_running == "requeue" || restart_running == "fail", restart_running);
  D3FLOW_SRV_CHECK(state_max_bytes > 0, state_max_bytes);
  D3FLOW_SRV_CHECK(tls_cert_file.empty() == tls_key_file.empty(), tls_cert_file);
  D3FLOW_SRV_CHECK(auth_token.empty() || auth_token_file.empty(), auth_token_file);
  D3FLOW_SRV_CHECK(auth_token.find_first_of(" \t\r\n") == std::string::npos, auth_token.size());
#undef D3FLOW_SRV_CHECK
}

}  // namespace server
}  // namespace d3flow
