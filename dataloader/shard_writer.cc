// Atomic HDF5 shard writer: temp file in the destination folder, chunks deflated on the calling threads and
// written raw (H5Dwrite_chunk) under the HDF5 lock, fsync + rename on Commit().
#include <fcntl.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <map>

#include "common/error.h"
#include "d3flow/version.h"
#include "dataloader/h5_util.h"
#include "dataloader/jpeg.h"
#include "dataloader/shard.h"

namespace d3flow {
namespace data {

namespace fs = std::filesystem;

namespace {

std::vector<uint8_t> Deflate(const void* data, size_t n, int level, const std::string& file) {
  uLongf cap = compressBound(uLong(n));
  std::vector<uint8_t> out(cap);
  if (compress2(out.data(), &cap, static_cast<const Bytef*>(data), uLong(n), level) != Z_OK)
    throw IoError(file, "zlib compression failed");
  out.resize(cap);
  return out;
}

void FsyncPath(const std::string& p, bool dir) {
  int fd = ::open(p.c_str(), dir ? O_RDONLY | O_DIRECTORY : O_RDONLY);
  if (fd < 0) {
    if (dir) return;  // best effort for directories
    throw IoError(p, "cannot reopen for fsync");
  }
  int rc = ::fsync(fd);
  ::close(fd);
  if (rc != 0 && !dir) throw IoError(p, "fsync failed");
}

}  // namespace

std::string ShardImageCodecName(ShardImageCodec c) { return c == ShardImageCodec::kJpeg ? "jpeg" : "raw"; }

ShardImageCodec ParseShardImageCodec(const std::string& s) {
  if (s == "raw") return ShardImageCodec::kRaw;
  if (s == "jpeg") return ShardImageCodec::kJpeg;
  throw InvalidArgument(OptionError("shard", "image_codec", s, "raw | jpeg"));
}

void ShardWriterOptions::Validate() const {
  const std::string o = "ShardWriterOptions";
  D3FLOW_CHECK_OPTION(deflate_level >= 0 && deflate_level <= 9, o, "deflate_level", std::to_string(deflate_level));
  D3FLOW_CHECK_OPTION(jpeg_quality >= 1 && jpeg_quality <= 100, o, "jpeg_quality", std::to_string(jpeg_quality));
}

struct ShardWriter::Impl {
  struct Seq {
    ShardSequenceMeta meta;
    h5::Id group, gt, images, right, prior, depth, dyn, obj, flow;
    std::vector<uint8_t> written;  // per frame
    // JPEG (version 2): encoded frames kept until EndSequence, then written as one byte array + index.
    std::vector<std::vector<uint8_t>> jpeg_left, jpeg_right;
    bool ended = false;
  };
  std::string path, temp, source;
  int level = 3;
  ShardImageCodec codec = ShardImageCodec::kRaw;
  int jpeg_quality = 90;
  bool gt_half = false;
  h5::Id file, sequences;
  std::map<std::string, int> names;
  std::vector<std::unique_ptr<Seq>> seqs;
  bool committed = false, aborted = false;

  void WriteFloatChunk(hid_t dset, int frame, const std::vector<float>& v, const std::string& what);

