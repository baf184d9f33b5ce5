#include "engine/dataset/command_dataset.h"

#include <chrono>
#include <cmath>
#include <cstdio>

#include "engine/calibration/grid_map.h"
#include "engine/core/json_writer.h"
#include "engine/core/npy.h"
#include "engine/optics/pupil_crops.h"
#include "engine/optics/pyramid_wfs.h"
#include "kernels/launch.h"
#include "kernels/random.h"
#include "kernels/reduce.h"

namespace strehl {

void draw_dataset_commands(const Context& ctx, int64_t first_sample, int samples, int hddm, double log_sigma_min,
                           double log_sigma_max, double clip_v, uint32_t seed, float* hddm_v, float* tt_v) {
  const int per_sample = hddm + 2;
  const RandomKey key{seed, uint32_t(RandomStream::dataset_commands)};
  const double span = log_sigma_max - log_sigma_min;
  const float clip = float(clip_v);
  for_each(ctx, int64_t(samples) * per_sample, [=] STREHL_HD(int64_t i) {
    const int64_t s = i / per_sample;
    const int j = int(i % per_sample);
    const uint64_t sample = uint64_t(first_sample + s);
    // The level: one uniform per sample (draw 1 of the sample's counter), shared by its actuators.
    const double sigma = exp(log_sigma_min + span * uniform_open(philox_words(key, sample, 1)[0]));
    float v = float(sigma * standard_normal(key, sample * uint64_t(per_sample) + uint64_t(j), 0));
    v = v > clip ? clip : (v < -clip ? -clip : v);
    if (j < hddm)
      hddm_v[s * hddm + j] = v;
    else
      tt_v[s * 2 + (j - hddm)] = v;
  });
}

void commands_to_phase_map(const Context& ctx, const float* hddm_v, const float* tt_v, const float* tt2pzt, int samples,
                           int hddm, float* total_v) {
  for_each(ctx, int64_t(samples) * hddm, [=] STREHL_HD(int64_t i) {
    const int64_t s = i / hddm;
    const int j = int(i % hddm);
    total_v[i] = hddm_v[i] + tt2pzt[j] * tt_v[2 * s] + tt2pzt[hddm + j] * tt_v[2 * s + 1];
  });
}

void remove_mean(const Context& ctx, float* values, int samples, int n, float* sums) {
  segmented_sum(ctx, values, samples, n, sums);
  for_each(ctx, int64_t(samples) * n, [=] STREHL_HD(int64_t i) { values[i] -= sums[i / n] / float(n); });
}

namespace {

std::string shard_name(const std::string& dir, const char* what, int k) {
  char name[64];
  std::snprintf(name, sizeof(name), "/%s_%05d.npy", what, k);
  return dir + name;
}

}  // namespace

DatasetSummary generate_command_dataset(const Context& ctx, const SystemConfig& config, const Calibration& calibration,
                                        const DatasetSpec& spec, const std::string& dir,
                                        const std::function<void(int64_t)>& progress) {
  STREHL_REQUIRE(spec.size >= 2, "dataset size ", spec.size, " must be >= 2");
  STREHL_REQUIRE(spec.batch >= 1 && spec.shard_size >= 1, "dataset batch ", spec.batch, " and shard size ",
                 spec.shard_size, " must be >= 1");
  STREHL_REQUIRE(spec.train_fraction > 0 && spec.train_fraction < 1, "train fraction ", spec.train_fraction,
                 " must be in (0, 1)");
  STREHL_REQUIRE(spec.log_sigma_max >= spec.log_sigma_min, "log sigma range [", spec.log_sigma_min, ", ",
                 spec.log_sigma_max, "] is empty");
  const auto start = std::chrono::steady_clock::now();
  const int n = int(calibration.valid_actuators.size()), B = spec.batch, O = spec.out_px;
  Pupil pupil(ctx, config.telescope, config.pupil.pixels);
  DeformableMirror hddm(ctx, config.dm, pupil);
  hddm.select(calibration.valid_actuators);
  TipTiltStage tip_tilt(ctx, config.dm.tt_arcsec_per_volt, pupil);
  // Noise streams: env e of the WFS batch uses seed + e and the batch index as its frame.
  PyramidWfs wfs(ctx, config.wfs, config.telescope, pupil, B, config.loop.frame_s, spec.seed);
  const PupilCropGeometry crops = pupil_crop_geometry(wfs, spec.margin_px, O);
  GridMap grid(ctx, calibration.vdm, O);
  const Eigen::MatrixXd& t2p = calibration.tt_projectors.tt2pzt;  // n x 2
  std::vector<float> tt2pzt(size_t(2) * n);
  for (int j = 0; j < n; ++j) {
    tt2pzt[j] = float(t2p(j, 0));
    tt2pzt[n + j] = float(t2p(j, 1));
  }
  const auto d_tt2pzt = Buffer<float>::from_host(ctx, {2, n}, tt2pzt);

  const int P = config.pupil.pixels;
  Buffer<float> opd(ctx, {B, P, P}), hddm_v(ctx, {B, n}), tt_v(ctx, {B, 2}), total_v(ctx, {B, n}), sums(ctx, {B});
  Buffer<float> inputs(ctx, {B, 4, O, O}), labels(ctx, {B, O, O});
  DatasetSummary summary;
  // Photons per valid pixel: the stored inputs are O(1) whatever the magnitude.
  summary.input_scale = 1.0 / std::max(wfs.photons() / wfs.measurement_count(), 1e-30);
  summary.train = std::max<int64_t>(1, std::min<int64_t>(spec.size - 1, std::llround(spec.size * spec.train_fraction)));
  summary.eval = spec.size - summary.train;
  summary.label_min = INFINITY;
  summary.label_max = -INFINITY;

  const int64_t input_size = 4 * int64_t(O) * O, label_size = int64_t(O) * O;
  std::vector<float> shard_inputs, shard_labels, host_inputs(size_t(B) * input_size), host_labels(size_t(B) * label_size);
  int64_t shard_first = 0;
  auto flush = [&](int64_t end) {
    const int64_t count = end - shard_first;
    if (count == 0) return;
    const std::vector<int64_t> in_shape{count, 4, O, O}, label_shape{count, O, O};
    if (spec.float16) {
      write_npy_float16(shard_name(dir, "inputs", summary.shards), shard_inputs.data(), in_shape);
      write_npy_float16(shard_name(dir, "labels", summary.shards), shard_labels.data(), label_shape);
    } else {
      write_npy(shard_name(dir, "inputs", summary.shards), shard_inputs.data(), in_shape);
      write_npy(shard_name(dir, "labels", summary.shards), shard_labels.data(), label_shape);
    }
    ++summary.shards;
    shard_inputs.clear();
    shard_labels.clear();
    shard_first = end;
  };

  for (int64_t first = 0; first < spec.size; first += B) {
    const int count = int(std::min<int64_t>(B, spec.size - first));
    draw_dataset_commands(ctx, first, B, n, spec.log_sigma_min, spec.log_sigma_max, spec.clip_v, spec.seed, hddm_v.data(),
                          tt_v.data());
    opd.fill_zero();
    hddm.add_opd(hddm_v.data(), B, opd.data());
    tip_tilt.add_opd(tt_v.data(), B, opd.data());
    wfs.sense(opd.data(), uint64_t(first / B), true);
    extract_pupil_crops(ctx, crops, wfs.noisy_image(), B, float(summary.input_scale), inputs.data());
    commands_to_phase_map(ctx, hddm_v.data(), tt_v.data(), d_tt2pzt.data(), B, n, total_v.data());
    remove_mean(ctx, total_v.data(), B, n, sums.data());
    grid.scatter(total_v.data(), B, labels.data());
    ctx.copy_to_host(host_inputs.data(), inputs.data(), host_inputs.size() * sizeof(float));
    ctx.copy_to_host(host_labels.data(), labels.data(), host_labels.size() * sizeof(float));
    for (int s = 0; s < count; ++s) {
      const int64_t sample = first + s;
      const float* in = host_inputs.data() + s * input_size;
      const float* label = host_labels.data() + s * label_size;
      if (sample < summary.train) {
        for (int64_t i = 0; i < input_size; ++i) summary.input_max = std::max(summary.input_max, double(in[i]));
        for (int64_t i = 0; i < label_size; ++i) {
          summary.label_min = std::min(summary.label_min, double(label[i]));
          summary.label_max = std::max(summary.label_max, double(label[i]));
        }
      }
      shard_inputs.insert(shard_inputs.end(), in, in + input_size);
      shard_labels.insert(shard_labels.end(), label, label + label_size);
      // Shards never straddle the split, so a loader can take whole files for either side.
      if (sample + 1 - shard_first == spec.shard_size || sample + 1 == summary.train) flush(sample + 1);
    }
    if (progress) progress(first + count);
  }
  flush(spec.size);

  std::vector<uint8_t> mask(size_t(O) * O, 0);
  for (int c : calibration.vdm.cell)
    mask[size_t(c / calibration.vdm.size + grid.pad_px()) * O + c % calibration.vdm.size + grid.pad_px()] = 1;
  write_npy(dir + "/label_mask.npy", mask.data(), {O, O});
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  JsonObject info;
  info.set("samples", spec.size)
      .set("train", summary.train)
      .set("eval", summary.eval)
      .set("split", "samples [0, train) train, [train, samples) evaluate; shards never straddle the split")
      .set("shards", summary.shards)
      .set("shard_size", spec.shard_size)
      .set("dtype", spec.float16 ? "float16" : "float32")
      .set("input_shape", std::vector<int>{4, O, O})
      .set("label_shape", std::vector<int>{O, O})
      .set("input_scale", summary.input_scale)
      .set("input_unit", "photons x input_scale (photons per valid pixel = 1), negatives clipped to 0")
      .set("input_max", summary.input_max)
      .set("input_normalisation", "network input = stored input / input_max")
      .set("label_unit", "volts on the HDDM grid: HDDM + tt2pzt(TT), mean over valid actuators removed")
      .set("label_min", summary.label_min)
      .set("label_max", summary.label_max)
      .set("label_normalisation", "network target = label / ((label_max - label_min) / 0.9), masked")
      .set("crop_px", crops.crop_px)
      .set("pad_px", crops.pad_px)
      .set("vdm_px", calibration.vdm.size)
      .set("valid_actuators", n)
      .set("log_sigma_range", std::vector<double>{spec.log_sigma_min, spec.log_sigma_max})
      .set("clip_v", spec.clip_v)
      .set("seed", spec.seed)
      .set("photons_per_frame", wfs.photons())
      .set("seconds", summary.seconds);
  info.save(dir + "/info.json");
  return summary;
}

}  // namespace strehl
