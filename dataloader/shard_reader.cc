// Shard reader: metadata at open, then one I/O thread that fetches raw (still deflated) chunks under the HDF5
// lock and a pool of decode threads that inflate them. Ground truth only through OpenGroundTruth().
#include <zlib.h>

#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <deque>
#include <thread>

#include "common/error.h"
#include "common/log.h"
#include "dataloader/h5_util.h"
#include "dataloader/jpeg.h"
#include "dataloader/shard.h"

namespace d3flow {
namespace data {

namespace {
std::atomic<int64_t> g_gt_access{0};
std::mutex g_observer_mutex;
std::function<void(const std::string&, const std::string&)> g_observer;
}  // namespace

void ShardReaderOptions::Validate() const {
  D3FLOW_CHECK_OPTION(decode_threads >= 1 && decode_threads <= 64, "ShardReaderOptions", "decode_threads",
                      std::to_string(decode_threads));
}

struct ShardReader::Impl {
  struct Part {
    std::vector<uint8_t> bytes;
    bool compressed = false;
    bool jpeg = false;
    uint32_t crc = 0;
    size_t raw_size = 0;
  };
  struct Stream {
    h5::Id dset;
    bool raw_chunks = false;  // chunk (1, ...) with only the deflate filter (or none): read chunks directly
    bool deflated = false;
    int channels = 1;
    bool jpeg = false;                           // version 2: 1-D byte array + index
    std::vector<std::array<int64_t, 3>> index;   // [N] (offset, length, CRC-32)
  };
  struct SeqH {
    Stream images, right, prior;
  };
  struct Req {
    int seq, frame;
    std::promise<ShardFrame> promise;
  };
  struct Job {
    int seq, frame;
    Part img, right, prior;
    std::promise<ShardFrame> promise;
  };

  std::string path, source;
  int version = 0;
  h5::Id file;
  std::vector<ShardSequenceInfo> infos;
  std::vector<SeqH> handles;
  std::vector<h5::Id> gt_groups;  // opened by OpenGroundTruth only

  std::mutex qm;
  std::condition_variable req_cv, job_cv;
  std::deque<Req> reqs;
  std::deque<Job> jobs;
  bool stop = false;
  std::thread io;
  std::vector<std::thread> workers;

  ~Impl() {
    Stop();
    std::lock_guard<std::mutex> lock(h5::Mutex());
    handles.clear();
    gt_groups.clear();
    file.Reset();
  }

  void Stop() {
    {
      std::lock_guard<std::mutex> l(qm);
      if (stop) return;
      stop = true;
    }
    req_cv.notify_all();
    job_cv.notify_all();
    if (io.joinable()) io.join();
    for (auto& w : workers)
      if (w.joinable()) w.join();
  }

  // Version 2 JPEG stream: `name` (u8 [B]) + `name`_index (i64 [N,3]); index checked against B at open.
  Stream OpenJpegStream(hid_t group, const std::string& name, const ShardSequenceInfo& s) {
    Stream st;
    const std::string where = "/sequences/" + s.name + "/" + name;
    st.dset = h5::OpenDataset(group, name, path, where);
    st.channels = 3;
    st.jpeg = true;
    const auto dims = h5::Dims(st.dset);
    if (dims.size() != 1) throw IoError(path, where + ": a JPEG image stream must be a 1-D uint8 byte array");
    h5::Id type(H5Dget_type(st.dset));
    if (H5Tget_class(type) != H5T_INTEGER || H5Tget_size(type) != 1) throw IoError(path, where + ": dtype must be uint8");
    const std::string iname = name + "_index";
    h5::Id di = h5::OpenDataset(group, iname, path, where + "_index");
    const auto idims = h5::Dims(di);
    if (idims.size() != 2 || idims[0] != hsize_t(s.num_frames) || idims[1] != 3)
      throw IoError(path, where + "_index: shape must be [num_frames, 3]");
    std::vector<int64_t> raw(size_t(s.num_frames) * 3);
    h5::ReadAll(di, H5T_NATIVE_INT64, raw.data(), raw.size(), path, where + "_index");
    const int64_t B = int64_t(dims[0]);
    for (int i = 0; i < s.num_frames; ++i) {
      const int64_t off = raw[size_t(i) * 3], len = raw[size_t(i) * 3 + 1], crc = raw[size_t(i) * 3 + 2];
      if (off < 0 || len <= 0 || off + len > B || crc < 0 || crc > int64_t(0xffffffffu))
        throw IoError(path, where + "_index: frame " + std::to_string(i) + " has a bad entry (offset " +
                                std::to_string(off) + ", length " + std::to_string(len) + ", " +
                                std::to_string(B) + " bytes stored)");
      st.index.push_back({off, len, crc});
    }
    return st;
  }

