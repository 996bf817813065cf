// Reads (and, for tests, writes) PyTorch state dicts in torch.save's zip format without Python.
//
// Why our own reader: torch.save(model.state_dict()) pickles a collections.OrderedDict, which LibTorch's
// torch::pickle_load turns into None before PyTorch 2.6 ("Expected GenericDict but got None",
// pytorch/pytorch#100741), so the official DINO checkpoints cannot be read with LibTorch 1.13 that way.
//
// Format (torch >= 1.6, _use_new_zipfile_serialization=True): a zip with stored (uncompressed) members
// `<prefix>/data.pkl` (pickle protocol 2), `<prefix>/data/<key>` (raw little-endian storage bytes),
// `<prefix>/version`, and in newer releases `<prefix>/byteorder`, `.data/serialization_id`. The prefix is
// "archive" (or the file's stem in early releases). Tensors are pickled as
// torch._utils._rebuild_tensor_v2(persistent_id(('storage', torch.FloatStorage, key, location, numel)),
// storage_offset, size, stride, requires_grad, OrderedDict()). The legacy (pre-1.6, non-zip) format is rejected
// with a message saying how to re-save the file.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <ATen/core/Tensor.h>

namespace d3flow {
namespace dino {

// An ordered list of (name, tensor): file order is kept (OrderedDict semantics).
using StateDict = std::vector<std::pair<std::string, at::Tensor>>;

// Reads a torch.save'd dict of tensors (plain dict or OrderedDict). When the top-level dict holds dicts instead
// of tensors (a training checkpoint), the entry `checkpoint_key` is used; "" tries "teacher", "student",
// "model", "state_dict" in this order (DINO's checkpoint.pth keeps the teacher under "teacher"). Non-tensor
// values are skipped. Tensors come back on the CPU, contiguous, in the dtype of their storage.
// Throws d3flow::IoError(path, reason) for a missing, truncated, compressed-member or legacy-format file, and
// for unsupported pickle content (the opcode or global is named).
StateDict ReadTorchStateDict(const std::string& path, const std::string& checkpoint_key = "");

// Writes `entries` the way torch.save(sd, path) does (zip, stored members, prefix "archive", pickle protocol 2,
// _rebuild_tensor_v2, one storage per tensor). ordered_dict=true pickles a collections.OrderedDict (what
// model.state_dict() is), false a plain dict. Float, double, half, bfloat16, int64, int32, uint8 and bool
// tensors. Throws d3flow::IoError when the file cannot be written.
void WriteTorchStateDict(const std::string& path, const StateDict& entries, bool ordered_dict = true);

// Removes the first matching prefix of `prefixes` from every name ("module.", "backbone." as DINO's
// utils.load_pretrained_weights does).
StateDict StripPrefixes(StateDict sd, const std::vector<std::string>& prefixes);

}  // namespace dino
}  // namespace d3flow
