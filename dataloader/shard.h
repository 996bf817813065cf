// HDF5 training shards (schema: docs/shard_format.md): an atomic writer and a random-access reader that keeps
// every HDF5 call on one I/O thread (under h5::Mutex) and decodes chunks on worker threads.
//
// Ground truth lives only under /sequences/<name>/gt/. The reader never opens that group on its normal paths;
// the one way in is ShardReader::OpenGroundTruth(), which is counted (GroundTruthAccessCount), logged, and
// reported to an observer -- so self-supervised training can prove it never touched ground truth.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <future>
#include <memory>
#include <string>
#include <vector>

#include "dataloader/image.h"
#include "dataloader/sequence.h"

namespace d3flow {
namespace data {

constexpr const char* kShardFormat = "d3flow-shard";
// Highest version this build reads and writes. Shards with raw (deflated u8) images are still written as version 1
// (byte-for-byte the old files); JPEG images make a version-2 shard (docs/shard_format.md).
constexpr int kShardFormatVersion = 2;
constexpr int kShardFormatVersionRaw = 1;

// How the RGB images (left and right) are stored. Prior masks and ground truth are always deflated u8/f32.
enum class ShardImageCodec { kRaw, kJpeg };
std::string ShardImageCodecName(ShardImageCodec c);  // "raw" | "jpeg"
ShardImageCodec ParseShardImageCodec(const std::string& s);  // InvalidArgument naming the value otherwise

struct ShardWriterOptions {
  int deflate_level = 3;                           // prior masks, raw images, ground truth (0..9)
  ShardImageCodec image_codec = ShardImageCodec::kRaw;
  int jpeg_quality = 90;                           // 1..100 (kJpeg)
  // gt/depth and gt/flow stored as IEEE binary16 (an HDF5 16-bit float type; readers get float32 through HDF5's
  // conversion, every reader of any version): half the bytes before deflate, ~3 significant digits (relative
  // error <= 2^-11; depths above 65504 m become +inf = no disparity). For ground-truth shards that must travel
  // (the supervised baseline on the GPU machine); evaluation shards keep float32.
  bool gt_half = false;
  void Validate() const;
};

// Frame pairs of one sequence (from pair selection). pairs[m] = (i, j), i < j.
struct ShardPairs {
  std::vector<std::array<int32_t, 2>> pairs;
  std::vector<float> flow;        // [M] mean sparse LK flow of the pair, px at the stored resolution
  std::vector<geo::Pose7> init_pose;   // [M] T_j_from_i from the essential matrix, unit translation
};

struct ShardSequenceMeta {
  std::string name;
  std::string source_path;
  int num_frames = 0, width = 0, height = 0;
  bool stereo = false;
  double baseline = 0;           // metres (stereo)
  std::string prior;             // "object" | "saliency" | "dino"
  // Ground-truth streams that will be written (under gt/).
  bool gt_poses = false, gt_depth = false, gt_flow = false, gt_dynamic_mask = false, gt_object_mask = false;
};

// Ground truth of one frame for the writer (null = not present).
struct ShardGtFrame {
  const ImageF32* depth = nullptr;         // [H,W,1] metres
  const ImageU8* dynamic_mask = nullptr;   // [H,W,1] 1 static, 0 dynamic
  const ImageU8* object_mask = nullptr;    // [H,W,1] instance id, 0 = background
  const ImageF32* flow = nullptr;          // [H,W,2] forward flow (frames < N-1)
};

// Writes a shard atomically: everything goes to a temp file in the destination folder, which Commit() fsyncs and
// renames over `path`. Destroying the writer without Commit() (or any error) removes the temp file, so no
// partial shard is ever visible. Methods are thread-safe; frames of different sequences may be written from
// different threads (compression runs outside the HDF5 lock). Errors: IoError naming the file and the reason.
class ShardWriter {
 public:
  ShardWriter(const std::string& path, const std::string& source, int deflate_level = 3);
  // kJpeg: images JPEG-encoded on the calling thread (stb_image_write), format_version 2.
  ShardWriter(const std::string& path, const std::string& source, const ShardWriterOptions& options);
  ~ShardWriter();
  ShardWriter(const ShardWriter&) = delete;
  ShardWriter& operator=(const ShardWriter&) = delete;

