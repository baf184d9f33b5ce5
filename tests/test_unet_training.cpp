// U-Net training around the layers: the plateau / early-stop rules against PyTorch's
// ReduceLROnPlateau on a hand-made loss sequence, the dataset as the network sees it (inputs in
// [0, 1] on the training side, targets spanning 0.9 and masked), and a short training through the
// real command line that writes its metrics and a loadable best checkpoint.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "engine/calibration/calibration.h"
#include "engine/dataset/command_dataset.h"
#include "nn/checkpoint.h"
#include "nn/plateau_schedule.h"
#include "nn/unet.h"
#include "nn/unet_dataset.h"
#include "rl/unet_reconstructor.h"
#include "tests/test_inputs.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

TEST(nnSchedule, PlateauAndEarlyStopFollowPyTorch) {
  nn::PlateauSchedule s(1.0, 0.2, 2, 4);
  // epoch: 1 best; 2 best; 3, 4 bad (<= patience); 5 bad -> x0.2; 6 = 0.99999 x best: within the
  // 1e-4 threshold, still bad, but a new best for early stopping; 7, 8, 9 bad -> x0.2 at 8; stop at 10.
  const double losses[] = {1.0, 0.5, 0.6, 0.6, 0.6, 0.499995, 0.7, 0.7, 0.7, 0.7};
  const double rates[] = {1, 1, 1, 1, 0.2, 0.2, 0.2, 0.04, 0.04, 0.04};
  const bool best[] = {true, true, false, false, false, true, false, false, false, false};
  for (int e = 0; e < 10; ++e) {
    EXPECT_EQ(s.record(losses[e]), best[e]) << "epoch " << e + 1;
    EXPECT_NEAR(s.learning_rate(), rates[e], 1e-12) << "epoch " << e + 1;
    EXPECT_EQ(s.should_stop(), e == 9) << "epoch " << e + 1;
  }
}

std::string make_dataset(const std::string& name, int size) {
  auto ctx = testing::cpu_context();
  SystemConfig c = testing::small_config();
  Calibration cal = testing::calibrate(*ctx, c);
  const std::string dir = ::testing::TempDir() + "/strehl_unet_" + name;
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  DatasetSpec spec;
  spec.size = size;
  spec.batch = 16;
  spec.shard_size = 16;
  generate_command_dataset(*ctx, c, cal, spec, dir);
  return dir;
}

TEST(nnDataset, LoadedAsTheNetworkSeesIt) {
  auto ctx = testing::cpu_context();
  const std::string dir = make_dataset("load", 40);
  nn::UNetDataset d = nn::load_unet_dataset(*ctx, dir);
  EXPECT_EQ(d.train, 32);
  EXPECT_EQ(d.eval, 8);
  EXPECT_EQ(d.px, 64);
  auto in = testing::download(*ctx, d.inputs.data(), size_t(d.samples()) * 4 * 64 * 64);
  auto label = testing::download(*ctx, d.labels.data(), size_t(d.samples()) * 64 * 64);
  auto mask = testing::download(*ctx, d.mask.data(), 64 * 64);
  float in_max = 0, lo = 0, hi = 0;
  for (size_t i = 0; i < size_t(d.train) * 4 * 4096; ++i) in_max = std::max(in_max, in[i]);
  for (size_t i = 0; i < size_t(d.train) * 4096; ++i) {
    lo = std::min(lo, label[i]);
    hi = std::max(hi, label[i]);
    if (mask[i % 4096] == 0) ASSERT_EQ(label[i], 0.0f);
  }
  EXPECT_FLOAT_EQ(in_max, 1.0f);
  EXPECT_NEAR(hi - lo, 0.9, 1e-5);
  std::filesystem::remove(dir + "/labels_00001.npy");
  EXPECT_THROW(nn::load_unet_dataset(*ctx, dir), Error);
}

