// The U-Net dataset on the small system: pupil crops equal the camera pixels, labels are the
// virtual-DM map of HDDM + tt2pzt(TT) with zero mean on the valid actuators and zero elsewhere,
// the command levels span the log-uniform range, shards respect the split, a rerun is identical,
// and float16 storage rounds the float32 values.
#include <cmath>
#include <filesystem>

#include "engine/calibration/calibration.h"
#include "engine/dataset/command_dataset.h"
#include "engine/core/npy.h"
#include "engine/optics/pupil_crops.h"
#include "tests/test_inputs.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

namespace fs = std::filesystem;

struct Fixture {
  std::unique_ptr<Context> ctx = testing::cpu_context();
  SystemConfig config = testing::small_config();
  Calibration calibration;
  Fixture() {
    calibration = testing::calibrate(*ctx, config);
  }
};
const Fixture& fixture() {
  static Fixture f;
  return f;
}

std::string generate(const DatasetSpec& spec, const std::string& name, DatasetSummary* summary = nullptr) {
  const auto& f = fixture();
  const std::string dir = ::testing::TempDir() + "/strehl_dataset_" + name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  DatasetSummary s = generate_command_dataset(*f.ctx, f.config, f.calibration, spec, dir);
  if (summary) *summary = s;
  return dir;
}

TEST(Dataset, PupilCropsAreTheCameraPixels) {
  const auto& f = fixture();
  Pupil pupil(*f.ctx, f.config.telescope, f.config.pupil.pixels);
  PyramidWfs wfs(*f.ctx, f.config.wfs, f.config.telescope, pupil, 1, f.config.loop.frame_s, 1);
  auto opd = Buffer<float>::from_host(*f.ctx, {1, pupil.pixels(), pupil.pixels()}, testing::test_phase(1, pupil.pixels(), 4, 0.1));
  wfs.sense(opd.data(), 0, true);
  const PupilCropGeometry g = pupil_crop_geometry(wfs, 4, 64);
  EXPECT_EQ(g.crop_px, 16 + 8);
  EXPECT_EQ(g.pad_px, 20);
  Buffer<float> out(*f.ctx, {1, 4, 64, 64});
  extract_pupil_crops(*f.ctx, g, wfs.noisy_image(), 1, 2.0f, out.data());
  auto crops = testing::download(*f.ctx, out.data(), 4 * 64 * 64);
  auto camera = testing::download(*f.ctx, wfs.noisy_image(), size_t(wfs.camera_px()) * wfs.camera_px());
  const int C = wfs.camera_px();
  for (int q = 0; q < 4; ++q) {
    auto [ox, oy] = wfs.pupil_image_origin(q);
    for (int y = 0; y < 64; ++y)
      for (int x = 0; x < 64; ++x) {
        const int cx = x - g.pad_px - 4 + ox, cy = y - g.pad_px - 4 + oy;
        const bool inside = x >= g.pad_px && x < g.pad_px + g.crop_px && y >= g.pad_px && y < g.pad_px + g.crop_px;
        const float expected = inside ? 2.0f * std::max(camera[size_t(cy) * C + cx], 0.0f) : 0.0f;
        ASSERT_EQ(crops[(size_t(q) * 64 + y) * 64 + x], expected) << "q " << q << " x " << x << " y " << y;
      }
  }
  EXPECT_THROW(pupil_crop_geometry(wfs, 30, 64), Error);
}

TEST(Dataset, LabelsInputsSplitAndLevels) {
  DatasetSpec spec;
  spec.size = 50;
  spec.batch = 16;
  spec.shard_size = 15;
  DatasetSummary summary;
  const std::string dir = generate(spec, "main", &summary);
  EXPECT_EQ(summary.train, 40);
  EXPECT_EQ(summary.eval, 10);
  auto mask = read_npy(dir + "/label_mask.npy");
  ASSERT_EQ(mask.shape, (std::vector<int64_t>{64, 64}));
  const auto& f = fixture();
  int valid = 0;
  for (float m : mask.data) valid += m > 0;
  EXPECT_EQ(valid, int(f.calibration.valid_actuators.size()));
  // Shards: 15, 15, 10 (train ends at 40), 10.
  std::vector<int64_t> sizes;
  std::vector<float> labels, inputs;
  for (int k = 0; k < summary.shards; ++k) {
    char name[32];
    std::snprintf(name, sizeof(name), "%05d.npy", k);
    auto l = read_npy(dir + "/labels_" + name), in = read_npy(dir + "/inputs_" + name);
    ASSERT_EQ(in.shape.size(), 4u);
    EXPECT_EQ(in.shape[0], l.shape[0]);
    EXPECT_EQ(in.shape[1], 4);
    sizes.push_back(l.shape[0]);
    labels.insert(labels.end(), l.data.begin(), l.data.end());
    inputs.insert(inputs.end(), in.data.begin(), in.data.end());
  }
  EXPECT_EQ(sizes, (std::vector<int64_t>{15, 15, 10, 10}));
  for (float v : inputs) ASSERT_GE(v, 0.0f);
  // The label of every sample: zero off the mask, zero mean on it; its spread follows the level.
  const int n = valid;
  std::vector<double> log_rms;
  for (int s = 0; s < 50; ++s) {
    double sum = 0, sq = 0;
    for (int p = 0; p < 64 * 64; ++p) {
      const float v = labels[size_t(s) * 4096 + p];
      if (mask.data[p] == 0) {
        ASSERT_EQ(v, 0.0f) << "sample " << s << " pixel " << p;
      } else {
        sum += v;
        sq += double(v) * v;
      }
    }
    EXPECT_LT(std::fabs(sum / n), 1e-4 * std::sqrt(sq / n) + 1e-6) << "sample " << s;
    log_rms.push_back(std::log(std::sqrt(sq / n)));
  }
  const double lo = *std::min_element(log_rms.begin(), log_rms.end()), hi = *std::max_element(log_rms.begin(), log_rms.end());
  EXPECT_GT(lo, 0.0);   // sigma >= e^0.5 (the tip-tilt part only adds)
  EXPECT_LT(hi, 7.5);   // clipped at 1000 V
  EXPECT_GT(hi - lo, 3.0);  // spread over the log-uniform range
}

