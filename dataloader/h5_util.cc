// HDF5 helper implementations (callers hold h5::Mutex()).
#include "dataloader/h5_util.h"

#include <algorithm>
#include <cstring>

#include "common/error.h"

namespace d3flow {
namespace data {
namespace h5 {

std::mutex& Mutex() {
  static std::mutex m;
  return m;
}

void Init() {
  static bool done = false;
  if (!done) {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    done = true;
  }
}

namespace {
herr_t WalkCb(unsigned n, const H5E_error2_t* err, void* data) {
  auto* s = static_cast<std::string*>(data);
  if (n == 0 && err && err->desc) *s = err->desc;
  return 0;
}
}  // namespace

std::string LastError() {
  std::string s;
  H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, WalkCb, &s);
  H5Eclear2(H5E_DEFAULT);
  return s;
}

void Id::Reset() {
  if (id_ >= 0) {
    H5Idec_ref(id_);
    id_ = -1;
  }
}

void WriteAttr(hid_t obj, const std::string& name, const std::string& value) {
  Id type(H5Tcopy(H5T_C_S1));
  H5Tset_size(type, H5T_VARIABLE);
  H5Tset_cset(type, H5T_CSET_UTF8);
  Id space(H5Screate(H5S_SCALAR));
  Id attr(H5Acreate2(obj, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT));
  const char* p = value.c_str();
  if (!attr.valid() || H5Awrite(attr, type, &p) < 0) throw IoError(name, "cannot write HDF5 attribute: " + LastError());
}

void WriteAttr(hid_t obj, const std::string& name, int64_t value) {
  Id space(H5Screate(H5S_SCALAR));
  Id attr(H5Acreate2(obj, name.c_str(), H5T_STD_I64LE, space, H5P_DEFAULT, H5P_DEFAULT));
  if (!attr.valid() || H5Awrite(attr, H5T_NATIVE_INT64, &value) < 0)
    throw IoError(name, "cannot write HDF5 attribute: " + LastError());
}

void WriteAttr(hid_t obj, const std::string& name, double value) {
  Id space(H5Screate(H5S_SCALAR));
  Id attr(H5Acreate2(obj, name.c_str(), H5T_IEEE_F64LE, space, H5P_DEFAULT, H5P_DEFAULT));
  if (!attr.valid() || H5Awrite(attr, H5T_NATIVE_DOUBLE, &value) < 0)
    throw IoError(name, "cannot write HDF5 attribute: " + LastError());
}

bool HasAttr(hid_t obj, const std::string& name) { return H5Aexists(obj, name.c_str()) > 0; }

std::string ReadAttrString(hid_t obj, const std::string& name, const std::string& file, const std::string& where) {
  if (!HasAttr(obj, name)) throw IoError(file, where + ": missing attribute '" + name + "'");
  Id attr(H5Aopen(obj, name.c_str(), H5P_DEFAULT));
  Id ftype(H5Aget_type(attr));
  if (H5Tget_class(ftype) != H5T_STRING) throw IoError(file, where + ": attribute '" + name + "' is not a string");
  if (H5Tis_variable_str(ftype) > 0) {
    Id mtype(H5Tcopy(H5T_C_S1));
    H5Tset_size(mtype, H5T_VARIABLE);
    H5Tset_cset(mtype, H5Tget_cset(ftype));
    char* p = nullptr;
    if (H5Aread(attr, mtype, &p) < 0) throw IoError(file, where + ": cannot read attribute '" + name + "'");
    std::string s = p ? p : "";
    if (p) H5free_memory(p);
    return s;
  }
  const size_t n = H5Tget_size(ftype);
  std::string s(n, '\0');
  Id mtype(H5Tcopy(ftype));
  if (H5Aread(attr, mtype, s.data()) < 0) throw IoError(file, where + ": cannot read attribute '" + name + "'");
  s.resize(std::strlen(s.c_str()));
  return s;
}

int64_t ReadAttrInt(hid_t obj, const std::string& name, const std::string& file, const std::string& where) {
  if (!HasAttr(obj, name)) throw IoError(file, where + ": missing attribute '" + name + "'");
  Id attr(H5Aopen(obj, name.c_str(), H5P_DEFAULT));
  int64_t v = 0;
  if (H5Aread(attr, H5T_NATIVE_INT64, &v) < 0) throw IoError(file, where + ": cannot read attribute '" + name + "'");
  return v;
}

double ReadAttrDouble(hid_t obj, const std::string& name, const std::string& file, const std::string& where) {
  if (!HasAttr(obj, name)) throw IoError(file, where + ": missing attribute '" + name + "'");
  Id attr(H5Aopen(obj, name.c_str(), H5P_DEFAULT));
  double v = 0;
  if (H5Aread(attr, H5T_NATIVE_DOUBLE, &v) < 0) throw IoError(file, where + ": cannot read attribute '" + name + "'");
  return v;
}

Id Float16Type() {
  Id t(H5Tcopy(H5T_IEEE_F32LE));
  if (!t.valid() || H5Tset_fields(t, 15, 10, 5, 0, 10) < 0 || H5Tset_size(t, 2) < 0 || H5Tset_ebias(t, 15) < 0)
    throw IoError("(hdf5)", "cannot make the float16 type: " + LastError());
  return t;
}

Id CreateDataset(hid_t loc, const std::string& name, hid_t type, const std::vector<hsize_t>& dims,
                 const std::vector<hsize_t>& chunk, int deflate_level, const std::string& file) {
  Id space(H5Screate_simple(int(dims.size()), dims.data(), nullptr));
  Id dcpl(H5Pcreate(H5P_DATASET_CREATE));
  if (!chunk.empty()) {
    H5Pset_chunk(dcpl, int(chunk.size()), chunk.data());
    if (deflate_level >= 0) H5Pset_deflate(dcpl, unsigned(deflate_level));
  }
  Id d(H5Dcreate2(loc, name.c_str(), type, space, H5P_DEFAULT, dcpl, H5P_DEFAULT));
  if (!d.valid()) throw IoError(file, "cannot create dataset '" + name + "': " + LastError());
  return d;
}

void WriteAll(hid_t dset, hid_t mem_type, const void* data, const std::string& file, const std::string& where) {
  if (H5Dwrite(dset, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0)
    throw IoError(file, "cannot write " + where + ": " + LastError());
}

bool Exists(hid_t loc, const std::string& name) { return H5Lexists(loc, name.c_str(), H5P_DEFAULT) > 0; }

Id OpenDataset(hid_t loc, const std::string& name, const std::string& file, const std::string& where) {
  if (!Exists(loc, name)) throw IoError(file, where + ": missing dataset '" + name + "'");
  Id d(H5Dopen2(loc, name.c_str(), H5P_DEFAULT));
  if (!d.valid()) throw IoError(file, where + ": cannot open dataset '" + name + "': " + LastError());
  return d;
}

std::vector<hsize_t> Dims(hid_t dset) {
  Id space(H5Dget_space(dset));
  const int nd = H5Sget_simple_extent_ndims(space);
  std::vector<hsize_t> d(size_t(std::max(nd, 0)));
  if (nd > 0) H5Sget_simple_extent_dims(space, d.data(), nullptr);
  return d;
}

void ReadAll(hid_t dset, hid_t mem_type, void* out, size_t out_elems, const std::string& file,
             const std::string& where) {
  size_t n = 1;
  for (auto d : Dims(dset)) n *= size_t(d);
  if (n != out_elems)
    throw IoError(file, where + ": has " + std::to_string(n) + " elements, expected " + std::to_string(out_elems));
  if (n == 0) return;
  if (H5Dread(dset, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, out) < 0)
    throw IoError(file, where + ": read failed (truncated or corrupt file?): " + LastError());
}

}  // namespace h5
}  // namespace data
}  // namespace d3flow