TEST(nnTrainUNet, CommandLineTrainsAndKeepsTheBestCheckpoint) {
  const std::string data = make_dataset("cli", 48);
  const std::string out = ::testing::TempDir() + "/strehl_unet_cli_out";
  std::filesystem::remove_all(out);
  const auto train = testing::run_strehl("train-unet " + std::string(STREHL_SOURCE_DIR) +
                                         "/configs/small.yaml --device cpu --set unet.base_width=4 --set unet.batch=8 "
                                         "--epochs 3 --data " + data + " --out " + out);
  ASSERT_EQ(train.code, 0) << train.output;
  const std::string metrics = testing::read_text(out + "/metrics.csv");
  EXPECT_EQ(metrics.substr(0, metrics.find('\n')), "epoch,learning_rate,train_loss,eval_loss,best_eval,seconds,samples_per_s");
  EXPECT_EQ(std::count(metrics.begin(), metrics.end(), '\n'), 4);
  EXPECT_NE(testing::read_text(out + "/meta.json").find("\"label_scale\""), std::string::npos);
  // The trained network closes the loop beside the linear reconstructor, and in a 2-D gain scan.
  auto run = [](const std::string& args) { return testing::run_strehl(args); };
  const std::string small = std::string(STREHL_SOURCE_DIR) + "/configs/small.yaml --device cpu --cache " +
                            ::testing::TempDir() + "/strehl_unet_cache";
  auto loop = run("run " + small + " --controller unet+linear --set control.unet=" + out + " --frames 20 --out " + out +
                  "/loop");
  ASSERT_EQ(loop.code, 0) << loop.output;
  EXPECT_NE(testing::read_text(out + "/loop/metrics.csv").find(",0.5,"), std::string::npos);  // gain_nl column
  auto scan = run("scan-gain " + small + " --controller unet+linear --set control.unet=" + out +
                  " --nl-gains 0.2,0.5 --gains 0.4 --seeds 1 --frames 10 --out " + out + "/scan");
  ASSERT_EQ(scan.code, 0) << scan.output;
  const std::string best = testing::read_text(out + "/scan/best.csv");
  EXPECT_NE(best.find("best_gain_nl"), std::string::npos);
  EXPECT_EQ(std::count(best.begin(), best.end(), '\n'), 2);
  const std::string table = testing::read_text(out + "/scan/scan.csv");
  EXPECT_EQ(std::count(table.begin(), table.end(), '\n'), 3);
  // Experiment 1 on the same shapes for both reconstructors: 8 levels x 2 shapes x 2 iterations each.
  auto accuracy = run("eval-reconstruction " + small + " --unet " + out + " --shapes 2 --iterations 2 --out " + out + "/acc");
  ASSERT_EQ(accuracy.code, 0) << accuracy.output;
  const std::string trials = testing::read_text(out + "/acc/trials.csv");
  EXPECT_EQ(std::count(trials.begin(), trials.end(), '\n'), 1 + 2 * 8 * 2 * 2);
  const std::string summary = testing::read_text(out + "/acc/summary.csv");
  EXPECT_EQ(std::count(summary.begin(), summary.end(), '\n'), 1 + 2 * 8);
  EXPECT_NE(summary.find("\nunet,6,7,2.56,128,2,"), std::string::npos) << summary;
  if (testing::have_matplotlib())
    EXPECT_TRUE(std::filesystem::exists(out + "/acc/reconstruction.png")) << accuracy.output;
  auto missing = run("run " + small + " --controller unet --frames 5 --out " + out + "/missing");
  EXPECT_NE(missing.code, 0);
  EXPECT_NE(missing.output.find("needs control.unet"), std::string::npos) << missing.output;
  // The best checkpoint loads into the same network and is refused by a wider one, by name.
  auto ctx = testing::cpu_context();
  nn::UNetConfig config;
  config.base_width = 4;
  nn::ParameterSlab slab;
  nn::UNet net(slab, config);
  slab.allocate(*ctx);
  EXPECT_NO_THROW(nn::load_checkpoint(slab, out + "/unet_best.safetensors"));
  config.base_width = 8;
  nn::ParameterSlab wide_slab;
  nn::UNet wide(wide_slab, config);
  wide_slab.allocate(*ctx);
  try {
    nn::load_checkpoint(wide_slab, out + "/unet_best.safetensors");
    ADD_FAILURE() << "a checkpoint of another width loaded";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("down.0.conv.weight"), std::string::npos) << e.what();
  }
}