  void WriteChunk(hid_t dset, int frame, int ndims, const void* data, size_t bytes, const std::string& what,
                  int lvl = -1) {
    const auto z = Deflate(data, bytes, lvl < 0 ? level : lvl, temp);
    std::lock_guard<std::mutex> lock(h5::Mutex());
    hsize_t off[4] = {hsize_t(frame), 0, 0, 0};
    (void)ndims;
    if (H5Dwrite_chunk(dset, H5P_DEFAULT, 0, off, z.size(), z.data()) < 0)
      throw IoError(path, "cannot write " + what + " of frame " + std::to_string(frame) + ": " + h5::LastError());
  }
};

void ShardWriter::Impl::WriteFloatChunk(hid_t dset, int frame, const std::vector<float>& v, const std::string& what) {
  // Float ground truth: the cheapest deflate level; as binary16 when asked, converted by HDF5 itself (the same
  // conversion its readers use the other way), so the stored bits are HDF5's rounding of each value.
  const int lvl = std::min(level, 1);
  if (!gt_half) return WriteChunk(dset, frame, 0, v.data(), v.size() * 4, what, lvl);
  std::vector<float> buf(v);  // converted in place: 4 bytes per value in, 2 out
  {
    std::lock_guard<std::mutex> lock(h5::Mutex());
    h5::Id half = h5::Float16Type();
    if (H5Tconvert(H5T_NATIVE_FLOAT, half, buf.size(), buf.data(), nullptr, H5P_DEFAULT) < 0)
      throw IoError(path, "cannot convert " + what + " of frame " + std::to_string(frame) + " to float16: " +
                              h5::LastError());
  }
  WriteChunk(dset, frame, 0, buf.data(), v.size() * 2, what, lvl);
}

ShardWriter::ShardWriter(const std::string& path, const std::string& source, int deflate_level)
    : ShardWriter(path, source, [deflate_level] {
        if (deflate_level < 0 || deflate_level > 9)
          throw InvalidArgument(
              OptionError("ShardWriter", "deflate_level", std::to_string(deflate_level), "0 <= level <= 9"));
        ShardWriterOptions o;
        o.deflate_level = deflate_level;
        return o;
      }()) {}

ShardWriter::ShardWriter(const std::string& path, const std::string& source, const ShardWriterOptions& options)
    : impl_(new Impl), path_(path) {
  options.Validate();
  const int deflate_level = options.deflate_level;
  impl_->codec = options.image_codec;
  impl_->jpeg_quality = options.jpeg_quality;
  impl_->gt_half = options.gt_half;
  const bool jpeg = options.image_codec == ShardImageCodec::kJpeg;
  const fs::path p = fs::absolute(fs::path(path));
  const fs::path dir = p.parent_path();
  std::error_code ec;
  if (!fs::is_directory(dir, ec))
    throw IoError(path, "cannot write shard: output folder " + dir.string() + " does not exist or is not a folder");
  if (fs::is_directory(p, ec)) throw IoError(path, "cannot write shard: the path is a folder");
  static std::atomic<int> counter{0};
  temp_ = (dir / ("." + p.filename().string() + ".tmp-" + std::to_string(::getpid()) + "-" +
                  std::to_string(counter++)))
              .string();
  impl_->path = path;
  impl_->temp = temp_;
  impl_->source = source;
  impl_->level = deflate_level;
  std::lock_guard<std::mutex> lock(h5::Mutex());
  h5::Init();
  impl_->file = h5::Id(H5Fcreate(temp_.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT));
  if (!impl_->file.valid())
    throw IoError(path, "cannot create shard (folder not writable?): " + h5::LastError());
  try {
    h5::WriteAttr(impl_->file, "format", std::string(kShardFormat));
    h5::WriteAttr(impl_->file, "format_version", int64_t(jpeg ? kShardFormatVersion : kShardFormatVersionRaw));
    h5::WriteAttr(impl_->file, "source", source);
    h5::WriteAttr(impl_->file, "created_by", std::string("d3flow ") + D3FLOW_VERSION);
    if (jpeg) {
      h5::WriteAttr(impl_->file, "image_codec", std::string("jpeg"));
      h5::WriteAttr(impl_->file, "jpeg_quality", int64_t(options.jpeg_quality));
    }
    impl_->sequences = h5::Id(H5Gcreate2(impl_->file, "sequences", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT));
    if (!impl_->sequences.valid()) throw IoError(path, "cannot create /sequences: " + h5::LastError());
  } catch (...) {
    impl_->file.Reset();
    std::remove(temp_.c_str());
    throw;
  }
}

ShardWriter::~ShardWriter() {
  if (!impl_->committed) Abort();
}

void ShardWriter::Abort() {
  if (impl_->aborted || impl_->committed) return;
  impl_->aborted = true;
  {
    std::lock_guard<std::mutex> lock(h5::Mutex());
    impl_->seqs.clear();
    impl_->sequences.Reset();
    impl_->file.Reset();
  }
  std::remove(temp_.c_str());
}

int ShardWriter::BeginSequence(const ShardSequenceMeta& m) {
  if (impl_->aborted || impl_->committed) throw InvalidArgument("ShardWriter: BeginSequence after Commit/Abort");
  if (m.name.empty() || m.name.find('/') != std::string::npos || m.name == "." || m.name == "..")
    throw InvalidArgument("shard sequence name '" + m.name + "': must be non-empty and contain no '/'");
  if (m.num_frames <= 0 || m.width <= 0 || m.height <= 0)
    throw InvalidArgument("shard sequence '" + m.name + "': num_frames, width, height must be > 0");
  std::lock_guard<std::mutex> lock(h5::Mutex());
  if (impl_->names.count(m.name)) throw InvalidArgument("shard sequence '" + m.name + "' written twice");
  auto s = std::make_unique<Impl::Seq>();
  s->meta = m;
  s->written.assign(size_t(m.num_frames), 0);
  const std::string& f = path_;
  s->group = h5::Id(H5Gcreate2(impl_->sequences, m.name.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT));
  if (!s->group.valid()) throw IoError(f, "cannot create group for sequence '" + m.name + "': " + h5::LastError());
  const hsize_t N = hsize_t(m.num_frames), H = hsize_t(m.height), W = hsize_t(m.width);
  h5::WriteAttr(s->group, "num_frames", int64_t(m.num_frames));
  h5::WriteAttr(s->group, "height", int64_t(m.height));
  h5::WriteAttr(s->group, "width", int64_t(m.width));
  h5::WriteAttr(s->group, "baseline", m.stereo ? m.baseline : 0.0);
  h5::WriteAttr(s->group, "source_path", m.source_path);
  if (impl_->codec == ShardImageCodec::kJpeg) {
    // images / images_right and their indexes are created at EndSequence, when their sizes are known.
    h5::WriteAttr(s->group, "image_codec", std::string("jpeg"));
    s->jpeg_left.resize(size_t(m.num_frames));
    if (m.stereo) s->jpeg_right.resize(size_t(m.num_frames));
  } else {
    s->images = h5::CreateDataset(s->group, "images", H5T_STD_U8LE, {N, H, W, 3}, {1, H, W, 3}, impl_->level, f);
    if (m.stereo)
      s->right =
          h5::CreateDataset(s->group, "images_right", H5T_STD_U8LE, {N, H, W, 3}, {1, H, W, 3}, impl_->level, f);
  }
  s->prior = h5::CreateDataset(s->group, "prior_mask", H5T_STD_U8LE, {N, H, W}, {1, H, W}, impl_->level, f);
  h5::WriteAttr(s->prior, "prior", m.prior);
  h5::WriteAttr(s->prior, "convention", std::string("1 = static background, 0 = foreground / potentially dynamic"));
  if (m.gt_poses || m.gt_depth || m.gt_flow || m.gt_dynamic_mask || m.gt_object_mask) {
    s->gt = h5::Id(H5Gcreate2(s->group, "gt", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT));
    // Float ground truth compresses poorly and is read only by evaluation: cheapest deflate level.
    const int flevel = std::min(impl_->level, 1);
    const h5::Id half = impl_->gt_half ? h5::Float16Type() : h5::Id();
    const hid_t ftype = impl_->gt_half ? hid_t(half) : H5T_IEEE_F32LE;
    if (m.gt_depth) s->depth = h5::CreateDataset(s->gt, "depth", ftype, {N, H, W}, {1, H, W}, flevel, f);
    if (m.gt_dynamic_mask)
      s->dyn = h5::CreateDataset(s->gt, "dynamic_mask", H5T_STD_U8LE, {N, H, W}, {1, H, W}, impl_->level, f);
    if (m.gt_object_mask)
      s->obj = h5::CreateDataset(s->gt, "object_mask", H5T_STD_U8LE, {N, H, W}, {1, H, W}, impl_->level, f);
    if (m.gt_flow && N > 1)
      s->flow = h5::CreateDataset(s->gt, "flow", ftype, {N - 1, H, W, 2}, {1, H, W, 2}, flevel, f);
  }
  impl_->names[m.name] = int(impl_->seqs.size());
  impl_->seqs.push_back(std::move(s));
  return int(impl_->seqs.size()) - 1;
}

void ShardWriter::WriteFrame(int seq, int frame, const ImageU8& left, const ImageU8* right, const ImageU8& prior,
                             const ShardGtFrame& gt) {
  Impl::Seq* s;
  {
    std::lock_guard<std::mutex> lock(h5::Mutex());
    if (seq < 0 || seq >= int(impl_->seqs.size())) throw InvalidArgument("ShardWriter: bad sequence handle");
    s = impl_->seqs[size_t(seq)].get();
  }
  const auto& m = s->meta;
  const std::string where = "sequence '" + m.name + "' frame " + std::to_string(frame);
  if (frame < 0 || frame >= m.num_frames) throw InvalidArgument("ShardWriter: " + where + " out of range");
  auto check = [&](int w, int h, int c, int ew, int eh, int ec, const char* what) {
    if (w != ew || h != eh || c != ec)
      throw InvalidArgument("ShardWriter: " + where + ": " + what + " is " + std::to_string(w) + "x" +
                            std::to_string(h) + "x" + std::to_string(c) + ", expected " + std::to_string(ew) + "x" +
                            std::to_string(eh) + "x" + std::to_string(ec));
  };
  const int W = m.width, H = m.height;
  check(left.width, left.height, left.channels, W, H, 3, "image");
  check(prior.width, prior.height, prior.channels, W, H, 1, "prior_mask");
  if (m.stereo) {
    if (!right) throw InvalidArgument("ShardWriter: " + where + ": stereo sequence needs a right image");
    check(right->width, right->height, right->channels, W, H, 3, "right image");
  }
  if (impl_->codec == ShardImageCodec::kJpeg) {
    auto jl = EncodeJpeg(left, impl_->jpeg_quality);
    std::vector<uint8_t> jr;
    if (m.stereo) jr = EncodeJpeg(*right, impl_->jpeg_quality);
    std::lock_guard<std::mutex> lock(h5::Mutex());
    s->jpeg_left[size_t(frame)] = std::move(jl);
    if (m.stereo) s->jpeg_right[size_t(frame)] = std::move(jr);
  } else {
    impl_->WriteChunk(s->images, frame, 4, left.data.data(), left.size(), "images");
    if (m.stereo) impl_->WriteChunk(s->right, frame, 4, right->data.data(), right->size(), "images_right");
  }
  impl_->WriteChunk(s->prior, frame, 3, prior.data.data(), prior.size(), "prior_mask");
  if (m.gt_depth && gt.depth) {
    check(gt.depth->width, gt.depth->height, gt.depth->channels, W, H, 1, "gt depth");
    impl_->WriteFloatChunk(s->depth, frame, gt.depth->data, "gt/depth");
  }
  if (m.gt_dynamic_mask && gt.dynamic_mask) {
    check(gt.dynamic_mask->width, gt.dynamic_mask->height, gt.dynamic_mask->channels, W, H, 1, "gt dynamic mask");
    impl_->WriteChunk(s->dyn, frame, 3, gt.dynamic_mask->data.data(), gt.dynamic_mask->size(), "gt/dynamic_mask");
  }
  if (m.gt_object_mask && gt.object_mask) {
    check(gt.object_mask->width, gt.object_mask->height, gt.object_mask->channels, W, H, 1, "gt object mask");
    impl_->WriteChunk(s->obj, frame, 3, gt.object_mask->data.data(), gt.object_mask->size(), "gt/object_mask");
  }
  if (s->flow.valid() && gt.flow && frame < m.num_frames - 1) {
    check(gt.flow->width, gt.flow->height, gt.flow->channels, W, H, 2, "gt flow");
    impl_->WriteFloatChunk(s->flow, frame, gt.flow->data, "gt/flow");
  }
  std::lock_guard<std::mutex> lock(h5::Mutex());
  s->written[size_t(frame)] = 1;
}

void ShardWriter::EndSequence(int seq, const std::vector<Intrinsics>& K, const std::vector<double>& ts,
                              const ShardPairs& pairs, const std::vector<geo::Pose7>& gt_poses) {
  std::lock_guard<std::mutex> lock(h5::Mutex());
  if (seq < 0 || seq >= int(impl_->seqs.size())) throw InvalidArgument("ShardWriter: bad sequence handle");
  Impl::Seq& s = *impl_->seqs[size_t(seq)];
  const auto& m = s.meta;
  const std::string& f = path_;
  const hsize_t N = hsize_t(m.num_frames);
  for (int i = 0; i < m.num_frames; ++i)
    if (!s.written[size_t(i)])
      throw InvalidArgument("ShardWriter: sequence '" + m.name + "' frame " + std::to_string(i) + " never written");
  if (K.size() != N || ts.size() != N)
    throw InvalidArgument("ShardWriter: sequence '" + m.name + "': intrinsics/timestamps need num_frames entries");
  const size_t M = pairs.pairs.size();
  if (pairs.flow.size() != M || pairs.init_pose.size() != M)
    throw InvalidArgument("ShardWriter: sequence '" + m.name + "': pairs, flow, init_pose sizes differ");
  if (impl_->codec == ShardImageCodec::kJpeg) {
    // One u8 byte array per image stream + index [N,3] = (offset, length, CRC-32 of the bytes).
    auto write_jpeg = [&](std::vector<std::vector<uint8_t>>& frames, const char* name, const std::string& index) {
      std::vector<int64_t> idx;
      size_t total = 0;
      for (const auto& b : frames) total += b.size();
      std::vector<uint8_t> all;
      all.reserve(total);
      for (const auto& b : frames) {
        idx.push_back(int64_t(all.size()));
        idx.push_back(int64_t(b.size()));
        idx.push_back(int64_t(crc32(0L, b.data(), uInt(b.size()))));
        all.insert(all.end(), b.begin(), b.end());
      }
      auto d = h5::CreateDataset(s.group, name, H5T_STD_U8LE, {hsize_t(all.size())}, {}, -1, f);
      h5::WriteAll(d, H5T_NATIVE_UINT8, all.data(), f, name);
      h5::WriteAttr(d, "codec", std::string("jpeg"));
      h5::WriteAttr(d, "jpeg_quality", int64_t(impl_->jpeg_quality));
      h5::WriteAttr(d, "channels", int64_t(3));
      auto di = h5::CreateDataset(s.group, index, H5T_STD_I64LE, {N, 3}, {}, -1, f);
      h5::WriteAll(di, H5T_NATIVE_INT64, idx.data(), f, index);
      h5::WriteAttr(di, "columns", std::string("byte offset, byte length, CRC-32 (zlib) of the JPEG bytes"));
      frames.clear();
      frames.shrink_to_fit();
    };
    write_jpeg(s.jpeg_left, "images", "images_index");
    if (m.stereo) write_jpeg(s.jpeg_right, "images_right", "images_right_index");
  }
  std::vector<float> k4;
  for (const auto& k : K) k4.insert(k4.end(), {float(k.fx), float(k.fy), float(k.cx), float(k.cy)});
  auto d = h5::CreateDataset(s.group, "intrinsics", H5T_IEEE_F32LE, {N, 4}, {}, -1, f);
  h5::WriteAll(d, H5T_NATIVE_FLOAT, k4.data(), f, "intrinsics");
  d = h5::CreateDataset(s.group, "timestamps", H5T_IEEE_F64LE, {N}, {}, -1, f);
  h5::WriteAll(d, H5T_NATIVE_DOUBLE, ts.data(), f, "timestamps");
  d = h5::CreateDataset(s.group, "pairs", H5T_STD_I32LE, {M, 2}, {}, -1, f);
  if (M) h5::WriteAll(d, H5T_NATIVE_INT32, pairs.pairs.data(), f, "pairs");
  d = h5::CreateDataset(s.group, "pair_flow", H5T_IEEE_F32LE, {M}, {}, -1, f);
  if (M) h5::WriteAll(d, H5T_NATIVE_FLOAT, pairs.flow.data(), f, "pair_flow");
  std::vector<float> ip;
  for (const auto& p : pairs.init_pose) ip.insert(ip.end(), p.begin(), p.end());
  d = h5::CreateDataset(s.group, "init_pose", H5T_IEEE_F32LE, {M, 7}, {}, -1, f);
  if (M) h5::WriteAll(d, H5T_NATIVE_FLOAT, ip.data(), f, "init_pose");
  if (m.gt_poses) {
    if (gt_poses.size() != N)
      throw InvalidArgument("ShardWriter: sequence '" + m.name + "': gt poses need num_frames entries");
    d = h5::CreateDataset(s.gt, "poses", H5T_IEEE_F64LE, {N, 7}, {}, -1, f);
    h5::WriteAll(d, H5T_NATIVE_DOUBLE, gt_poses.data(), f, "gt/poses");
  }
  s.ended = true;
  // Release dataset handles early (a shard can hold many sequences).
  s.images.Reset(); s.right.Reset(); s.prior.Reset(); s.depth.Reset(); s.dyn.Reset(); s.obj.Reset(); s.flow.Reset();
  s.gt.Reset(); s.group.Reset();
}

void ShardWriter::Commit() {
  if (impl_->aborted) throw InvalidArgument("ShardWriter: Commit after Abort");
  if (impl_->committed) return;
  try {
    {
      std::lock_guard<std::mutex> lock(h5::Mutex());
      for (const auto& s : impl_->seqs)
        if (!s->ended) throw InvalidArgument("ShardWriter: sequence '" + s->meta.name + "' was not ended");
      impl_->seqs.clear();
      impl_->sequences.Reset();
      if (H5Fflush(impl_->file, H5F_SCOPE_GLOBAL) < 0) throw IoError(path_, "flush failed: " + h5::LastError());
      const hid_t fid = impl_->file.release();
      if (H5Fclose(fid) < 0) throw IoError(path_, "close failed (disk full?): " + h5::LastError());
    }
    FsyncPath(temp_, false);
    if (std::rename(temp_.c_str(), path_.c_str()) != 0)
      throw IoError(path_, std::string("cannot rename the temp file into place: ") + std::strerror(errno));
    FsyncPath(fs::absolute(fs::path(path_)).parent_path().string(), true);
    impl_->committed = true;
  } catch (...) {
    Abort();
    throw;
  }
}

}  // namespace data
}  // namespace d3flow
