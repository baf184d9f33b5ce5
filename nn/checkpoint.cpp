#include "nn/checkpoint.h"

#include <map>

#include "nn/safetensors.h"

namespace strehl::nn {
namespace {

Shape shape_of(const std::vector<int64_t>& dims) { return Shape(dims); }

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
  std::map<std::string, NamedArray> found;
  for (NamedArray& a : read_safetensors(path))
    if (!is_bookkeeping(a.name)) found[a.name] = std::move(a);
  // Check everything before writing anything, so a refused checkpoint leaves the model as it was.
  for (const SlabTensor& t : slab.tensors()) {
    auto it = found.find(t.name);
    STREHL_REQUIRE(it != found.end(), "checkpoint ", path, " has no tensor '", t.name, "' (shape ", t.shape.str(),
                   ")");
    STREHL_REQUIRE(shape_of(it->second.shape) == t.shape, "checkpoint ", path, ": tensor '", t.name, "' has shape ",
                   shape_of(it->second.shape).str(), " but the model expects ", t.shape.str());
  }
  for (const auto& [name, a] : found)
    STREHL_REQUIRE(slab.find(name) >= 0, "checkpoint ", path, " has tensor '", name, "' that the model does not have");
  for (int id = 0; id < int(slab.tensors().size()); ++id) {
    const NamedArray& a = found.at(slab.tensor(id).name);
    slab.context().copy_to_device(slab.value(id), a.data.data(), a.data.size() * sizeof(float));
  }
}

}  // namespace strehl::nn