  Stream OpenStream(hid_t group, const std::string& name, const ShardSequenceInfo& s, int channels) {
    Stream st;
    const std::string where = "/sequences/" + s.name + "/" + name;
    st.dset = h5::OpenDataset(group, name, path, where);
    st.channels = channels;
    const auto dims = h5::Dims(st.dset);
    std::vector<hsize_t> want = {hsize_t(s.num_frames), hsize_t(s.height), hsize_t(s.width)};
    if (channels > 1) want.push_back(hsize_t(channels));
    if (dims != want) throw IoError(path, where + ": unexpected shape");
    h5::Id type(H5Dget_type(st.dset));
    if (H5Tget_class(type) != H5T_INTEGER || H5Tget_size(type) != 1) throw IoError(path, where + ": dtype must be uint8");
    h5::Id dcpl(H5Dget_create_plist(st.dset));
    if (H5Pget_layout(dcpl) == H5D_CHUNKED) {
      hsize_t chunk[4] = {0, 0, 0, 0};
      const int nd = H5Pget_chunk(dcpl, 4, chunk);
      bool ok = nd == int(want.size()) && chunk[0] == 1;
      for (int i = 1; ok && i < nd; ++i) ok = chunk[i] == want[size_t(i)];
      const int nf = H5Pget_nfilters(dcpl);
      if (ok && nf == 1) {
        unsigned flags = 0;
        size_t nelem = 0;
        unsigned cd[8];
        unsigned fc = 0;
        const H5Z_filter_t f = H5Pget_filter2(dcpl, 0, &flags, &nelem, cd, 0, nullptr, &fc);
        ok = f == H5Z_FILTER_DEFLATE;
        st.deflated = ok;
      } else if (nf != 0) {
        ok = false;
      }
      st.raw_chunks = ok;
    }
    return st;
  }