  // Returns a handle for the sequence. InvalidArgument on a duplicate name or bad sizes.
  int BeginSequence(const ShardSequenceMeta& meta);
  void WriteFrame(int seq, int frame, const ImageU8& left, const ImageU8* right, const ImageU8& prior_mask,
                  const ShardGtFrame& gt = {});
  void EndSequence(int seq, const std::vector<Intrinsics>& intrinsics, const std::vector<double>& timestamps,
                   const ShardPairs& pairs, const std::vector<geo::Pose7>& gt_poses = {});
  void Commit();
  void Abort();  // idempotent; removes the temp file
  const std::string& path() const { return path_; }
  const std::string& temp_path() const { return temp_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string path_, temp_;
};

struct ShardSequenceInfo {
  std::string name, source_path, prior;
  int num_frames = 0, width = 0, height = 0;
  bool has_right = false;
  double baseline = 0;
  std::vector<Intrinsics> intrinsics;  // [N]
  std::vector<double> timestamps;      // [N]
  ShardPairs pairs;
  bool has_ground_truth = false;       // gt/ exists (known from the group listing; gt/ is not opened)
  std::string image_codec = "raw";     // "raw" (deflated u8 chunks) | "jpeg" (version 2)
  int64_t image_bytes = 0;             // stored size of images (+ images_right), bytes
};

struct ShardFrame {
  int sequence = -1, frame = -1;
  ImageU8 image;        // [H,W,3] RGB
  ImageU8 image_right;  // [H,W,3] (empty for mono)
  ImageU8 prior_mask;   // [H,W,1] 1 = static background, 0 = foreground / potentially dynamic
  Intrinsics intrinsics;
  double timestamp = 0;
};

struct ShardReaderOptions {
  int decode_threads = 2;
  void Validate() const;
};

class ShardGroundTruth;

class ShardReader {
 public:
  // Opens and validates the shard (format, version, per-sequence metadata). IoError naming the file on a missing,
  // truncated or foreign file; InvalidArgument for bad options.
  explicit ShardReader(const std::string& path, const ShardReaderOptions& options = {});
  ~ShardReader();
  ShardReader(const ShardReader&) = delete;
  ShardReader& operator=(const ShardReader&) = delete;

  const std::string& path() const;
  int format_version() const;
  const std::string& source() const;
  // "raw", "jpeg", or "mixed" when sequences differ (the codec of each is in ShardSequenceInfo::image_codec).
  std::string image_codec() const;
  const std::vector<ShardSequenceInfo>& sequences() const;
  int FindSequence(const std::string& name) const;  // InvalidArgument when absent
  int64_t total_frames() const;

  // Random access. The future throws IoError on a corrupt chunk (deflate, JPEG or CRC-32 mismatch, naming the file,
  // sequence and frame); InvalidArgument on bad indices (at once). JPEG images decode on the worker threads.
  std::future<ShardFrame> ReadFrameAsync(int seq, int frame);
  ShardFrame ReadFrame(int seq, int frame);
  std::vector<ShardFrame> ReadFrames(int seq, const std::vector<int>& frames);

  // The only door to /sequences/<name>/gt/. Counted, logged and reported to the observer on every call.
  // Throws InvalidArgument when the sequence has no ground truth.
  ShardGroundTruth OpenGroundTruth(int seq);
  // Process-wide number of OpenGroundTruth() calls, and an observer (file, sequence) called on each.
  static int64_t GroundTruthAccessCount();
  static void SetGroundTruthObserver(std::function<void(const std::string& file, const std::string& sequence)> f);

  struct Impl;

 private:
  std::shared_ptr<Impl> impl_;
};

// Ground truth of one sequence, read synchronously (under the HDF5 lock). Obtainable only from OpenGroundTruth.
class ShardGroundTruth {
 public:
  bool has_poses() const;
  bool has_depth() const;
  bool has_flow() const;
  bool has_dynamic_mask() const;
  bool has_object_mask() const;
  std::vector<geo::Pose7> Poses() const;     // [N] T_cw
  ImageF32 Depth(int frame) const;      // [H,W,1]
  ImageF32 Flow(int frame) const;       // [H,W,2], frame < N-1
  ImageU8 DynamicMask(int frame) const; // [H,W,1]
  ImageU8 ObjectMask(int frame) const;  // [H,W,1]

 private:
  friend class ShardReader;
  ShardGroundTruth(std::shared_ptr<ShardReader::Impl> impl, int seq) : impl_(std::move(impl)), seq_(seq) {}
  std::shared_ptr<ShardReader::Impl> impl_;
  int seq_;
};

}  // namespace data
}  // namespace d3flow
