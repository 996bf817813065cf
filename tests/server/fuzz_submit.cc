// libFuzzer target: a Submit stream from raw bytes -> protobuf parse -> the service's upload validation and
// assembly (server/upload.h, the code the gRPC handler runs) -> decode of every accepted frame (what the runner
// does next). Input: length-delimited SubmitRequest messages (varint length, then the message), like the stream.
// A finding is a crash, a sanitizer report, or any exception other than the ServiceError / InvalidArgument a bad
// upload must produce (the service would answer INTERNAL for it). Limits are small so inputs stay cheap.
//
// Seeds: D3FLOW_FUZZ_WRITE_SEEDS=<dir> server_fuzz_submit  writes the committed corpus (tests/server/fuzz_corpus/).
#include <cstdint>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

#include <google/protobuf/io/coded_stream.h>
#include <google/protobuf/io/zero_copy_stream_impl_lite.h>

#include "common/error.h"
#include "common/log.h"
#include "server/image_codec.h"
#include "server/status.h"
#include "server/upload.h"

namespace {

using namespace d3flow;
using namespace d3flow::server;

ServerOptions FuzzLimits() {
  ServerOptions o;
  o.max_frames_per_job = 8;
  o.max_image_width = 128;
  o.max_image_height = 128;
  return o;
}

std::string Stream(const std::vector<v1::SubmitRequest>& msgs) {
  std::string out;
  {
    google::protobuf::io::StringOutputStream zs(&out);
    google::protobuf::io::CodedOutputStream cs(&zs);
    for (const auto& m : msgs) {
      const std::string b = m.SerializeAsString();
      cs.WriteVarint32(uint32_t(b.size()));
      cs.WriteString(b);
    }
  }
  return out;
}

v1::SubmitRequest Header(int n, v1::Mode mode) {
  v1::SubmitRequest r;
  auto* h = r.mutable_header();
  h->set_name("fuzz");
  h->mutable_intrinsics()->set_fx(20);
  h->mutable_intrinsics()->set_fy(20);
  h->mutable_intrinsics()->set_cx(8);
  h->mutable_intrinsics()->set_cy(6);
  h->set_mode(mode);
  h->set_num_frames(n);
  if (mode == v1::MODE_STEREO) h->set_baseline(0.1);
  return r;
}

v1::SubmitRequest Frame(int i, v1::Mode mode) {
  v1::SubmitRequest r;
  data::ImageU8 img(16, 12, 3, uint8_t(40 + 30 * i));
  r.mutable_frame()->set_index(i);
  r.mutable_frame()->set_left(EncodePngRgb(img));
  if (mode == v1::MODE_STEREO) r.mutable_frame()->set_right(EncodePngRgb(img));
  if (mode == v1::MODE_RGBD) r.mutable_frame()->set_depth(EncodePngDepth(data::ImageF32(16, 12, 1, 2.5f), 1000));
  return r;
}

void WriteSeeds(const std::string& dir) {
  auto put = [&](const std::string& name, const std::vector<v1::SubmitRequest>& msgs) {
    std::ofstream(dir + "/" + name, std::ios::binary) << Stream(msgs);
  };
  for (v1::Mode m : {v1::MODE_MONO, v1::MODE_STEREO, v1::MODE_RGBD}) {
    put("valid_" + v1::Mode_Name(m), {Header(2, m), Frame(0, m), Frame(1, m)});
  }
  auto gt = Header(2, v1::MODE_MONO);
  for (int i = 0; i < 2; ++i) {
    gt.mutable_header()->add_timestamps(0.1 * i);
    auto* p = gt.mutable_header()->add_gt_poses();
    p->set_timestamp(0.1 * i);
    p->set_tx(0.05 * i);
    p->set_qw(1);
  }
  gt.mutable_header()->mutable_eval()->set_alignment("se3");
  gt.mutable_header()->set_idempotency_key("k");
  gt.mutable_header()->set_deadline_seconds(10);
  (*gt.mutable_header()->mutable_options())["stride"] = "1";
  put("valid_gt", {gt, Frame(0, v1::MODE_MONO), Frame(1, v1::MODE_MONO)});
  put("frame_first", {Frame(0, v1::MODE_MONO), Header(1, v1::MODE_MONO)});
  put("short", {Header(3, v1::MODE_MONO), Frame(0, v1::MODE_MONO)});
  auto bad = Frame(0, v1::MODE_MONO);
  bad.mutable_frame()->set_left(bad.frame().left().substr(0, 40));
  put("truncated_png", {Header(1, v1::MODE_MONO), bad});
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  SetLogLevel(LogLevel::kError);
  if (const char* dir = std::getenv("D3FLOW_FUZZ_WRITE_SEEDS")) {
    WriteSeeds(dir);
    std::exit(0);
  }
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const ServerOptions limits = FuzzLimits();
  google::protobuf::io::CodedInputStream in(data, int(size));
  std::vector<v1::SubmitRequest> msgs;
  uint32_t len = 0;
  while (msgs.size() < 16 && in.ReadVarint32(&len)) {
    std::string bytes;
    if (!in.ReadString(&bytes, int(len))) break;
    v1::SubmitRequest m;
    if (!m.ParseFromString(bytes)) return 0;  // gRPC itself rejects an unparsable message
    msgs.push_back(std::move(m));
  }
  if (msgs.empty()) return 0;
  try {
    UploadAssembler upload(msgs[0], limits);
    for (size_t i = 1; i < msgs.size(); ++i) upload.Add(&msgs[i]);
    ParsedHeader job = upload.Finish();
    const data::Sequence& seq = job.spec.sequence;
    for (int i = 0; i < seq.num_frames; ++i) {
      const data::ImageU8 left = seq.Left(i);
      if (left.width != seq.width || left.height != seq.height) std::abort();  // validated size != decoded size
      if (seq.load_right) seq.Right(i);
      if (seq.load_depth) seq.Depth(i);
    }
  } catch (const ServiceError&) {
  } catch (const InvalidArgument&) {
  }
  return 0;
}