  // Caller holds h5::Mutex().
  Part FetchPart(const Stream& st, const ShardSequenceInfo& s, int frame, const char* what) {
    Part p;
    p.raw_size = size_t(s.width) * size_t(s.height) * size_t(st.channels);
    const std::string where = "/sequences/" + s.name + "/" + what + " frame " + std::to_string(frame);
    if (st.jpeg) {
      const auto& e = st.index[size_t(frame)];
      p.jpeg = true;
      p.crc = uint32_t(e[2]);
      p.bytes.resize(size_t(e[1]));
      h5::Id fspace(H5Dget_space(st.dset));
      hsize_t start[1] = {hsize_t(e[0])}, count[1] = {hsize_t(e[1])};
      H5Sselect_hyperslab(fspace, H5S_SELECT_SET, start, nullptr, count, nullptr);
      h5::Id mspace(H5Screate_simple(1, count, nullptr));
      if (H5Dread(st.dset, H5T_NATIVE_UINT8, mspace, fspace, H5P_DEFAULT, p.bytes.data()) < 0)
        throw IoError(path, where + ": cannot read JPEG bytes (truncated or corrupt shard): " + h5::LastError());
      return p;
    }
    if (st.raw_chunks) {
      hsize_t off[4] = {hsize_t(frame), 0, 0, 0};
      hsize_t nbytes = 0;
      if (H5Dget_chunk_storage_size(st.dset, off, &nbytes) < 0 || nbytes == 0)
        throw IoError(path, where + ": chunk missing (truncated or incomplete shard)");
      p.bytes.resize(size_t(nbytes));
      uint32_t filters = 0;
      if (H5Dread_chunk(st.dset, H5P_DEFAULT, off, &filters, p.bytes.data()) < 0)
        throw IoError(path, where + ": cannot read chunk (truncated or corrupt shard): " + h5::LastError());
      p.compressed = st.deflated && (filters & 1u) == 0;
      return p;
    }
    // Generic path: let HDF5 decode the hyperslab.
    p.bytes.resize(p.raw_size);
    h5::Id fspace(H5Dget_space(st.dset));
    hsize_t start[4] = {hsize_t(frame), 0, 0, 0};
    hsize_t count[4] = {1, hsize_t(s.height), hsize_t(s.width), hsize_t(st.channels)};
    const int nd = st.channels > 1 ? 4 : 3;
    H5Sselect_hyperslab(fspace, H5S_SELECT_SET, start, nullptr, count, nullptr);
    h5::Id mspace(H5Screate_simple(nd, count, nullptr));
    if (H5Dread(st.dset, H5T_NATIVE_UINT8, mspace, fspace, H5P_DEFAULT, p.bytes.data()) < 0)
      throw IoError(path, where + ": read failed (truncated or corrupt shard): " + h5::LastError());
    return p;
  }

  void IoLoop() {
    for (;;) {
      Req r;
      {
        std::unique_lock<std::mutex> l(qm);
        req_cv.wait(l, [&] { return stop || !reqs.empty(); });
        if (stop && reqs.empty()) return;
        r = std::move(reqs.front());
        reqs.pop_front();
      }
      Job j;
      j.seq = r.seq;
      j.frame = r.frame;
      j.promise = std::move(r.promise);
      try {
        const auto& s = infos[size_t(r.seq)];
        const auto& h = handles[size_t(r.seq)];
        std::lock_guard<std::mutex> lock(h5::Mutex());
        j.img = FetchPart(h.images, s, r.frame, "images");
        if (s.has_right) j.right = FetchPart(h.right, s, r.frame, "images_right");
        j.prior = FetchPart(h.prior, s, r.frame, "prior_mask");
      } catch (...) {
        j.promise.set_exception(std::current_exception());
        continue;
      }
      {
        std::lock_guard<std::mutex> l(qm);
        jobs.push_back(std::move(j));
      }
      job_cv.notify_one();
    }
  }

  void Decode(const Part& p, int w, int h, int c, ImageU8* out, const std::string& where) {
    if (p.jpeg) {
      if (uint32_t(crc32(0L, p.bytes.data(), uInt(p.bytes.size()))) != p.crc)
        throw IoError(path, where + ": corrupt JPEG chunk (CRC-32 mismatch: the stored bytes changed)");
      std::string err;
      if (!DecodeJpeg(p.bytes.data(), p.bytes.size(), c, out, &err))
        throw IoError(path, where + ": corrupt JPEG chunk: " + err);
      if (out->width != w || out->height != h)
        throw IoError(path, where + ": JPEG is " + std::to_string(out->width) + "x" + std::to_string(out->height) +
                                ", expected " + std::to_string(w) + "x" + std::to_string(h));
      return;
    }
    *out = ImageU8(w, h, c);
    if (!p.compressed) {
      if (p.bytes.size() != p.raw_size) throw IoError(path, where + ": chunk has the wrong size");
      std::memcpy(out->data.data(), p.bytes.data(), p.raw_size);
      return;
    }
    uLongf n = uLongf(p.raw_size);
    const int rc = uncompress(out->data.data(), &n, p.bytes.data(), uLong(p.bytes.size()));
    if (rc != Z_OK || n != p.raw_size) throw IoError(path, where + ": corrupt compressed chunk");
  }

