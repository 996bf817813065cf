// NumPy .npy/.npz encode/decode; zip container parsing (stored + deflate, zip64 sizes) via zlib.
#include "dataloader/npy.h"

#include <zlib.h>

#include <cmath>
#include <cstring>
#include <sstream>

#include "common/error.h"
#include "dataloader/file_util.h"

namespace d3flow {
namespace data {

namespace {

size_t ItemSize(const std::string& d, const std::string& origin) {
  if (d.size() < 3) throw IoError(origin, "unsupported npy dtype '" + d + "'");
  if (d[0] == '>') throw IoError(origin, "big-endian npy dtype '" + d + "' is not supported");
  const char kind = d[1];
  if (kind != 'f' && kind != 'u' && kind != 'i' && kind != 'b')
    throw IoError(origin, "unsupported npy dtype '" + d + "' (numeric dtypes only)");
  int n = std::atoi(d.c_str() + 2);
  if (n != 1 && n != 2 && n != 4 && n != 8) throw IoError(origin, "unsupported npy dtype '" + d + "'");
  return size_t(n);
}

float HalfToFloat(uint16_t h) {
  uint32_t sign = (h >> 15) & 1, exp = (h >> 10) & 0x1f, mant = h & 0x3ff;
  float v;
  if (exp == 0)
    v = std::ldexp(float(mant), -24);
  else if (exp == 31)
    v = mant ? NAN : INFINITY;
  else
    v = std::ldexp(float(mant | 0x400), int(exp) - 25);
  return sign ? -v : v;
}

// Extracts the value text of 'key' from the header dict.
std::string HeaderField(const std::string& h, const std::string& key, const std::string& origin) {
  size_t k = h.find("'" + key + "'");
  if (k == std::string::npos) throw IoError(origin, "npy header lacks '" + key + "'");
  size_t c = h.find(':', k);
  if (c == std::string::npos) throw IoError(origin, "malformed npy header");
  size_t s = c + 1;
  while (s < h.size() && h[s] == ' ') ++s;
  size_t e;
  if (h[s] == '(') {
    e = h.find(')', s);
    if (e == std::string::npos) throw IoError(origin, "malformed npy shape");
    return h.substr(s, e - s + 1);
  }
  if (h[s] == '\'') {
    e = h.find('\'', s + 1);
    if (e == std::string::npos) throw IoError(origin, "malformed npy header");
    return h.substr(s + 1, e - s - 1);
  }
  e = h.find_first_of(",}", s);
  return h.substr(s, e - s);
}

uint16_t Rd16(const uint8_t* p) { return uint16_t(p[0] | (p[1] << 8)); }
uint32_t Rd32(const uint8_t* p) { return uint32_t(p[0]) | (uint32_t(p[1]) << 8) | (uint32_t(p[2]) << 16) | (uint32_t(p[3]) << 24); }
uint64_t Rd64(const uint8_t* p) { return uint64_t(Rd32(p)) | (uint64_t(Rd32(p + 4)) << 32); }
void Wr16(std::vector<uint8_t>& o, uint32_t v) {
  o.push_back(uint8_t(v));
  o.push_back(uint8_t(v >> 8));
}
void Wr32(std::vector<uint8_t>& o, uint32_t v) {
  Wr16(o, v & 0xffff);
  Wr16(o, v >> 16);
}

}  // namespace

int64_t NpyArray::numel() const {
  int64_t n = 1;
  for (auto s : shape) n *= s;
  return n;
}
size_t NpyArray::itemsize() const { return ItemSize(dtype, "npy"); }

std::string NpyArray::ShapeString() const {
  std::ostringstream s;
  s << "(";
  for (size_t i = 0; i < shape.size(); ++i) s << (i ? ", " : "") << shape[i];
  s << ")";
  return s.str();
}

template <typename T>
std::string NpyDtypeOf() {
  if (std::is_same<T, float>::value) return "<f4";
  if (std::is_same<T, double>::value) return "<f8";
  if (std::is_same<T, uint8_t>::value) return "|u1";
  if (std::is_same<T, uint16_t>::value) return "<u2";
  if (std::is_same<T, int32_t>::value) return "<i4";
  if (std::is_same<T, int64_t>::value) return "<i8";
  if (std::is_same<T, uint32_t>::value) return "<u4";
  return "?";
}

template <typename T>
const T* NpyArray::as(const std::string& what) const {
  const std::string want = NpyDtypeOf<T>();
  auto norm = [](std::string d) {
    if (!d.empty() && (d[0] == '=' || d[0] == '|')) d[0] = '<';
    return d;
  };
  if (norm(dtype) != norm(want))
    throw InvalidArgument(what + ": dtype " + dtype + ", expected " + want);
  return reinterpret_cast<const T*>(bytes.data());
}

template <typename T>
NpyArray MakeNpy(const std::vector<int64_t>& shape, const T* data) {
  NpyArray a;
  a.dtype = NpyDtypeOf<T>();
  a.shape = shape;
  a.bytes.resize(size_t(a.numel()) * sizeof(T));
  if (!a.bytes.empty()) std::memcpy(a.bytes.data(), data, a.bytes.size());
  return a;
}

#define D3FLOW_NPY_INSTANTIATE(T)                                   \
  template std::string NpyDtypeOf<T>();                             \
  template const T* NpyArray::as<T>(const std::string&) const;      \
  template NpyArray MakeNpy<T>(const std::vector<int64_t>&, const T*);
D3FLOW_NPY_INSTANTIATE(float)
D3FLOW_NPY_INSTANTIATE(double)
D3FLOW_NPY_INSTANTIATE(uint8_t)
D3FLOW_NPY_INSTANTIATE(uint16_t)
D3FLOW_NPY_INSTANTIATE(int32_t)
D3FLOW_NPY_INSTANTIATE(int64_t)
D3FLOW_NPY_INSTANTIATE(uint32_t)
#undef D3FLOW_NPY_INSTANTIATE

std::vector<double> NpyArray::ToDouble(const std::string& what) const {
  const size_t n = size_t(numel()), is = ItemSize(dtype, what);
  if (bytes.size() < n * is) throw IoError(what, "npy data shorter than its shape");
  std::vector<double> out(n);
  const uint8_t* p = bytes.data();
  const char k = dtype[1];
  for (size_t i = 0; i < n; ++i, p += is) {
    double v = 0;
    if (k == 'f') {
      if (is == 2) v = HalfToFloat(Rd16(p));
      else if (is == 4) { float f; std::memcpy(&f, p, 4); v = f; }
      else { std::memcpy(&v, p, 8); }
    } else if (k == 'u' || k == 'b') {
      v = is == 1 ? p[0] : is == 2 ? Rd16(p) : is == 4 ? Rd32(p) : double(Rd64(p));
    } else {
      v = is == 1 ? double(int8_t(p[0])) : is == 2 ? double(int16_t(Rd16(p))) : is == 4 ? double(int32_t(Rd32(p))) : double(int64_t(Rd64(p)));
    }
    out[i] = v;
  }
  return out;
}

std::vector<float> NpyArray::ToFloat(const std::string& what) const {
  if (dtype == "<f4") {
    std::vector<float> out(static_cast<size_t>(numel()));
    if (bytes.size() < out.size() * 4) throw IoError(what, "npy data shorter than its shape");
    std::memcpy(out.data(), bytes.data(), out.size() * 4);
    return out;
  }
  auto d = ToDouble(what);
  return std::vector<float>(d.begin(), d.end());
}

std::vector<uint8_t> EncodeNpy(const NpyArray& a) {
  std::ostringstream h;
  h << "{'descr': '" << a.dtype << "', 'fortran_order': False, 'shape': (";
  for (size_t i = 0; i < a.shape.size(); ++i) h << a.shape[i] << (a.shape.size() == 1 || i + 1 < a.shape.size() ? "," : "") << (i + 1 < a.shape.size() ? " " : "");
  h << "), }";
  std::string hs = h.str();
  // Total header (magic 6 + version 2 + len 2 + dict + '\n') padded to a multiple of 64, as NumPy does.
  size_t total = 10 + hs.size() + 1;
  size_t pad = (64 - total % 64) % 64;
  hs.append(pad, ' ');
  hs.push_back('\n');
  std::vector<uint8_t> out = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0};
  Wr16(out, uint32_t(hs.size()));
  out.insert(out.end(), hs.begin(), hs.end());
  out.insert(out.end(), a.bytes.begin(), a.bytes.end());
  return out;
}

NpyArray DecodeNpy(const uint8_t* data, size_t size, const std::string& origin) {
  if (size < 10 || std::memcmp(data, "\x93NUMPY", 6) != 0) throw IoError(origin, "not a .npy file (bad magic)");
  const int major = data[6];
  size_t hlen, hoff;
  if (major == 1) {
    hlen = Rd16(data + 8);
    hoff = 10;
  } else if (major == 2 || major == 3) {
    if (size < 12) throw IoError(origin, "truncated .npy header");
    hlen = Rd32(data + 8);
    hoff = 12;
  } else {
    throw IoError(origin, "unsupported .npy version " + std::to_string(major));
  }
  if (hoff + hlen > size) throw IoError(origin, "truncated .npy header");
  const std::string h(reinterpret_cast<const char*>(data + hoff), hlen);
  NpyArray a;
  a.dtype = HeaderField(h, "descr", origin);
  const size_t is = ItemSize(a.dtype, origin);
  if (HeaderField(h, "fortran_order", origin).find("True") != std::string::npos)
    throw IoError(origin, "fortran_order=True arrays are not supported");
  std::string shp = HeaderField(h, "shape", origin);
  std::string num;
  for (char c : shp) {
    if (c >= '0' && c <= '9') {
      num.push_back(c);
    } else if (!num.empty()) {
      a.shape.push_back(std::stoll(num));
      num.clear();
    }
  }
  const size_t nbytes = size_t(a.numel()) * is;
  const size_t off = hoff + hlen;
  if (size - off < nbytes)
    throw IoError(origin, "truncated .npy data: " + std::to_string(size - off) + " bytes, shape " + a.ShapeString() +
                              " needs " + std::to_string(nbytes));
  a.bytes.assign(data + off, data + off + nbytes);
  return a;
}

NpyArray ReadNpy(const std::string& path) {
  auto b = ReadFileBytes(path);
  return DecodeNpy(b.data(), b.size(), path);
}

void WriteNpy(const std::string& path, const NpyArray& a) { WriteFileBytes(path, EncodeNpy(a)); }

std::map<std::string, NpyArray> ReadNpz(const std::string& path) {
  const auto z = ReadFileBytes(path);
  const size_t n = z.size();
  if (n < 22) throw IoError(path, "not a zip/npz file (too short)");
  // End of central directory: last occurrence of PK\5\6 within the final 64 KiB + 22 bytes.
  size_t eocd = std::string::npos;
  for (size_t i = n - 22 + 1; i-- > 0 && n - i <= 65535 + 22;) {
    if (Rd32(&z[i]) == 0x06054b50) {
      eocd = i;
      break;
    }
  }
  if (eocd == std::string::npos) throw IoError(path, "not a zip/npz file (no end-of-central-directory record)");
  uint64_t count = Rd16(&z[eocd + 10]);
  uint64_t cd_off = Rd32(&z[eocd + 16]);
  if (cd_off == 0xffffffffu || count == 0xffff) {
    // zip64 locator just before the EOCD.
    if (eocd < 20 || Rd32(&z[eocd - 20]) != 0x07064b50) throw IoError(path, "corrupt zip64 locator");
    uint64_t z64 = Rd64(&z[eocd - 20 + 8]);
    if (z64 + 56 > n || Rd32(&z[z64]) != 0x06064b50) throw IoError(path, "corrupt zip64 end record");
    count = Rd64(&z[z64 + 32]);
    cd_off = Rd64(&z[z64 + 48]);
  }
  std::map<std::string, NpyArray> out;
  size_t p = cd_off;
  for (uint64_t e = 0; e < count; ++e) {
    if (p + 46 > n || Rd32(&z[p]) != 0x02014b50) throw IoError(path, "corrupt zip central directory");
    const int method = Rd16(&z[p + 10]);
    const uint32_t crc = Rd32(&z[p + 16]);
    uint64_t csize = Rd32(&z[p + 20]), usize = Rd32(&z[p + 24]);
    const size_t name_len = Rd16(&z[p + 28]), extra_len = Rd16(&z[p + 30]), comment_len = Rd16(&z[p + 32]);
    uint64_t local = Rd32(&z[p + 42]);
    if (p + 46 + name_len + extra_len > n) throw IoError(path, "corrupt zip central directory");
    std::string name(reinterpret_cast<const char*>(&z[p + 46]), name_len);
    // zip64 extended information: present fields follow in the order usize, csize, local offset.
    for (size_t x = p + 46 + name_len; x + 4 <= p + 46 + name_len + extra_len;) {
      const int id = Rd16(&z[x]), len = Rd16(&z[x + 2]);
      if (id == 0x0001) {
        size_t q = x + 4;
        if (usize == 0xffffffffu) { usize = Rd64(&z[q]); q += 8; }
        if (csize == 0xffffffffu) { csize = Rd64(&z[q]); q += 8; }
        if (local == 0xffffffffu) { local = Rd64(&z[q]); q += 8; }
      }
      x += 4 + len;
    }
    p += 46 + name_len + extra_len + comment_len;
    const std::string origin = path + ":" + name;
    if (local + 30 > n || Rd32(&z[local]) != 0x04034b50) throw IoError(origin, "corrupt zip local header");
    const size_t data_off = local + 30 + Rd16(&z[local + 26]) + Rd16(&z[local + 28]);
    if (data_off + csize > n) throw IoError(origin, "truncated zip member");
    std::vector<uint8_t> raw;
    if (method == 0) {
      raw.assign(z.begin() + data_off, z.begin() + data_off + csize);
    } else if (method == 8) {
      raw.resize(usize);
      z_stream s{};
      if (inflateInit2(&s, -MAX_WBITS) != Z_OK) throw IoError(origin, "zlib init failed");
      s.next_in = const_cast<Bytef*>(&z[data_off]);
      s.avail_in = uInt(csize);
      s.next_out = raw.data();
      s.avail_out = uInt(usize);
      int rc = inflate(&s, Z_FINISH);
      inflateEnd(&s);
      if (rc != Z_STREAM_END || s.total_out != usize) throw IoError(origin, "corrupt deflate data");
    } else {
      throw IoError(origin, "unsupported zip compression method " + std::to_string(method) + " (stored and deflate only)");
    }
    if (crc32(0L, raw.data(), uInt(raw.size())) != crc) throw IoError(origin, "CRC mismatch (corrupt member)");
    if (name.size() > 4 && name.compare(name.size() - 4, 4, ".npy") == 0) name.resize(name.size() - 4);
    out[name] = DecodeNpy(raw.data(), raw.size(), origin);
  }
  return out;
}

void WriteNpz(const std::string& path, const std::map<std::string, NpyArray>& arrays, bool deflate) {
  std::vector<uint8_t> z, cd;
  const uint32_t kDosTime = 0, kDosDate = (0 << 9) | (1 << 5) | 1;  // 1980-01-01 00:00: reproducible bytes
  for (const auto& [key, arr] : arrays) {
    const std::string name = key + ".npy";
    const auto raw = EncodeNpy(arr);
    const uint32_t crc = uint32_t(crc32(0L, raw.data(), uInt(raw.size())));
    std::vector<uint8_t> payload;
    if (deflate) {
      z_stream s{};
      if (deflateInit2(&s, 6, Z_DEFLATED, -MAX_WBITS, 8, Z_DEFAULT_STRATEGY) != Z_OK) throw IoError(path, "zlib init failed");
      payload.resize(deflateBound(&s, uLong(raw.size())));
      s.next_in = const_cast<Bytef*>(raw.data());
      s.avail_in = uInt(raw.size());
      s.next_out = payload.data();
      s.avail_out = uInt(payload.size());
      int rc = ::deflate(&s, Z_FINISH);
      payload.resize(s.total_out);
      deflateEnd(&s);
      if (rc != Z_STREAM_END) throw IoError(path, "zlib deflate failed");
    } else {
      payload = raw;
    }
    if (payload.size() >= 0xffffffffu || z.size() >= 0xffffffffu) throw IoError(path, "npz member too large (zip64 writing not supported)");
    const uint32_t offset = uint32_t(z.size());
    const uint32_t method = deflate ? 8 : 0;
    Wr32(z, 0x04034b50); Wr16(z, 20); Wr16(z, 0); Wr16(z, method); Wr16(z, kDosTime); Wr16(z, kDosDate);
    Wr32(z, crc); Wr32(z, uint32_t(payload.size())); Wr32(z, uint32_t(raw.size()));
    Wr16(z, uint32_t(name.size())); Wr16(z, 0);
    z.insert(z.end(), name.begin(), name.end());
    z.insert(z.end(), payload.begin(), payload.end());
    Wr32(cd, 0x02014b50); Wr16(cd, 20); Wr16(cd, 20); Wr16(cd, 0); Wr16(cd, method); Wr16(cd, kDosTime); Wr16(cd, kDosDate);
    Wr32(cd, crc); Wr32(cd, uint32_t(payload.size())); Wr32(cd, uint32_t(raw.size()));
    Wr16(cd, uint32_t(name.size())); Wr16(cd, 0); Wr16(cd, 0); Wr16(cd, 0); Wr16(cd, 0); Wr32(cd, 0); Wr32(cd, offset);
    cd.insert(cd.end(), name.begin(), name.end());
  }
  const uint32_t cd_off = uint32_t(z.size());
  z.insert(z.end(), cd.begin(), cd.end());
  Wr32(z, 0x06054b50); Wr16(z, 0); Wr16(z, 0); Wr16(z, uint32_t(arrays.size())); Wr16(z, uint32_t(arrays.size()));
  Wr32(z, uint32_t(cd.size())); Wr32(z, cd_off); Wr16(z, 0);
  WriteFileBytes(path, z);
}

}  // namespace data
}  // namespace d3flow