// unet.math and unet.conv reach the network train-unet and bench nn build; another conv is refused by name.
TEST(nnTrainUNet, TrainingNetworkTakesTheMathAndTheConvolutions) {
  UNetConfigSection u;
  nn::UNetConfig net = unet_training_config(u);
  EXPECT_TRUE(net.gemm && !net.tf32 && net.in_channels == 4 && net.base_width == 64 && net.levels == 6)
      << "the default: strict fp32 on cuBLAS GEMMs";
  u.conv = "cudnn";
  EXPECT_FALSE(unet_training_config(u).gemm) << "unet.conv: cudnn";
  u.base_width = 8, u.levels = 5, u.math = "tf32", u.conv = "gemm";
  net = unet_training_config(u, 3);
  EXPECT_TRUE(net.gemm && net.tf32 && !net.bf16 && !net.streamed && !net.implicit);
  EXPECT_EQ(net.in_channels, 3);
  EXPECT_EQ(net.base_width, 8);
  EXPECT_EQ(net.levels, 5);
  const auto bad = testing::run_strehl("train-unet " + std::string(STREHL_SOURCE_DIR) +
                                       "/configs/small.yaml --device cpu --set unet.conv=cublas --data /nonexistent --out " +
                                       ::testing::TempDir() + "/strehl_unet_bad_conv");
  EXPECT_NE(bad.code, 0);
  EXPECT_NE(bad.output.find("unet.conv"), std::string::npos) << bad.output;
  EXPECT_NE(bad.output.find("gemm"), std::string::npos) << bad.output;
}

// control.unet_conv: auto (the default) takes the formulation measured fastest for the loop's math;
// a named one is kept as it is.
TEST(nnTrainUNet, LoopInferenceResolvesAutoByTheMath) {
  ControlConfig loop;
  ASSERT_EQ(loop.unet_conv, "auto");
  const auto resolved = [&](const std::string& math) {
    loop.unet_math = math;
    nn::UNetConfig net;
    set_loop_inference(net, loop);
    return net;
  };
  nn::UNetConfig net = resolved("fp32");
  EXPECT_TRUE(net.gemm && net.streamed && !net.implicit && !net.bf16 && !net.tf32) << "fp32: streamed";
  net = resolved("bf16");
  EXPECT_TRUE(net.gemm && net.streamed && !net.implicit && net.bf16) << "bf16: streamed";
  net = resolved("tf32");
  EXPECT_TRUE(net.gemm && !net.streamed && net.tf32) << "tf32: gemm";
  loop.unet_conv = "gemm";
  EXPECT_FALSE(resolved("fp32").streamed) << "a named formulation is kept";
  loop.unet_conv = "heuristic";
  EXPECT_FALSE(resolved("fp32").gemm);
  EXPECT_EQ(loop.unet_conv_in_effect(), "heuristic");
}

}  // namespace
}  // namespace strehl

namespace strehl {
namespace {

// -split of SPEC.md section 3: a pure tilt on the HDDM grid goes to the TT stage (HDDM part ~ 0), and
// a filtered-basis HDDM mode stays on the HDDM.
TEST(UNetSplit, TiltGoesToTheStageModesStayOnTheMirror) {
  auto ctx = testing::cpu_context();
  SystemConfig c = testing::small_config();
  Calibration cal = testing::calibrate(*ctx, c);
  const int n = int(cal.valid_actuators.size());
  const Eigen::MatrixXd split = negative_split_matrix(cal);
  ASSERT_EQ(split.rows(), n + 2);
  for (int axis = 0; axis < 2; ++axis) {
    Eigen::VectorXd c_nl = split * cal.tt_projectors.tt2pzt.col(axis);
    EXPECT_NEAR(c_nl(n + axis), -1.0, 0.01);
    EXPECT_NEAR(c_nl(n + 1 - axis), 0.0, 0.01);
    EXPECT_LT(c_nl.head(n).norm(), 0.05 * cal.tt_projectors.tt2pzt.col(axis).norm());
  }
  Eigen::VectorXd mode = cal.basis.btt.col(4).head(n);
  Eigen::VectorXd c_nl = split * mode;
  EXPECT_LT((c_nl.head(n) + mode).norm(), 1e-6 * mode.norm());
  EXPECT_LT(c_nl.tail(2).norm(), 1e-6 * mode.norm() + 1e-9);
}

}  // namespace
}  // namespace strehl
