// The U-Net's random-command dataset (SPEC.md section 4), generated on the device in batches: per
// sample a level sigma = exp(U(log_sigma_min, log_sigma_max)) volts shared by all actuators, HDDM and
// TT commands ~ N(0, sigma^2) clipped to +-clip_v, applied with no turbulence and with the WFS noise
// on; the input is the four pupil-image crops (engine/optics/pupil_crops.h) and the label the
// virtual-DM map of the commands' phase on the HDDM grid (HDDM + tt2pzt(TT), mean over the valid
// actuators removed), both in the network's out_px frame.
#pragma once
#include <functional>
#include <string>

#include "engine/calibration/calibration.h"

namespace strehl {

struct DatasetSpec {
  int64_t size = 200000;
  int batch = 256;              // samples per WFS launch
  int shard_size = 10000;       // samples per .npy file
  double log_sigma_min = 0.5, log_sigma_max = 6.0;
  double clip_v = 1000.0;
  double train_fraction = 0.8;  // the first samples train, the rest evaluate
  bool float16 = false;
  int margin_px = 4;
  int out_px = 64;
  uint32_t seed = 1;
};

struct DatasetSummary {
  int64_t train = 0, eval = 0;
  int shards = 0;
  double input_scale = 0;   // stored input = photons x input_scale (so float16 stays O(1))
  double input_max = 0;     // of the stored training inputs: the network divides by it
  double label_min = 0, label_max = 0;  // of the training labels, volts
  double seconds = 0;
};

// Writes DIR/inputs_<k>.npy (n x 4 x out x out), DIR/labels_<k>.npy (n x out x out, volts),
// DIR/label_mask.npy (out x out) and DIR/info.json. `progress(done)` is called after each batch.
DatasetSummary generate_command_dataset(const Context& ctx, const SystemConfig& config, const Calibration& calibration,
                                        const DatasetSpec& spec, const std::string& dir,
                                        const std::function<void(int64_t)>& progress = {});

// The kernels of one batch (public: CUDA device lambdas need functions with external linkage).
void draw_dataset_commands(const Context& ctx, int64_t first_sample, int samples, int hddm, double log_sigma_min,
                           double log_sigma_max, double clip_v, uint32_t seed, float* hddm_v, float* tt_v);
void commands_to_phase_map(const Context& ctx, const float* hddm_v, const float* tt_v, const float* tt2pzt, int samples,
                           int hddm, float* total_v);
// values[s] -= mean(values[s]) for each of `samples` rows of n; sums is scratch of `samples`.
void remove_mean(const Context& ctx, float* values, int samples, int n, float* sums);

}  // namespace strehl