  void WorkerLoop() {
    for (;;) {
      Job j;
      {
        std::unique_lock<std::mutex> l(qm);
        job_cv.wait(l, [&] { return !jobs.empty() || (stop && reqs.empty() && !io_busy()); });
        if (jobs.empty()) return;
        j = std::move(jobs.front());
        jobs.pop_front();
      }
      try {
        const auto& s = infos[size_t(j.seq)];
        ShardFrame f;
        f.sequence = j.seq;
        f.frame = j.frame;
        const std::string where = "/sequences/" + s.name + " frame " + std::to_string(j.frame);
        Decode(j.img, s.width, s.height, 3, &f.image, where + " images");
        if (s.has_right) Decode(j.right, s.width, s.height, 3, &f.image_right, where + " images_right");
        Decode(j.prior, s.width, s.height, 1, &f.prior_mask, where + " prior_mask");
        f.intrinsics = s.intrinsics[size_t(j.frame)];
        f.timestamp = s.timestamps[size_t(j.frame)];
        j.promise.set_value(std::move(f));
      } catch (...) {
        j.promise.set_exception(std::current_exception());
      }
    }
  }
  bool io_busy() const { return io.joinable() && !stop; }

  // Ground truth: synchronous hyperslab reads from gt/ (only reached through ShardGroundTruth).
  template <typename T>
  Image<T> ReadGtFrame(int seq, const char* name, int frame, int channels, hid_t mem_type) {
    const auto& s = infos[size_t(seq)];
    const int limit = std::string(name) == "flow" ? s.num_frames - 1 : s.num_frames;
    if (frame < 0 || frame >= limit)
      throw InvalidArgument("shard " + path + ": gt/" + name + " frame " + std::to_string(frame) + " out of range");
    std::lock_guard<std::mutex> lock(h5::Mutex());
    const std::string where = "/sequences/" + s.name + "/gt/" + name;
    h5::Id d = h5::OpenDataset(gt_groups[size_t(seq)], name, path, where);
    Image<T> out(s.width, s.height, channels);
    h5::Id fspace(H5Dget_space(d));
    hsize_t start[4] = {hsize_t(frame), 0, 0, 0};
    hsize_t count[4] = {1, hsize_t(s.height), hsize_t(s.width), hsize_t(channels)};
    const int nd = channels > 1 ? 4 : 3;
    H5Sselect_hyperslab(fspace, H5S_SELECT_SET, start, nullptr, count, nullptr);
    h5::Id mspace(H5Screate_simple(nd, count, nullptr));
    if (H5Dread(d, mem_type, mspace, fspace, H5P_DEFAULT, out.data.data()) < 0)
      throw IoError(path, where + ": read failed (truncated or corrupt shard): " + h5::LastError());
    return out;
  }
  bool GtHas(int seq, const char* name) {
    std::lock_guard<std::mutex> lock(h5::Mutex());
    return h5::Exists(gt_groups[size_t(seq)], name);
  }
};


ShardReader::ShardReader(const std::string& path, const ShardReaderOptions& options) : impl_(new Impl) {
  options.Validate();
  Impl& I = *impl_;
  I.path = path;
  {
    std::lock_guard<std::mutex> lock(h5::Mutex());
    h5::Init();
    std::FILE* probe = std::fopen(path.c_str(), "rb");
    if (!probe) throw IoError(path, "cannot open shard: no such file or not readable");
    std::fclose(probe);
    I.file = h5::Id(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT));
    if (!I.file.valid())
      throw IoError(path, "not a readable HDF5 shard (truncated or corrupt file?): " + h5::LastError());
    const std::string fmt = h5::HasAttr(I.file, "format") ? h5::ReadAttrString(I.file, "format", path, "/") : "";
    if (fmt != kShardFormat) throw IoError(path, "not a d3flow shard (root attribute format='" + fmt + "')");
    I.version = int(h5::ReadAttrInt(I.file, "format_version", path, "/"));
    if (I.version < 1 || I.version > kShardFormatVersion)
      throw IoError(path, "shard format_version " + std::to_string(I.version) + " is not supported (this build reads 1.." +
                              std::to_string(kShardFormatVersion) + ")");
    I.source = h5::HasAttr(I.file, "source") ? h5::ReadAttrString(I.file, "source", path, "/") : "";
    if (!h5::Exists(I.file, "sequences")) throw IoError(path, "missing group /sequences");
    h5::Id seqs(H5Gopen2(I.file, "sequences", H5P_DEFAULT));
    H5G_info_t ginfo;
    if (!seqs.valid() || H5Gget_info(seqs, &ginfo) < 0)
      throw IoError(path, "cannot list /sequences (corrupt file?): " + h5::LastError());
    std::vector<std::string> names;
    for (hsize_t i = 0; i < ginfo.nlinks; ++i) {
      char buf[1024];
      if (H5Lget_name_by_idx(seqs, ".", H5_INDEX_NAME, H5_ITER_INC, i, buf, sizeof(buf), H5P_DEFAULT) < 0)
        throw IoError(path, "cannot list /sequences (corrupt file?): " + h5::LastError());
      names.emplace_back(buf);
    }
    for (const auto& name : names) {
      ShardSequenceInfo s;
      s.name = name;
      const std::string where = "/sequences/" + name;
      h5::Id g(H5Gopen2(seqs, name.c_str(), H5P_DEFAULT));
      if (!g.valid()) throw IoError(path, where + ": cannot open group");
      s.num_frames = int(h5::ReadAttrInt(g, "num_frames", path, where));
      s.height = int(h5::ReadAttrInt(g, "height", path, where));
      s.width = int(h5::ReadAttrInt(g, "width", path, where));
      s.baseline = h5::ReadAttrDouble(g, "baseline", path, where);
      s.source_path = h5::HasAttr(g, "source_path") ? h5::ReadAttrString(g, "source_path", path, where) : "";
      if (s.num_frames <= 0 || s.width <= 0 || s.height <= 0) throw IoError(path, where + ": bad num_frames/size");
      s.has_right = h5::Exists(g, "images_right");
      s.has_ground_truth = h5::Exists(g, "gt");  // a link lookup: gt/ itself is not opened
      Impl::SeqH h;
      s.image_codec = h5::HasAttr(g, "image_codec") ? h5::ReadAttrString(g, "image_codec", path, where) : "raw";
      if (s.image_codec == "jpeg") {
        if (I.version < 2) throw IoError(path, where + ": JPEG images need format_version >= 2");
        h.images = I.OpenJpegStream(g, "images", s);
        if (s.has_right) h.right = I.OpenJpegStream(g, "images_right", s);
      } else if (s.image_codec == "raw") {
        h.images = I.OpenStream(g, "images", s, 3);
        if (s.has_right) h.right = I.OpenStream(g, "images_right", s, 3);
      } else {
        throw IoError(path, where + ": unknown image_codec '" + s.image_codec + "' (this build reads raw, jpeg)");
      }
      s.image_bytes = int64_t(H5Dget_storage_size(h.images.dset));
      if (s.has_right) s.image_bytes += int64_t(H5Dget_storage_size(h.right.dset));
      h.prior = I.OpenStream(g, "prior_mask", s, 1);
      s.prior = h5::ReadAttrString(h.prior.dset, "prior", path, where + "/prior_mask");
      const size_t N = size_t(s.num_frames);
      {
        h5::Id d = h5::OpenDataset(g, "intrinsics", path, where);
        const auto dims = h5::Dims(d);
        std::vector<float> k(dims.size() == 1 ? 4 : N * 4);
        h5::ReadAll(d, H5T_NATIVE_FLOAT, k.data(), k.size(), path, where + "/intrinsics");
        for (size_t i = 0; i < N; ++i) {
          const float* p = dims.size() == 1 ? k.data() : &k[i * 4];
          s.intrinsics.push_back({p[0], p[1], p[2], p[3]});
        }
      }
      s.timestamps.resize(N);
      h5::ReadAll(h5::OpenDataset(g, "timestamps", path, where), H5T_NATIVE_DOUBLE, s.timestamps.data(), N, path,
                  where + "/timestamps");
      {
        h5::Id d = h5::OpenDataset(g, "pairs", path, where);
        const auto dims = h5::Dims(d);
        const size_t M = dims.empty() ? 0 : size_t(dims[0]);
        s.pairs.pairs.resize(M);
        h5::ReadAll(d, H5T_NATIVE_INT32, s.pairs.pairs.data(), M * 2, path, where + "/pairs");
        s.pairs.flow.resize(M);
        h5::ReadAll(h5::OpenDataset(g, "pair_flow", path, where), H5T_NATIVE_FLOAT, s.pairs.flow.data(), M, path,
                    where + "/pair_flow");
        std::vector<float> ip(M * 7);
        h5::ReadAll(h5::OpenDataset(g, "init_pose", path, where), H5T_NATIVE_FLOAT, ip.data(), M * 7, path,
                    where + "/init_pose");
        for (size_t m = 0; m < M; ++m) {
          geo::Pose7 p;
          for (int c = 0; c < 7; ++c) p[size_t(c)] = ip[m * 7 + size_t(c)];
          s.pairs.init_pose.push_back(p);
          for (int c = 0; c < 2; ++c)
            if (s.pairs.pairs[m][size_t(c)] < 0 || s.pairs.pairs[m][size_t(c)] >= s.num_frames)
              throw IoError(path, where + "/pairs: frame index out of range");
        }
      }
      I.infos.push_back(std::move(s));
      I.handles.push_back(std::move(h));
      I.gt_groups.emplace_back();
    }
  }
  I.io = std::thread([&I] { I.IoLoop(); });
  for (int i = 0; i < options.decode_threads; ++i) I.workers.emplace_back([&I] { I.WorkerLoop(); });
}

ShardReader::~ShardReader() { impl_->Stop(); }

const std::string& ShardReader::path() const { return impl_->path; }
int ShardReader::format_version() const { return impl_->version; }
const std::string& ShardReader::source() const { return impl_->source; }
std::string ShardReader::image_codec() const {
  std::string c;
  for (const auto& s : impl_->infos) {
    if (c.empty()) c = s.image_codec;
    else if (c != s.image_codec) return "mixed";
  }
  return c.empty() ? "raw" : c;
}
const std::vector<ShardSequenceInfo>& ShardReader::sequences() const { return impl_->infos; }

int ShardReader::FindSequence(const std::string& name) const {
  for (size_t i = 0; i < impl_->infos.size(); ++i)
    if (impl_->infos[i].name == name) return int(i);
  throw InvalidArgument("shard " + impl_->path + " has no sequence '" + name + "'");
}

int64_t ShardReader::total_frames() const {
  int64_t n = 0;
  for (const auto& s : impl_->infos) n += s.num_frames;
  return n;
}

std::future<ShardFrame> ShardReader::ReadFrameAsync(int seq, int frame) {
  Impl& I = *impl_;
  if (seq < 0 || seq >= int(I.infos.size()))
    throw InvalidArgument("shard " + I.path + ": sequence index " + std::to_string(seq) + " out of range");
  if (frame < 0 || frame >= I.infos[size_t(seq)].num_frames)
    throw InvalidArgument("shard " + I.path + ": sequence '" + I.infos[size_t(seq)].name + "' frame " +
                          std::to_string(frame) + " out of range");
  Impl::Req r;
  r.seq = seq;
  r.frame = frame;
  auto fut = r.promise.get_future();
  {
    std::lock_guard<std::mutex> l(I.qm);
    I.reqs.push_back(std::move(r));
  }
  I.req_cv.notify_one();
  return fut;
}

ShardFrame ShardReader::ReadFrame(int seq, int frame) { return ReadFrameAsync(seq, frame).get(); }

std::vector<ShardFrame> ShardReader::ReadFrames(int seq, const std::vector<int>& frames) {
  std::vector<std::future<ShardFrame>> futs;
  for (int f : frames) futs.push_back(ReadFrameAsync(seq, f));
  std::vector<ShardFrame> out;
  for (auto& f : futs) out.push_back(f.get());
  return out;
}

ShardGroundTruth ShardReader::OpenGroundTruth(int seq) {
  Impl& I = *impl_;
  if (seq < 0 || seq >= int(I.infos.size()))
    throw InvalidArgument("shard " + I.path + ": sequence index " + std::to_string(seq) + " out of range");
  const auto& s = I.infos[size_t(seq)];
  g_gt_access.fetch_add(1);
  D3FLOW_LOG(kInfo) << "shard " << I.path << ": opening ground truth of sequence '" << s.name << "'";
  {
    std::lock_guard<std::mutex> l(g_observer_mutex);
    if (g_observer) g_observer(I.path, s.name);
  }
  if (!s.has_ground_truth) throw InvalidArgument("shard " + I.path + ": sequence '" + s.name + "' has no gt/ group");
  std::lock_guard<std::mutex> lock(h5::Mutex());
  if (!I.gt_groups[size_t(seq)].valid()) {
    h5::Id g(H5Gopen2(I.file, ("sequences/" + s.name + "/gt").c_str(), H5P_DEFAULT));
    if (!g.valid()) throw IoError(I.path, "/sequences/" + s.name + "/gt: cannot open group");
    I.gt_groups[size_t(seq)] = std::move(g);
  }
  return ShardGroundTruth(impl_, seq);
}

int64_t ShardReader::GroundTruthAccessCount() { return g_gt_access.load(); }

void ShardReader::SetGroundTruthObserver(std::function<void(const std::string&, const std::string&)> f) {
  std::lock_guard<std::mutex> l(g_observer_mutex);
  g_observer = std::move(f);
}

bool ShardGroundTruth::has_poses() const { return impl_->GtHas(seq_, "poses"); }
bool ShardGroundTruth::has_depth() const { return impl_->GtHas(seq_, "depth"); }
bool ShardGroundTruth::has_flow() const { return impl_->GtHas(seq_, "flow"); }
bool ShardGroundTruth::has_dynamic_mask() const { return impl_->GtHas(seq_, "dynamic_mask"); }
bool ShardGroundTruth::has_object_mask() const { return impl_->GtHas(seq_, "object_mask"); }

std::vector<geo::Pose7> ShardGroundTruth::Poses() const {
  const auto& s = impl_->infos[size_t(seq_)];
  std::lock_guard<std::mutex> lock(h5::Mutex());
  const std::string where = "/sequences/" + s.name + "/gt/poses";
  h5::Id d = h5::OpenDataset(impl_->gt_groups[size_t(seq_)], "poses", impl_->path, where);
  std::vector<geo::Pose7> out(size_t(s.num_frames));
  h5::ReadAll(d, H5T_NATIVE_DOUBLE, out.data(), out.size() * 7, impl_->path, where);
  return out;
}
ImageF32 ShardGroundTruth::Depth(int f) const { return impl_->ReadGtFrame<float>(seq_, "depth", f, 1, H5T_NATIVE_FLOAT); }
ImageF32 ShardGroundTruth::Flow(int f) const { return impl_->ReadGtFrame<float>(seq_, "flow", f, 2, H5T_NATIVE_FLOAT); }
ImageU8 ShardGroundTruth::DynamicMask(int f) const {
  return impl_->ReadGtFrame<uint8_t>(seq_, "dynamic_mask", f, 1, H5T_NATIVE_UINT8);
}
ImageU8 ShardGroundTruth::ObjectMask(int f) const {
  return impl_->ReadGtFrame<uint8_t>(seq_, "object_mask", f, 1, H5T_NATIVE_UINT8);
}

}  // namespace data
}  // namespace d3flow
