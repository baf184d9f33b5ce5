// The safetensors file format (Hugging Face): an 8-byte little-endian header length, a JSON header
// {name: {"dtype": "F32", "shape": [...], "data_offsets": [begin, end]}} and the raw little-endian
// data, so that `safetensors.torch.load_file` reads our checkpoints. Float32 only, host side.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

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

}  // namespace strehl::nn
