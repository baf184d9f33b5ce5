// The training machinery of nn/: the parameter slab and its initialisers, Adam against a hand-worked
// PyTorch example, the two losses, and safetensors checkpoints.
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>

#include "nn/checkpoint.h"
#include "nn/loss.h"
#include "nn/safetensors.h"
#include "nn/unet.h"
#include "tests/nn_harness.h"

namespace strehl::nn {
namespace {

std::string temp_path(const std::string& name) { return ::testing::TempDir() + "strehl_" + name; }

TEST(nnTraining, SlabKeepsTensorsAlignedAndInitialisesThem) {
  auto ctx = strehl::testing::cpu_context();
  ParameterSlab slab;
  int w = slab.add_parameter("w", {64, 32, 4, 4}, Initialiser::normal(0.f, 0.02f));
  int x = slab.add_parameter("x", {3, 5, 7}, Initialiser::xavier_uniform());
  int c = slab.add_parameter("c", {5}, Initialiser::constant(1.5f));
  int s = slab.add_state("running_var", {5}, Initialiser::constant(1.f));
  EXPECT_THROW(slab.add_parameter("w", {1}, Initialiser::zeros()), Error);  // duplicate name
  slab.allocate(*ctx);
  slab.initialise(3);
  EXPECT_EQ(slab.tensor(x).offset % 16, 0);
  EXPECT_EQ(slab.tensor(c).offset % 16, 0);
  double sum = 0, squares = 0;
  const int64_t n = 64 * 32 * 16;
  for (int64_t i = 0; i < n; ++i) sum += slab.value(w)[i], squares += std::pow(slab.value(w)[i], 2);
  EXPECT_NEAR(sum / n, 0.0, 5e-4);
  EXPECT_NEAR(std::sqrt(squares / n), 0.02, 5e-4);
  // Xavier: fan_in 5 * 7, fan_out 3 * 7 -> bound sqrt(6 / 56).
  const double bound = std::sqrt(6.0 / 56.0);
  float largest = 0;
  for (int i = 0; i < 105; ++i) largest = std::max(largest, std::abs(slab.value(x)[i]));
  EXPECT_LE(largest, bound);
  EXPECT_GT(largest, 0.8 * bound);
  EXPECT_EQ(slab.value(c)[4], 1.5f);
  EXPECT_EQ(slab.value(s)[0], 1.f);
  EXPECT_THROW(slab.grad(s), Error);
  // Same seed, same numbers; another seed, others.
  ParameterSlab again;
  again.add_parameter("w", {64, 32, 4, 4}, Initialiser::normal(0.f, 0.02f));
  again.allocate(*ctx);
  again.initialise(3);
  EXPECT_EQ(again.value(0)[100], slab.value(w)[100]);
  again.initialise(4);
  EXPECT_NE(again.value(0)[100], slab.value(w)[100]);
}

TEST(nnTraining, AdamMatchesTheHandWorkedPyTorchExample) {
  // torch.optim.Adam([p], lr=0.1) from p = 1 with gradients 0.5, -1, 2 (betas 0.9, 0.999, eps 1e-8):
  //   t=1: m = 0.05,    v = 0.00025,       p = 1 - 0.1 * (0.05/0.1) / (sqrt(0.00025/0.001) + eps)  = 0.900000002
  //   t=2: m = -0.055,  v = 0.00124975,    p += 0.1 * (0.055/0.19) / sqrt(0.00124975/0.001999)     = 0.93661035
  //   t=3: m = 0.1505,  v = 0.00524850025, p -= 0.1 * (0.1505/0.271) / sqrt(0.0052485/0.002997001) = 0.89464479
  // and a second parameter with weight decay 0.5 on the first step: g = 0.5 + 0.5 * 1 = 1 -> p = 0.9 too.
  auto ctx = strehl::testing::cpu_context();
  ParameterSlab slab;
  int p = slab.add_parameter("p", {1}, Initialiser::constant(1.f));
  slab.allocate(*ctx);
  slab.initialise(0);
  AdamConfig config;
  config.learning_rate = 0.1;
  const float grads[3] = {0.5f, -1.f, 2.f};
  const double expected_p[3] = {0.900000002, 0.9366103542405654, 0.8946447927181046};
  const double expected_m[3] = {0.05, -0.055, 0.1505}, expected_v[3] = {0.00025, 0.00124975, 0.00524850025};
  for (int t = 0; t < 3; ++t) {
    slab.zero_grad();
    slab.grad(p)[0] = grads[t];
    slab.adam_step(config, t + 1);
    EXPECT_NEAR(slab.value(p)[0], expected_p[t], 2e-7) << "step " << t + 1;
    EXPECT_NEAR(slab.adam_m()[0], expected_m[t], 1e-6 * std::abs(expected_m[t]));  // float rounding
    EXPECT_NEAR(slab.adam_v()[0], expected_v[t], 1e-6 * expected_v[t]);
  }
  ParameterSlab decayed;
  decayed.add_parameter("p", {1}, Initialiser::constant(1.f));
  decayed.allocate(*ctx);
  decayed.initialise(0);
  config.weight_decay = 0.5;
  decayed.grads()[0] = 0.5f;
  decayed.adam_step(config, 1);
  EXPECT_NEAR(decayed.value(0)[0], 0.9, 2e-7);
  EXPECT_NEAR(decayed.adam_m()[0], 0.1, 1e-7);
}

// adam_step(config) keeps the count on the device: the same values as counting on the host, from
// set_adam_step's count on.
TEST(nnTraining, AdamWithTheStepCountOnTheDevice) {
  auto ctx = strehl::testing::cpu_context();
  ParameterSlab host, device;
  for (ParameterSlab* s : {&host, &device}) {
    s->add_parameter("p", {3}, Initialiser::constant(1.f));
    s->allocate(*ctx);
    s->initialise(0);
  }
  AdamConfig config;
  config.learning_rate = 0.1;
  const float grads[4] = {0.5f, -1.f, 2.f, 0.25f};
  int64_t host_step = 0;
  for (int t = 0; t < 4; ++t) {
    if (t == 2) {  // a count set from outside (a loaded checkpoint's): both go on from step 6
      device.set_adam_step(5);
      host_step = 5;
    }
    for (ParameterSlab* s : {&host, &device})
      for (int i = 0; i < 3; ++i) s->grads()[i] = grads[t] * float(i + 1);
    host.adam_step(config, ++host_step);
    device.adam_step(config);
    for (int i = 0; i < 3; ++i) EXPECT_EQ(device.values()[i], host.values()[i]) << "step " << host_step << ", value " << i;
  }
  device.set_adam_step(0);  // a reset: the next step is step 1 again (bias corrections of t = 1)
  ParameterSlab fresh;
  fresh.add_parameter("p", {3}, Initialiser::constant(1.f));
  fresh.allocate(*ctx);
  fresh.initialise(0);
  for (int i = 0; i < 3; ++i) device.values()[i] = 1.f, device.adam_m()[i] = device.adam_v()[i] = 0.f;
  for (ParameterSlab* s : {&device, &fresh})
    for (int i = 0; i < 3; ++i) s->grads()[i] = 0.5f;
  device.adam_step(config);
  fresh.adam_step(config, 1);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(device.values()[i], fresh.values()[i]);
  EXPECT_THROW(device.set_adam_step(-1), Error);
}

TEST(nnTraining, MseLossAndGradient) {
  auto ctx = strehl::testing::cpu_context();
  std::vector<float> p = {1.f, 2.f, -1.f, 0.5f}, y = {0.f, 2.5f, -1.f, 1.5f};
  std::vector<float> grad(4);
  float loss = 0;
  mse_loss(*ctx, {p.data(), {1, 1, 2, 2}}, {y.data(), {1, 1, 2, 2}}, &loss, grad.data());
  EXPECT_NEAR(loss, (1 + 0.25 + 0 + 1) / 4.0, 1e-7);
  EXPECT_NEAR(grad[0], 2 * 1.0 / 4, 1e-7);
  EXPECT_NEAR(grad[1], 2 * -0.5 / 4, 1e-7);
  EXPECT_NEAR(grad[3], 2 * -1.0 / 4, 1e-7);
  EXPECT_THROW(mse_loss(*ctx, {p.data(), {1, 1, 2, 2}}, {y.data(), {1, 1, 1, 4}}, &loss, nullptr), Error);
}

TEST(nnTraining, L1RelativeLossOnValidPixels) {
  // Two samples of 2 x 2 pixels; the mask drops pixel 3.
  auto ctx = strehl::testing::cpu_context();
  std::vector<float> mask = {1.f, 1.f, 1.f, 0.f};
  std::vector<float> p = {1.f, 0.f, -2.f, 9.f, 0.5f, 0.5f, 0.5f, -9.f};
  std::vector<float> y = {0.5f, 0.f, -1.f, 0.f, 0.f, 1.f, 0.5f, 9.f};
  std::vector<float> grad(8);
  float loss = 0;
  const Dims d{2, 1, 2, 2};
  l1_relative_loss(*ctx, {p.data(), d}, {y.data(), d}, mask.data(), &loss, grad.data());
  // sample 0: sum|p - y| = 0.5 + 0 + 1 = 1.5, mean|y| = 1.5 / 3 = 0.5 -> 1.5 / 0.502
  // sample 1: sum|p - y| = 0.5 + 0.5 + 0 = 1,  mean|y| = 1.5 / 3 = 0.5 -> 1 / 0.502
  const double expected = (1.5 / 0.502 + 1.0 / 0.502) / 2;
  EXPECT_NEAR(loss, expected, 1e-6);
  EXPECT_NEAR(grad[0], 1.0 / 0.502 / 2, 1e-6);
  EXPECT_EQ(grad[1], 0.f);  // |0| has gradient 0, as torch.abs
  EXPECT_NEAR(grad[2], -1.0 / 0.502 / 2, 1e-6);
  EXPECT_EQ(grad[3], 0.f);  // masked
  EXPECT_NEAR(grad[4], 1.0 / 0.502 / 2, 1e-6);
  EXPECT_NEAR(grad[5], -1.0 / 0.502 / 2, 1e-6);
  EXPECT_EQ(grad[7], 0.f);
}

TEST(nnTraining, SafetensorsFileLayout) {
  const std::string path = temp_path("layout.safetensors");
  write_safetensors(path, {{"a.weight", {2, 3}, {1, 2, 3, 4, 5, 6}}, {"b", {1}, {-0.5f}}});
  std::ifstream in(path, std::ios::binary);
  unsigned char length[8];
  in.read(reinterpret_cast<char*>(length), 8);
  uint64_t header_bytes = 0;
  for (int b = 0; b < 8; ++b) header_bytes |= uint64_t(length[b]) << (8 * b);
  EXPECT_EQ(header_bytes % 8, 0u);
  std::string header(header_bytes, ' ');
  in.read(header.data(), std::streamsize(header_bytes));
  EXPECT_EQ(header.rfind("{\"a.weight\":{\"dtype\":\"F32\",\"shape\":[2,3],\"data_offsets\":[0,24]},"
                         "\"b\":{\"dtype\":\"F32\",\"shape\":[1],\"data_offsets\":[24,28]}}",
                         0),
            0u)
      << header;
  auto back = read_safetensors(path);
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[0].name, "a.weight");
  EXPECT_EQ(back[0].shape, (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(back[1].data, std::vector<float>{-0.5f});
  std::remove(path.c_str());
  std::ofstream(path) << "not a checkpoint";
  EXPECT_THROW(read_safetensors(path), Error);
  std::remove(path.c_str());
}

TEST(nnTraining, CheckpointRoundTripIsBitExactAndRefusesOtherShapes) {
  auto ctx = strehl::testing::cpu_context();
  UNetConfig config;
  config.base_width = 4;
  ParameterSlab saved;
  UNet net(saved, config);
  saved.allocate(*ctx);
  saved.initialise(21);
  for (int64_t i = 0; i < saved.state_count(); ++i) saved.states()[i] = 0.001f * float(i) + 0.3f;  // running stats
  const std::string path = temp_path("unet.safetensors");
  save_checkpoint(saved, path);

  ParameterSlab loaded;
  UNet twin(loaded, config);
  loaded.allocate(*ctx);
  loaded.initialise(99);
  load_checkpoint(loaded, path);
  for (const SlabTensor& t : saved.tensors()) {
    int id = loaded.find(t.name);
    ASSERT_GE(id, 0) << t.name;
    EXPECT_EQ(0, std::memcmp(saved.value(saved.find(t.name)), loaded.value(id), t.shape.count() * sizeof(float)))
        << t.name;
  }
  EXPECT_GE(saved.find("down.1.bn.running_mean"), 0);
  EXPECT_GE(saved.find("up.0.conv.bias"), 0);

  // A reader of the format's own rules that shares no code with ours (profiling/check_safetensors.py,
  // Python's standard library only) takes the file and reads the same values.
  const int id = saved.find("down.1.bn.running_mean");
  double sum = 0;
  for (int64_t i = 0; i < saved.tensors()[id].shape.count(); ++i) sum += saved.value(id)[i];
  const auto check = strehl::testing::run_command("python3 " + std::string(STREHL_SOURCE_DIR) +
                                                  "/profiling/check_safetensors.py " + path + " --sum down.1.bn.running_mean");
  if (check.code == 127) {
    std::printf("  (no python3: the independent reader was not run)\n");
  } else {
    EXPECT_EQ(check.code, 0) << check.output;
    EXPECT_NE(check.output.find("valid safetensors, " + std::to_string(saved.tensors().size()) + " tensors"),
              std::string::npos) << check.output;
    const size_t at = check.output.find("sum down.1.bn.running_mean ");
    ASSERT_NE(at, std::string::npos) << check.output;
    EXPECT_NEAR(std::stod(check.output.substr(at + 27)), sum, 1e-6 * std::fabs(sum) + 1e-9) << check.output;
  }

  UNetConfig wider = config;
  wider.base_width = 8;
  ParameterSlab other;
  UNet wide(other, wider);
  other.allocate(*ctx);
  try {
    load_checkpoint(other, path);
    FAIL() << "a width-4 checkpoint loaded into a width-8 U-Net";
  } catch (const Error& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("'down.0.conv.weight'"), std::string::npos) << message;
    EXPECT_NE(message.find("(4 x 4 x 4 x 4)"), std::string::npos) << message;
    EXPECT_NE(message.find("(8 x 4 x 4 x 4)"), std::string::npos) << message;
  }
  std::remove(path.c_str());
}

}  // namespace
}  // namespace strehl::nn
