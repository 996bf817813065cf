// Internal HDF5 helpers for the shard writer/reader: the process-wide HDF5 mutex, RAII ids, attributes and
// whole-dataset I/O. Every H5* call in d3flow must hold H5Mutex() (the Debian build is thread-safe, others
// may not be, and HDF5 serialises internally anyway).
#pragma once

#include <hdf5.h>

#include <cstdint>
#include <mutex>
#include <string>
#include <vector>

namespace d3flow {
namespace data {
namespace h5 {

std::mutex& Mutex();
// Turns off HDF5's automatic error printing (we raise IoError with our own message). Caller holds Mutex().
void Init();
// The innermost HDF5 error description of the current stack ("" if none). Caller holds Mutex().
std::string LastError();

// Owns an HDF5 id (any type); closes it with H5Idec_ref. Caller holds Mutex() while it is destroyed.
class Id {
 public:
  Id() = default;
  explicit Id(hid_t id) : id_(id) {}
  Id(const Id&) = delete;
  Id& operator=(const Id&) = delete;
  Id(Id&& o) noexcept : id_(o.id_) { o.id_ = -1; }
  Id& operator=(Id&& o) noexcept {
    if (this != &o) {
      Reset();
      id_ = o.id_;
      o.id_ = -1;
    }
    return *this;
  }
  ~Id() { Reset(); }
  void Reset();
  hid_t release() {
    hid_t i = id_;
    id_ = -1;
    return i;
  }
  hid_t get() const { return id_; }
  bool valid() const { return id_ >= 0; }
  operator hid_t() const { return id_; }

 private:
  hid_t id_ = -1;
};

// Attribute helpers; `where` names the object in error messages (IoError(file, where + reason)).
// IEEE binary16, little endian, as an HDF5 float type (HDF5 1.10 has no predefined one): sign bit 15, exponent
// bits 10-14 (bias 15), mantissa bits 0-9. H5Dread into H5T_NATIVE_FLOAT converts it.
Id Float16Type();
void WriteAttr(hid_t obj, const std::string& name, const std::string& value);
void WriteAttr(hid_t obj, const std::string& name, int64_t value);
void WriteAttr(hid_t obj, const std::string& name, double value);
bool HasAttr(hid_t obj, const std::string& name);
std::string ReadAttrString(hid_t obj, const std::string& name, const std::string& file, const std::string& where);
int64_t ReadAttrInt(hid_t obj, const std::string& name, const std::string& file, const std::string& where);
double ReadAttrDouble(hid_t obj, const std::string& name, const std::string& file, const std::string& where);

// Creates a dataset; chunk empty = contiguous. deflate_level < 0 = no compression.
Id CreateDataset(hid_t loc, const std::string& name, hid_t type, const std::vector<hsize_t>& dims,
                 const std::vector<hsize_t>& chunk, int deflate_level, const std::string& file);
void WriteAll(hid_t dset, hid_t mem_type, const void* data, const std::string& file, const std::string& where);
bool Exists(hid_t loc, const std::string& name);
Id OpenDataset(hid_t loc, const std::string& name, const std::string& file, const std::string& where);
std::vector<hsize_t> Dims(hid_t dset);
// Reads the whole dataset converting to mem_type; `elem_count` checked against expected (if >= 0).
void ReadAll(hid_t dset, hid_t mem_type, void* out, size_t out_elems, const std::string& file,
             const std::string& where);

}  // namespace h5
}  // namespace data
}  // namespace d3flow
