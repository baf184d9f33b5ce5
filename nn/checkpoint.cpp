#include "nn/checkpoint.h"

#include "nn/safetensors.h"

namespace strehl::nn {
namespace {

bool is_bookkeeping(const std::string& name) {
  const std::string suffix = ".num_batches_tracked";
  return name.size() >= suffix.size() && name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0;
}

}  // namespace

void save_checkpoint(ParameterSlab& slab, const std::string& path) {
  std::vector<NamedArray> arrays;
  for (int id = 0; id < int(slab.tensors().size()); ++id) {
    const SlabTensor& t = slab.tensor(id);
    NamedArray a{t.name, t.shape.dims, std::vector<float>(size_t(t.shape.count()))};
    slab.context().copy_to_host(a.data.data(), slab.value(id), a.data.size() * sizeof(float));
    arrays.push_back(std::move(a));
  }
  write_safetensors(path, arrays);
}

void load_checkpoint(ParameterSlab& slab, const std::string& path) {
  std::vector<NamedArray> arrays;
  for (NamedArray& a : read_safetensors(path))
    if (!is_bookkeeping(a.name)) arrays.push_back(std::move(a));
  const TensorsByName found(std::move(arrays), "checkpoint " + path);
  // Check everything before writing anything, so a refused checkpoint leaves the model as it was.
  for (const SlabTensor& t : slab.tensors()) found.require(t.name, t.shape, "the model");
  found.refuse_unknown([&](const std::string& name) { return slab.find(name) >= 0; }, "the model");
  for (int id = 0; id < int(slab.tensors().size()); ++id) {
    const NamedArray& a = found.at(slab.tensor(id).name);
    slab.context().copy_to_device(slab.value(id), a.data.data(), a.data.size() * sizeof(float));
  }
}

}  // namespace strehl::nn
