// torch.save zip format: a small zip reader/writer and the subset of the pickle machine a state dict needs.
#include "core/dino/state_dict.h"

#include <torch/torch.h>

#include <array>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <functional>
#include <map>
#include <memory>

#include "common/error.h"

namespace d3flow {
namespace dino {

namespace {

// ---- zip ---------------------------------------------------------------------------------------------------

uint32_t Crc32(const uint8_t* p, size_t n) {
  static const std::array<uint32_t, 256> table = [] {
    std::array<uint32_t, 256> t{};
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  uint32_t c = 0xFFFFFFFFu;
  for (size_t i = 0; i < n; ++i) c = table[(c ^ p[i]) & 0xFF] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

uint64_t Le(const uint8_t* p, int bytes) {
  uint64_t v = 0;
  for (int i = bytes - 1; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}

struct ZipEntry {
  uint64_t offset = 0;  // of the member's data
  uint64_t size = 0;
};

class ZipReader {
 public:
  ZipReader(const std::string& path, std::vector<uint8_t> bytes) : path_(path), b_(std::move(bytes)) {
    const size_t n = b_.size();
    if (n < 22) throw IoError(path_, "too short for a zip file (" + std::to_string(n) + " bytes)");
    size_t eocd = std::string::npos;
    const size_t lo = n > 22 + 65535 ? n - 22 - 65535 : 0;
    for (size_t i = n - 22 + 1; i-- > lo;)
      if (Le(&b_[i], 4) == 0x06054b50u) {
        eocd = i;
        break;
      }
    if (eocd == std::string::npos) throw IoError(path_, "no zip end-of-central-directory record (truncated?)");
    uint64_t count = Le(&b_[eocd + 10], 2), cd_off = Le(&b_[eocd + 16], 4);
    if ((count == 0xFFFF || cd_off == 0xFFFFFFFFu) && eocd >= 20 && Le(&b_[eocd - 20], 4) == 0x07064b50u) {
      const uint64_t z64 = Le(&b_[eocd - 20 + 8], 8);
      Need(z64, 56, "zip64 end of central directory");
      if (Le(&b_[z64], 4) != 0x06064b50u) throw IoError(path_, "bad zip64 end-of-central-directory record");
      count = Le(&b_[z64 + 32], 8);
      cd_off = Le(&b_[z64 + 48], 8);
    }
    uint64_t p = cd_off;
    for (uint64_t k = 0; k < count; ++k) {
      Need(p, 46, "central directory");
      if (Le(&b_[p], 4) != 0x02014b50u) throw IoError(path_, "bad zip central directory entry " + std::to_string(k));
      const uint64_t method = Le(&b_[p + 10], 2);
      uint64_t csize = Le(&b_[p + 20], 4), usize = Le(&b_[p + 24], 4);
      const uint64_t nlen = Le(&b_[p + 28], 2), xlen = Le(&b_[p + 30], 2), clen = Le(&b_[p + 32], 2);
      uint64_t lho = Le(&b_[p + 42], 4);
      Need(p + 46, nlen + xlen + clen, "central directory entry");
      const std::string name(reinterpret_cast<const char*>(&b_[p + 46]), nlen);
      // zip64 extra field: the 0xFFFFFFFF fields follow in the order usize, csize, offset.
      for (uint64_t x = p + 46 + nlen; x + 4 <= p + 46 + nlen + xlen;) {
        const uint64_t id = Le(&b_[x], 2), len = Le(&b_[x + 2], 2);
        if (id == 0x0001) {
          uint64_t q = x + 4;
          if (usize == 0xFFFFFFFFu) usize = Le(&b_[q], 8), q += 8;
          if (csize == 0xFFFFFFFFu) csize = Le(&b_[q], 8), q += 8;
          if (lho == 0xFFFFFFFFu) lho = Le(&b_[q], 8);
        }
        x += 4 + len;
      }
      if (method != 0)
        throw IoError(path_, "zip member " + name + " is compressed (method " + std::to_string(method) +
                                 "); torch.save writes stored members");
      Need(lho, 30, "local header of " + name);
      if (Le(&b_[lho], 4) != 0x04034b50u) throw IoError(path_, "bad zip local header of " + name);
      const uint64_t data = lho + 30 + Le(&b_[lho + 26], 2) + Le(&b_[lho + 28], 2);
      Need(data, usize, "data of " + name);
      entries_[name] = {data, usize};
      p += 46 + nlen + xlen + clen;
    }
  }

  bool Has(const std::string& name) const { return entries_.count(name) > 0; }
  const std::map<std::string, ZipEntry>& entries() const { return entries_; }
  const uint8_t* Data(const std::string& name, uint64_t* size) const {
    auto it = entries_.find(name);
    if (it == entries_.end()) throw IoError(path_, "zip member " + name + " missing");
    *size = it->second.size;
    return b_.data() + it->second.offset;
  }

 private:
  void Need(uint64_t off, uint64_t len, const std::string& what) const {
    if (off > b_.size() || len > b_.size() - off) throw IoError(path_, "truncated zip (" + what + ")");
  }
  std::string path_;
  std::vector<uint8_t> b_;
  std::map<std::string, ZipEntry> entries_;
};

class ZipWriter {
 public:
  void Add(const std::string& name, const uint8_t* data, size_t size) {
    if (size >= 0xFFFFFFFFu || out_.size() + size >= 0xFFFFFFFFu)
      throw InvalidArgument("WriteTorchStateDict: more than 4 GiB (zip64 writing not supported)");
    Member m{name, uint64_t(out_.size()), Crc32(data, size), uint32_t(size)};
    Put(0x04034b50u, 4), Put(20, 2), Put(0, 2), Put(0, 2), Put(0, 2), Put(0, 2);  // sig, version, flags, method, time, date
    Put(m.crc, 4), Put(m.size, 4), Put(m.size, 4), Put(name.size(), 2);
    // Pad the data start to 64 bytes through the extra field, as torch.save does (lets readers mmap tensors).
    const size_t base = out_.size() + 2 + name.size();
    const size_t pad = (64 - (base + 4) % 64) % 64;
    Put(4 + pad, 2);
    out_.insert(out_.end(), name.begin(), name.end());
    Put(0x4246, 2), Put(pad, 2);  // "FB" padding record
    out_.insert(out_.end(), pad, 'Z');
    out_.insert(out_.end(), data, data + size);
    members_.push_back(m);
  }
  std::vector<uint8_t> Finish() {
    const uint64_t cd = out_.size();
    for (const auto& m : members_) {
      Put(0x02014b50u, 4), Put(20, 2), Put(20, 2), Put(0, 2), Put(0, 2), Put(0, 2), Put(0, 2);
      Put(m.crc, 4), Put(m.size, 4), Put(m.size, 4), Put(m.name.size(), 2), Put(0, 2), Put(0, 2);
      Put(0, 2), Put(0, 2), Put(0, 4), Put(m.offset, 4);
      out_.insert(out_.end(), m.name.begin(), m.name.end());
    }
    const uint64_t cd_size = out_.size() - cd;
    Put(0x06054b50u, 4), Put(0, 2), Put(0, 2), Put(members_.size(), 2), Put(members_.size(), 2);
    Put(cd_size, 4), Put(cd, 4), Put(0, 2);
    return std::move(out_);
  }

 private:
  struct Member {
    std::string name;
    uint64_t offset;
    uint32_t crc, size;
  };
  void Put(uint64_t v, int bytes) {
    for (int i = 0; i < bytes; ++i) out_.push_back(uint8_t(v >> (8 * i)));
  }
  std::vector<uint8_t> out_;
  std::vector<Member> members_;
};

// ---- pickle values -----------------------------------------------------------------------------------------

struct Value;
using VPtr = std::shared_ptr<Value>;
struct Value {
  enum Kind { kNone, kBool, kInt, kFloat, kStr, kTuple, kList, kDict, kGlobal, kStorage, kTensor, kOther } kind = kNone;
  int64_t i = 0;
  double f = 0;
  std::string s;                                // str, global "module.name", storage dtype name
  std::vector<VPtr> items;                      // tuple / list
  std::vector<std::pair<VPtr, VPtr>> dict;      // dict (insertion order)
  at::Tensor tensor;                            // storage (1-D, its dtype) or tensor
};
VPtr Make(Value::Kind k) {
  auto v = std::make_shared<Value>();
  v->kind = k;
  return v;
}

at::ScalarType StorageDtype(const std::string& global, const std::string& path) {
  static const std::map<std::string, at::ScalarType> m = {
      {"torch.FloatStorage", at::kFloat},   {"torch.DoubleStorage", at::kDouble}, {"torch.HalfStorage", at::kHalf},
      {"torch.BFloat16Storage", at::kBFloat16}, {"torch.LongStorage", at::kLong}, {"torch.IntStorage", at::kInt},
      {"torch.ShortStorage", at::kShort},   {"torch.CharStorage", at::kChar},     {"torch.ByteStorage", at::kByte},
      {"torch.BoolStorage", at::kBool},     {"torch.UntypedStorage", at::kByte}};
  auto it = m.find(global);
  if (it == m.end()) throw IoError(path, "unsupported storage type " + global + " in data.pkl");
  return it->second;
}

std::vector<int64_t> IntList(const VPtr& v, const std::string& what, const std::string& path) {
  if (v->kind != Value::kTuple && v->kind != Value::kList) throw IoError(path, "data.pkl: " + what + " is not a tuple");
  std::vector<int64_t> out;
  for (const auto& e : v->items) {
    if (e->kind != Value::kInt) throw IoError(path, "data.pkl: " + what + " holds a non-integer");
    out.push_back(e->i);
  }
  return out;
}

// The pickle machine: opcodes of protocols 2-4 that torch.save emits for dicts of tensors.
class Unpickler {
 public:
  Unpickler(const std::string& path, const uint8_t* p, size_t n, std::function<at::Tensor(const std::string&, at::ScalarType, int64_t)> storage)
      : path_(path), p_(p), n_(n), storage_(std::move(storage)) {}

  VPtr Run() {
    for (;;) {
      const uint8_t op = Byte();
      switch (op) {
        case 0x80: Byte(); break;                                     // PROTO
        case 0x95: Take(8); break;                                    // FRAME
        case '.': if (stack_.empty()) Fail("empty stack at STOP"); return stack_.back();
        case '(': marks_.push_back(stack_.size()); break;             // MARK
        case ')': stack_.push_back(Make(Value::kTuple)); break;       // EMPTY_TUPLE
        case ']': stack_.push_back(Make(Value::kList)); break;        // EMPTY_LIST
        case '}': stack_.push_back(Make(Value::kDict)); break;        // EMPTY_DICT
        case 'N': stack_.push_back(Make(Value::kNone)); break;
        case 0x88: case 0x89: { auto v = Make(Value::kBool); v->i = op == 0x88; stack_.push_back(v); break; }
        case 'K': PushInt(int64_t(Le(Take(1), 1))); break;            // BININT1
        case 'M': PushInt(int64_t(Le(Take(2), 2))); break;            // BININT2
        case 'J': PushInt(int64_t(int32_t(uint32_t(Le(Take(4), 4))))); break;  // BININT
        case 0x8a: {                                                  // LONG1
          const int len = Byte();
          if (len > 8) Fail("LONG1 wider than 64 bits");
          const uint8_t* b = Take(size_t(len));
          uint64_t u = len ? Le(b, len) : 0;
          if (len && len < 8 && (b[len - 1] & 0x80)) u |= ~uint64_t(0) << (8 * len);
          PushInt(int64_t(u));
          break;
        }
        case 'G': {                                                   // BINFLOAT (big-endian double)
          const uint8_t* b = Take(8);
          uint64_t u = 0;
          for (int k = 0; k < 8; ++k) u = (u << 8) | b[k];
          auto v = Make(Value::kFloat);
          std::memcpy(&v->f, &u, 8);
          stack_.push_back(v);
          break;
        }
        case 'X': PushStr(size_t(Le(Take(4), 4))); break;             // BINUNICODE
        case 0x8c: PushStr(Byte()); break;                            // SHORT_BINUNICODE
        case 'T': PushStr(size_t(Le(Take(4), 4))); break;             // BINSTRING
        case 'U': PushStr(Byte()); break;                             // SHORT_BINSTRING
        case 'B': PushStr(size_t(Le(Take(4), 4))); break;             // BINBYTES
        case 'C': PushStr(Byte()); break;                             // SHORT_BINBYTES
        case 'c': {                                                   // GLOBAL module\nname\n
          const std::string mod = Line(), name = Line();
          auto v = Make(Value::kGlobal);
          v->s = mod + "." + name;
          stack_.push_back(v);
          break;
        }
        case 0x93: {                                                  // STACK_GLOBAL
          VPtr name = Pop(), mod = Pop();
          auto v = Make(Value::kGlobal);
          v->s = mod->s + "." + name->s;
          stack_.push_back(v);
          break;
        }
        case 'q': memo_[Le(Take(1), 1)] = Top(); break;               // BINPUT
        case 'r': memo_[Le(Take(4), 4)] = Top(); break;               // LONG_BINPUT
        case 0x94: memo_[memo_.size()] = Top(); break;                // MEMOIZE
        case 'h': stack_.push_back(Memo(Le(Take(1), 1))); break;      // BINGET
        case 'j': stack_.push_back(Memo(Le(Take(4), 4))); break;      // LONG_BINGET
        case 't': { auto v = Make(Value::kTuple); v->items = PopMark(); stack_.push_back(v); break; }
        case 0x85: case 0x86: case 0x87: {                            // TUPLE1..3
          const size_t k = size_t(op - 0x84);
          if (stack_.size() < k) Fail("stack underflow in TUPLEn");
          auto v = Make(Value::kTuple);
          v->items.assign(stack_.end() - long(k), stack_.end());
          stack_.resize(stack_.size() - k);
          stack_.push_back(v);
          break;
        }
        case 'l': { auto v = Make(Value::kList); v->items = PopMark(); stack_.push_back(v); break; }
        case 'a': { VPtr x = Pop(); Top()->items.push_back(x); break; }  // APPEND
        case 'e': { auto xs = PopMark(); auto& it = Top()->items; it.insert(it.end(), xs.begin(), xs.end()); break; }
        case 'd': { auto v = Make(Value::kDict); auto xs = PopMark(); SetItems(v, xs); stack_.push_back(v); break; }
        case 's': { VPtr val = Pop(), key = Pop(); SetItems(Top(), {key, val}); break; }  // SETITEM
        case 'u': { auto xs = PopMark(); SetItems(Top(), xs); break; }                      // SETITEMS
        case 'Q': {                                                   // BINPERSID
          VPtr pid = Pop();
          if (pid->kind != Value::kTuple || pid->items.size() < 5 || pid->items[0]->s != "storage")
            Fail("persistent id is not ('storage', type, key, location, numel)");
          auto v = Make(Value::kStorage);
          const at::ScalarType dt = StorageDtype(pid->items[1]->s, path_);
          v->tensor = storage_(pid->items[2]->s, dt, pid->items[4]->i);
          stack_.push_back(v);
          break;
        }
        case 'R': { VPtr args = Pop(), fn = Pop(); stack_.push_back(Reduce(fn, args)); break; }  // REDUCE
        case 0x81: { VPtr args = Pop(), cls = Pop(); stack_.push_back(Reduce(cls, args)); break; }  // NEWOBJ
        case 'b': Pop(); break;  // BUILD: the state of an OrderedDict (its _metadata) or of other objects; ignored
        case '0': Pop(); break;  // POP
        case '1': PopMark(); break;  // POP_MARK
        case '2': stack_.push_back(Top()); break;  // DUP
        default: {
          char hex[8];
          std::snprintf(hex, sizeof hex, "0x%02x", op);
          Fail(std::string("unsupported pickle opcode ") + hex + " at byte " + std::to_string(pos_ - 1));
        }
      }
    }
  }

 private:
  [[noreturn]] void Fail(const std::string& why) const { throw IoError(path_, "data.pkl: " + why); }
  uint8_t Byte() { return *Take(1); }
  const uint8_t* Take(size_t k) {
    if (k > n_ - pos_) Fail("truncated pickle");
    const uint8_t* r = p_ + pos_;
    pos_ += k;
    return r;
  }
  std::string Line() {
    std::string s;
    for (;;) {
      const char c = char(Byte());
      if (c == '\n') return s;
      s.push_back(c);
    }
  }
  void PushInt(int64_t x) {
    auto v = Make(Value::kInt);
    v->i = x;
    stack_.push_back(v);
  }
  void PushStr(size_t len) {
    auto v = Make(Value::kStr);
    const uint8_t* b = Take(len);
    v->s.assign(reinterpret_cast<const char*>(b), len);
    stack_.push_back(v);
  }
  VPtr Pop() {
    if (stack_.empty()) Fail("stack underflow");
    VPtr v = stack_.back();
    stack_.pop_back();
    return v;
  }
  VPtr Top() {
    if (stack_.empty()) Fail("stack underflow");
    return stack_.back();
  }
  VPtr Memo(uint64_t k) {
    auto it = memo_.find(k);
    if (it == memo_.end()) Fail("memo key " + std::to_string(k) + " missing");
    return it->second;
  }
  std::vector<VPtr> PopMark() {
    if (marks_.empty()) Fail("no MARK");
    const size_t m = marks_.back();
    marks_.pop_back();
    std::vector<VPtr> xs(stack_.begin() + long(m), stack_.end());
    stack_.resize(m);
    return xs;
  }
  void SetItems(const VPtr& d, const std::vector<VPtr>& kv) {
    if (d->kind != Value::kDict) Fail("SETITEM(S) on a non-dict");
    for (size_t k = 0; k + 1 < kv.size(); k += 2) d->dict.emplace_back(kv[k], kv[k + 1]);
  }
  VPtr Reduce(const VPtr& fn, const VPtr& args) {
    const std::string& g = fn->s;
    if (g == "collections.OrderedDict" || g == "builtins.dict" || g == "__builtin__.dict") {
      auto d = Make(Value::kDict);
      if (!args->items.empty() && args->items[0]->kind == Value::kList)  // OrderedDict([(k, v), ...])
        for (const auto& kv : args->items[0]->items)
          if (kv->items.size() == 2) d->dict.emplace_back(kv->items[0], kv->items[1]);
      return d;
    }
    if (g == "torch._utils._rebuild_tensor_v2" || g == "torch._utils._rebuild_tensor") {
      if (args->items.size() < 4 || args->items[0]->kind != Value::kStorage) Fail(g + ": unexpected arguments");
      const int64_t offset = args->items[1]->i;
      const auto size = IntList(args->items[2], "tensor size", path_);
      const auto stride = IntList(args->items[3], "tensor stride", path_);
      const at::Tensor& st = args->items[0]->tensor;
      int64_t need = offset + 1;
      for (size_t k = 0; k < size.size(); ++k) {
        if (size[k] == 0) need = 0;
        if (need) need += (size[k] - 1) * stride[k];
      }
      if (need > st.numel()) Fail("tensor view exceeds its storage");
      auto v = Make(Value::kTensor);
      v->tensor = st.as_strided(size, stride, offset).contiguous();
      return v;
    }
    // LibTorch's own pickler (torch::pickle_save) wraps typed containers: the first argument is the value.
    if (g == "torch.jit._pickle.restore_type_tag" || g == "torch.jit._pickle.build_intlist" ||
        g == "torch.jit._pickle.build_doublelist" || g == "torch.jit._pickle.build_boollist" ||
        g == "torch.jit._pickle.build_tensorlist") {
      if (args->items.empty()) Fail(g + ": no arguments");
      return args->items[0];
    }
    if (g == "torch._utils._rebuild_parameter" || g == "torch._utils._rebuild_parameter_with_state") {
      if (args->items.empty() || args->items[0]->kind != Value::kTensor) Fail(g + ": unexpected arguments");
      return args->items[0];
    }
    auto v = Make(Value::kOther);  // e.g. torch.device, argparse.Namespace in training checkpoints: not needed
    v->s = g;
    return v;
  }

  std::string path_;
  const uint8_t* p_;
  size_t n_, pos_ = 0;
  std::function<at::Tensor(const std::string&, at::ScalarType, int64_t)> storage_;
  std::vector<VPtr> stack_;
  std::vector<size_t> marks_;
  std::map<uint64_t, VPtr> memo_;
};

std::vector<uint8_t> ReadAll(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw IoError(path, "cannot open checkpoint (missing or unreadable)");
  f.seekg(0, std::ios::end);
  const std::streamoff n = f.tellg();
  if (n < 0) throw IoError(path, "cannot determine the file size");
  f.seekg(0, std::ios::beg);
  std::vector<uint8_t> b(static_cast<size_t>(n));
  if (n > 0 && !f.read(reinterpret_cast<char*>(b.data()), n)) throw IoError(path, "read failed");
  return b;
}

// ---- pickle writer (protocol 2, the opcodes torch.save uses) -----------------------------------------------

class PickleWriter {
 public:
  void Op(uint8_t o) { out_.push_back(o); }
  void Str(const std::string& s) {
    Op('X');
    U32(uint32_t(s.size()));
    out_.insert(out_.end(), s.begin(), s.end());
  }
  void Global(const std::string& mod, const std::string& name) {
    Op('c');
    out_.insert(out_.end(), mod.begin(), mod.end());
    Op('\n');
    out_.insert(out_.end(), name.begin(), name.end());
    Op('\n');
  }
  void Int(int64_t v) {
    if (v >= 0 && v < 256) {
      Op('K');
      Op(uint8_t(v));
    } else if (v >= INT32_MIN && v <= INT32_MAX) {
      Op('J');
      U32(uint32_t(int32_t(v)));
    } else {
      Op(0x8a);
      Op(8);
      for (int i = 0; i < 8; ++i) Op(uint8_t(uint64_t(v) >> (8 * i)));
    }
  }
  void IntTuple(const std::vector<int64_t>& v) {
    Op('(');
    for (int64_t x : v) Int(x);
    Op('t');
  }
  void Put() {  // BINPUT / LONG_BINPUT of the top of the stack, as Python's pickler memoizes
    if (memo_ < 256) {
      Op('q');
      Op(uint8_t(memo_));
    } else {
      Op('r');
      U32(memo_);
    }
    ++memo_;
  }
  std::vector<uint8_t>& bytes() { return out_; }

 private:
  void U32(uint32_t v) {
    for (int i = 0; i < 4; ++i) Op(uint8_t(v >> (8 * i)));
  }
  std::vector<uint8_t> out_;
  uint32_t memo_ = 0;
};

std::string StorageName(at::ScalarType t) {
  switch (t) {
    case at::kFloat: return "FloatStorage";
    case at::kDouble: return "DoubleStorage";
    case at::kHalf: return "HalfStorage";
    case at::kBFloat16: return "BFloat16Storage";
    case at::kLong: return "LongStorage";
    case at::kInt: return "IntStorage";
    case at::kByte: return "ByteStorage";
    case at::kBool: return "BoolStorage";
    default: throw InvalidArgument(std::string("WriteTorchStateDict: unsupported dtype ") + c10::toString(t));
  }
}

}  // namespace

StateDict ReadTorchStateDict(const std::string& path, const std::string& checkpoint_key) {
  std::vector<uint8_t> bytes = ReadAll(path);
  if (bytes.size() >= 2 && bytes[0] == 0x80 && bytes[1] <= 5)
    throw IoError(path, "legacy (pre-1.6, non-zip) torch.save format; re-save it in Python with "
                        "torch.save(dict(torch.load(f)), f2)");
  if (bytes.size() < 4 || Le(bytes.data(), 4) != 0x04034b50u)
    throw IoError(path, "not a torch.save zip file (no zip signature)");
  ZipReader zip(path, std::move(bytes));
  std::string prefix;
  for (const auto& e : zip.entries()) {
    const std::string& n = e.first;
    if (n.size() >= 8 && n.compare(n.size() - 8, 8, "data.pkl") == 0 &&
        (n.size() == 8 || n[n.size() - 9] == '/') && n.find('/') == n.rfind('/')) {
      prefix = n.substr(0, n.size() - 8);
      break;
    }
  }
  if (!zip.Has(prefix + "data.pkl")) throw IoError(path, "zip holds no <archive>/data.pkl (not a torch.save file)");
  std::map<std::string, at::Tensor> storages;
  auto load_storage = [&](const std::string& key, at::ScalarType dt, int64_t numel) {
    auto it = storages.find(key);
    if (it != storages.end()) return it->second;
    uint64_t size = 0;
    const uint8_t* d = zip.Data(prefix + "data/" + key, &size);
    const int64_t item = int64_t(c10::elementSize(dt));
    if (numel < 0 || uint64_t(numel * item) > size)
      throw IoError(path, "storage data/" + key + " holds " + std::to_string(size) + " bytes, expected " +
                              std::to_string(numel * item));
    at::Tensor t = torch::empty({numel}, torch::TensorOptions().dtype(dt));
    if (numel) std::memcpy(t.data_ptr(), d, size_t(numel * item));  // little-endian files on little-endian hosts
    storages[key] = t;
    return t;
  };
  uint64_t pkl_size = 0;
  const uint8_t* pkl = zip.Data(prefix + "data.pkl", &pkl_size);
  Unpickler up(path, pkl, size_t(pkl_size), load_storage);
  VPtr root = up.Run();
  if (root->kind != Value::kDict) throw IoError(path, "data.pkl does not hold a dict (state dict expected)");
  bool any_tensor = false;
  for (const auto& kv : root->dict) any_tensor = any_tensor || kv.second->kind == Value::kTensor;
  if (!any_tensor) {
    std::vector<std::string> keys = {checkpoint_key};
    if (checkpoint_key.empty()) keys = {"teacher", "student", "model", "state_dict"};
    VPtr inner;
    for (const auto& k : keys) {
      for (const auto& kv : root->dict)
        if (kv.first->kind == Value::kStr && kv.first->s == k && kv.second->kind == Value::kDict) inner = kv.second;
      if (inner) break;
    }
    if (!inner) throw IoError(path, "no tensors at the top level and no checkpoint key '" +
                                        (checkpoint_key.empty() ? std::string("teacher|student|model|state_dict")
                                                                : checkpoint_key) + "' holding a dict");
    root = inner;
  }
  StateDict sd;
  for (const auto& kv : root->dict)
    if (kv.first->kind == Value::kStr && kv.second->kind == Value::kTensor) sd.emplace_back(kv.first->s, kv.second->tensor);
  return sd;
}

void WriteTorchStateDict(const std::string& path, const StateDict& entries, bool ordered_dict) {
  PickleWriter w;
  w.Op(0x80);
  w.Op(2);
  if (ordered_dict) {
    w.Global("collections", "OrderedDict");
    w.Put();
    w.Op(')');
    w.Op('R');
  } else {
    w.Op('}');
  }
  w.Put();
  std::vector<at::Tensor> blobs;
  w.Op('(');
  for (size_t k = 0; k < entries.size(); ++k) {
    const at::Tensor t = entries[k].second.detach().to(torch::kCPU).contiguous();
    const std::string key = std::to_string(k);
    w.Str(entries[k].first);
    w.Put();
    w.Global("torch._utils", "_rebuild_tensor_v2");
    w.Put();
    w.Op('(');
    w.Op('(');  // persistent id tuple
    w.Str("storage");
    w.Put();
    w.Global("torch", StorageName(t.scalar_type()));
    w.Put();
    w.Str(key);
    w.Put();
    w.Str("cpu");
    w.Put();
    w.Int(t.numel());
    w.Op('t');
    w.Put();
    w.Op('Q');
    w.Int(0);
    w.IntTuple(t.sizes().vec());
    w.Put();
    w.IntTuple(t.strides().vec());
    w.Put();
    w.Op(0x89);  // requires_grad False
    w.Global("collections", "OrderedDict");
    w.Put();
    w.Op(')');
    w.Op('R');
    w.Put();
    w.Op('t');
    w.Put();
    w.Op('R');
    w.Put();
    blobs.push_back(t);
  }
  w.Op('u');
  if (ordered_dict) {  // model.state_dict() carries _metadata as instance state (BUILD)
    w.Op('}');
    w.Put();
    w.Str("_metadata");
    w.Put();
    w.Global("collections", "OrderedDict");
    w.Put();
    w.Op(')');
    w.Op('R');
    w.Put();
    w.Op('s');
    w.Op('b');
  }
  w.Op('.');
  ZipWriter zip;
  zip.Add("archive/data.pkl", w.bytes().data(), w.bytes().size());
  const std::string order = "little";
  zip.Add("archive/byteorder", reinterpret_cast<const uint8_t*>(order.data()), order.size());
  for (size_t k = 0; k < blobs.size(); ++k)
    zip.Add("archive/data/" + std::to_string(k), static_cast<const uint8_t*>(blobs[k].data_ptr()),
            size_t(blobs[k].numel()) * blobs[k].element_size());
  zip.Add("archive/version", reinterpret_cast<const uint8_t*>("3\n"), 2);
  const std::vector<uint8_t> out = zip.Finish();
  const std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f) throw IoError(path, "cannot write");
    f.write(reinterpret_cast<const char*>(out.data()), std::streamsize(out.size()));
    if (!f) throw IoError(path, "write failed");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) throw IoError(path, "cannot rename the temporary file");
}

StateDict StripPrefixes(StateDict sd, const std::vector<std::string>& prefixes) {
  for (auto& e : sd)
    for (const auto& p : prefixes)
      if (e.first.compare(0, p.size(), p) == 0) {
        e.first = e.first.substr(p.size());
        break;
      }
  return sd;
}

}  // namespace dino
}  // namespace d3flow
