#include "nn/unet_dataset.h"

#include <yaml-cpp/yaml.h>

#include <cstdio>
#include <filesystem>

#include "engine/core/error.h"
#include "engine/core/npy.h"
#include "kernels/launch.h"

namespace strehl::nn {

void gather_rows(const Context& ctx, const float* src, int64_t row_size, const int* indices, int64_t first, int count,
                 float* dst) {
  for_each(ctx, int64_t(count) * row_size, [=] STREHL_HD(int64_t i) {
    const int64_t k = i / row_size, j = i - k * row_size;
    dst[i] = src[int64_t(indices[first + k]) * row_size + j];
  });
}

namespace {

template <class T>
T info_value(const YAML::Node& info, const std::string& path, const char* key) {
  if (!info[key]) fail(path, ": key '", key, "' is missing");
  try {
    return info[key].as<T>();
  } catch (const YAML::Exception&) {
    fail(path, ": key '", key, "' has the wrong type");
  }
}

}  // namespace

UNetDataset load_unet_dataset(const Context& ctx, const std::string& dir) {
  const std::string info_path = dir + "/info.json";
  if (!std::filesystem::exists(info_path))
    fail("dataset ", dir, ": no info.json (make one with `strehl dataset CONFIG --out ", dir, "`)");
  YAML::Node info;
  try {
    info = YAML::LoadFile(info_path);  // JSON is YAML
  } catch (const YAML::Exception& e) {
    fail(info_path, ": not readable JSON (", e.what(), ")");
  }
  UNetDataset d;
  d.train = info_value<int64_t>(info, info_path, "train");
  d.eval = info_value<int64_t>(info, info_path, "eval");
  const int shards = info_value<int>(info, info_path, "shards");
  d.input_max = info_value<double>(info, info_path, "input_max");
  d.input_scale = info_value<double>(info, info_path, "input_scale");
  const double label_min = info_value<double>(info, info_path, "label_min");
  const double label_max = info_value<double>(info, info_path, "label_max");
  d.label_scale = (label_max - label_min) / 0.9;
  STREHL_REQUIRE(d.train >= 1 && d.eval >= 1, info_path, ": needs train and eval samples (train ", d.train, ", eval ",
                 d.eval, ")");
  STREHL_REQUIRE(d.input_max > 0 && d.label_scale > 0, info_path, ": input_max ", d.input_max, " and label range [",
                 label_min, ", ", label_max, "] must be positive");
  const auto input_shape = info_value<std::vector<int>>(info, info_path, "input_shape");
  STREHL_REQUIRE(input_shape.size() == 3 && input_shape[1] == input_shape[2], info_path, ": input_shape must be [c, px, px]");
  d.channels = input_shape[0];
  d.px = input_shape[1];
  const int64_t in_row = int64_t(d.channels) * d.px * d.px, label_row = int64_t(d.px) * d.px;

  NpyArray mask = read_npy(dir + "/label_mask.npy");
  STREHL_REQUIRE(mask.shape == (std::vector<int64_t>{d.px, d.px}), dir, "/label_mask.npy: shape does not match ", d.px,
                 " x ", d.px);
  d.mask = Buffer<float>::from_host(ctx, {d.px, d.px}, mask.data);
  d.inputs = Buffer<float>(ctx, {d.samples(), d.channels, d.px, d.px});
  d.labels = Buffer<float>(ctx, {d.samples(), 1, d.px, d.px});
  int64_t loaded = 0;
  for (int k = 0; k < shards; ++k) {
    char name[32];
    std::snprintf(name, sizeof(name), "%05d.npy", k);
    NpyArray in = read_npy(dir + "/inputs_" + name), label = read_npy(dir + "/labels_" + name);
    const int64_t count = in.shape.empty() ? 0 : in.shape[0];
    STREHL_REQUIRE(in.shape == (std::vector<int64_t>{count, d.channels, d.px, d.px}) &&
                       label.shape == (std::vector<int64_t>{count, d.px, d.px}),
                   dir, "/inputs_", name, " and labels_", name, ": shapes do not match info.json");
    STREHL_REQUIRE(loaded + count <= d.samples(), dir, ": the shards hold more than the ", d.samples(),
                   " samples of info.json");
    const float input_factor = float(1.0 / d.input_max), label_factor = float(1.0 / d.label_scale);
    for (float& v : in.data) v *= input_factor;
    for (int64_t s = 0; s < count; ++s)
      for (int64_t p = 0; p < label_row; ++p) label.data[s * label_row + p] *= label_factor * mask.data[p];
    ctx.copy_to_device(d.inputs.data() + loaded * in_row, in.data.data(), in.data.size() * sizeof(float));
    ctx.copy_to_device(d.labels.data() + loaded * label_row, label.data.data(), label.data.size() * sizeof(float));
    loaded += count;
  }
  STREHL_REQUIRE(loaded == d.samples(), dir, ": the shards hold ", loaded, " samples, info.json says ", d.samples());
  ctx.synchronize();
  return d;
}

}  // namespace strehl::nn
