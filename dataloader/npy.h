// Minimal NumPy .npy / .npz reader and writer (no Python needed): little-endian dtypes, C order.
// .npz = zip of .npy members; reading supports stored and deflate (zlib) members, zip64 size fields;
// writing emits stored or deflate members with a fixed timestamp so equal arrays give equal bytes.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace d3flow {
namespace data {

// A decoded array. dtype is NumPy's descr string ("<f4", "<f8", "|u1", "<u2", "<i4", "<i8", "<f2", "|b1").
struct NpyArray {
  std::string dtype;
  std::vector<int64_t> shape;
  std::vector<uint8_t> bytes;  // C-order element data, little-endian

  int64_t numel() const;
  size_t itemsize() const;
  // Typed view; throws InvalidArgument naming `what` when the dtype is not the one of T.
  template <typename T>
  const T* as(const std::string& what) const;
  // Converts any numeric dtype (ints, f2, f4, f8, bool) to double / float.
  std::vector<double> ToDouble(const std::string& what) const;
  std::vector<float> ToFloat(const std::string& what) const;
  std::string ShapeString() const;
};

// The NumPy descr of T: "<f4" for float, etc.
template <typename T>
std::string NpyDtypeOf();

// Build an array from typed data (copies).
template <typename T>
NpyArray MakeNpy(const std::vector<int64_t>& shape, const T* data);

// Serialise to / parse from .npy bytes. Parse errors throw IoError naming `origin` and the reason.
std::vector<uint8_t> EncodeNpy(const NpyArray& a);
NpyArray DecodeNpy(const uint8_t* data, size_t size, const std::string& origin);

// Files. Throw IoError(path, reason) on missing/corrupt/unwritable files.
NpyArray ReadNpy(const std::string& path);
void WriteNpy(const std::string& path, const NpyArray& a);

// .npz: member names without the ".npy" suffix. deflate=true compresses members (raw deflate, method 8).
std::map<std::string, NpyArray> ReadNpz(const std::string& path);
void WriteNpz(const std::string& path, const std::map<std::string, NpyArray>& arrays, bool deflate = false);

}  // namespace data
}  // namespace d3flow