TEST(Dataset, LabelIsTheMapOfTheCommandsPhase) {
  const auto& f = fixture();
  DatasetSpec spec;
  spec.size = 8;
  spec.batch = 8;
  const std::string dir = generate(spec, "map");
  const int n = int(f.calibration.valid_actuators.size());
  Buffer<float> hddm(*f.ctx, {8, n}), tt(*f.ctx, {8, 2});
  draw_dataset_commands(*f.ctx, 0, 8, n, spec.log_sigma_min, spec.log_sigma_max, spec.clip_v, spec.seed, hddm.data(),
                        tt.data());
  auto h = testing::download(*f.ctx, hddm.data(), size_t(8) * n), t = testing::download(*f.ctx, tt.data(), 16);
  auto labels = read_npy(dir + "/labels_00000.npy");  // the 6 training samples (8 x 0.8)
  ASSERT_EQ(labels.shape[0], 6);
  const auto& vdm = f.calibration.vdm;
  const int pad = (64 - vdm.size) / 2;
  for (int s = 0; s < 6; ++s) {
    std::vector<double> total(n);
    double mean = 0;
    for (int j = 0; j < n; ++j) {
      total[j] = h[size_t(s) * n + j] + f.calibration.tt_projectors.tt2pzt(j, 0) * t[2 * s] +
                 f.calibration.tt_projectors.tt2pzt(j, 1) * t[2 * s + 1];
      mean += total[j] / n;
    }
    for (int j = 0; j < n; ++j) {
      const int cell = vdm.cell[j], y = cell / vdm.size + pad, x = cell % vdm.size + pad;
      EXPECT_NEAR(labels.data[size_t(s) * 4096 + y * 64 + x], total[j] - mean, 1e-4 * (std::fabs(total[j]) + 1));
    }
  }
}

TEST(Dataset, RerunIsIdenticalAndFloat16Rounds) {
  DatasetSpec spec;
  spec.size = 12;
  spec.batch = 8;
  const std::string a = generate(spec, "a"), b = generate(spec, "b");
  EXPECT_EQ(read_npy(a + "/inputs_00000.npy").data, read_npy(b + "/inputs_00000.npy").data);
  EXPECT_EQ(read_npy(a + "/labels_00001.npy").data, read_npy(b + "/labels_00001.npy").data);
  spec.float16 = true;
  const std::string h = generate(spec, "half");
  auto full = read_npy(a + "/inputs_00000.npy"), half = read_npy(h + "/inputs_00000.npy");
  EXPECT_EQ(half.dtype, "<f2");
  ASSERT_EQ(full.data.size(), half.data.size());
  for (size_t i = 0; i < full.data.size(); ++i) ASSERT_EQ(half.data[i], half_to_float(float_to_half(full.data[i])));
}

// Same samples on the GPU: the labels agree to float rounding; the noisy inputs share the noise
// streams and differ only where a Poisson draw sits at a rounding boundary.
TEST(DatasetParity, GpuMatchesCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  const auto& f = fixture();
  DatasetSpec spec;
  spec.size = 16;
  spec.batch = 8;
  spec.train_fraction = 0.5;
  std::vector<float> inputs[2], labels[2];
  int i = 0;
  for (const Context* ctx : {f.ctx.get(), gpu.get()}) {
    const std::string dir = ::testing::TempDir() + "/strehl_dataset_parity_" + std::to_string(i);
    fs::remove_all(dir);
    fs::create_directories(dir);
    generate_command_dataset(*ctx, f.config, f.calibration, spec, dir);
    inputs[i] = read_npy(dir + "/inputs_00000.npy").data;
    labels[i] = read_npy(dir + "/labels_00000.npy").data;
    ++i;
  }
  EXPECT_LT(testing::relative_l2(labels[1], labels[0]), testing::kParityFp32);
  EXPECT_LT(testing::relative_l2(inputs[1], inputs[0]), 1e-2);
}

}  // namespace
}  // namespace strehl
