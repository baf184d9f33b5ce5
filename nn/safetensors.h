// The safetensors file format (Hugging Face): an 8-byte little-endian header length, a JSON header
// {name: {"dtype": "F32", "shape": [...], "data_offsets": [begin, end]}} and the raw little-endian
// data, so that `safetensors.torch.load_file` reads our checkpoints. Float32 only, host side.
#pragma once
#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "engine/core/buffer.h"

namespace strehl::nn {

struct NamedArray {
  std::string name;
  std::vector<int64_t> shape;
  std::vector<float> data;  // C order, shape.product() values
};

// Tensors are written in the given order, back to back; the header is space-padded to 8 bytes.
void write_safetensors(const std::string& path, const std::vector<NamedArray>& arrays);
// Throws strehl::Error naming the file and the problem (not safetensors, truncated, a dtype other than F32).
std::vector<NamedArray> read_safetensors(const std::string& path);

// A file's tensors by name, for loaders that check every tensor before they write any (a refused
// file leaves the model as it was). `what` opens every message ("checkpoint PATH").
class TensorsByName {
 public:
  TensorsByName(std::vector<NamedArray> arrays, std::string what);
  // The tensor `name`, of `shape` (as `whose` expects it: "the model"), else an error naming the
  // tensor and both shapes, and `hint` (why they may differ) after a shape mismatch.
  const NamedArray& require(const std::string& name, const Shape& shape, const std::string& whose,
                            const std::string& hint = "") const;
  // An error for the first tensor that `known` does not take ("... that `whose` does not have").
  void refuse_unknown(const std::function<bool(const std::string&)>& known, const std::string& whose) const;
  const NamedArray& at(const std::string& name) const { return by_name_.at(name); }

 private:
  std::map<std::string, NamedArray> by_name_;
  std::string what_;
};

}  // namespace strehl::nn
