#include "rl/replay_ring.h"

#include <algorithm>

#include "engine/core/npy.h"
#include "kernels/counter.h"
#include "kernels/launch.h"
#include "kernels/random.h"

namespace strehl {

ReplayRing::ReplayRing(const Context& ctx, const std::vector<uint32_t>& seeds, int64_t capacity, int grid_px,
                       int state_channels)
    : ctx_(ctx),
      envs_(int(seeds.size())),
      capacity_(capacity),
      state_floats_(int64_t(state_channels) * grid_px * grid_px),
      map_floats_(int64_t(grid_px) * grid_px) {
  STREHL_REQUIRE(envs_ >= 1, "replay ring: no seeds, need one per environment");
  STREHL_REQUIRE(capacity >= 1 && capacity < (int64_t(1) << 31), "replay ring: capacity ", capacity,
                 " must be in [1, 2^31)");
  STREHL_REQUIRE(grid_px >= 1 && state_channels >= 1, "replay ring: grid ", grid_px, " px and ", state_channels,
                 " state channels must be >= 1");
  seeds_ = Buffer<uint32_t>::from_host(ctx, {envs_}, seeds);
  device_pushes_ = Buffer<uint64_t>::zeros(ctx, {1});
  storage_ = Buffer<float>(ctx, {envs_, capacity, transition_floats()});
}

void ReplayRing::push(const float* state, const float* action, const float* reward, const float* next_state) {
  const ReplayLayout layout{envs_, capacity_, state_floats_, map_floats_};
  write_replay_slot(ctx_, layout, device_pushes_.data(), state, action, reward, next_state, storage_.data());
  increment_counter(ctx_, device_pushes_.data());
  ++pushes_;
}

void ReplayRing::sample(int batch, uint64_t step, float* states, float* actions, float* rewards, float* next_states) {
  sample_with(batch, step, nullptr, states, actions, rewards, next_states);
}

void ReplayRing::sample(int batch, const uint64_t* step_on_device, float* states, float* actions, float* rewards,
                        float* next_states) {
  STREHL_REQUIRE(step_on_device, "replay ring: null step counter");
  sample_with(batch, 0, step_on_device, states, actions, rewards, next_states);
}

void ReplayRing::sample_with(int batch, uint64_t step, const uint64_t* step_on_device, float* states, float* actions,
                             float* rewards, float* next_states) {
  STREHL_REQUIRE(batch >= 1, "replay ring: batch ", batch, " must be >= 1");
  STREHL_REQUIRE(size() > 0, "replay ring: sample from an empty ring (push first)");
  if (slots_.empty() || slots_.size() < int64_t(envs_) * batch) slots_ = Buffer<int64_t>(ctx_, {envs_, batch});
  const ReplayLayout layout{envs_, capacity_, state_floats_, map_floats_};
  draw_replay_slots(ctx_, layout, seeds_.data(), device_pushes_.data(), batch, step, step_on_device, slots_.data());
  gather_replay_slots(ctx_, layout, storage_.data(), slots_.data(), batch, states, actions, rewards, next_states);
}

void ReplayRing::reset() {
  device_pushes_.fill_zero();
  pushes_ = 0;
}

namespace {
constexpr int64_t kReplayIoFloats = int64_t(8) << 20;  // 32 MB through the host at a time
}

void ReplayRing::save_env(int e, const std::string& path) const {
  STREHL_REQUIRE(e >= 0 && e < envs_, "replay ring: env ", e, " of ", envs_);
  const int64_t T = transition_floats(), total = size() * T;
  NpyFloatWriter out(path, {size(), T});
  std::vector<float> piece(size_t(std::min(total, kReplayIoFloats)));
  const float* env_slots = storage_.data() + int64_t(e) * capacity_ * T;
  for (int64_t done = 0; done < total;) {
    const int64_t n = std::min(total - done, kReplayIoFloats);
    ctx_.copy_to_host(piece.data(), env_slots + done, size_t(n) * sizeof(float));
    out.append(piece.data(), n);
    done += n;
  }
  out.close();
}

void ReplayRing::restore(const std::vector<std::string>& paths, int64_t pushes) {
  STREHL_REQUIRE(int(paths.size()) == envs_, "replay ring: ", paths.size(), " files for ", envs_, " envs");
  STREHL_REQUIRE(pushes >= 0, "replay ring: restoring ", pushes, " pushes");
  const int64_t T = transition_floats(), rows = std::min(pushes, capacity_), total = rows * T;
  std::vector<float> piece(size_t(std::min(total, kReplayIoFloats)));
  for (int e = 0; e < envs_; ++e) {
    NpyFloatReader in(paths[e]);
    const std::vector<int64_t> expected{rows, T};
    STREHL_REQUIRE(in.shape() == expected, "replay ring: ", paths[e], " holds ",
                   in.shape().size() == 2 ? std::to_string(in.shape()[0]) + " x " + std::to_string(in.shape()[1])
                                          : std::string("an array of another rank"),
                   " floats, expected ", rows, " transitions (", pushes, " pushes, capacity ", capacity_, ") x ", T,
                   " floats (another sac.replay, grid or state?)");
    float* env_slots = storage_.data() + int64_t(e) * capacity_ * T;
    for (int64_t done = 0; done < total;) {
      const int64_t n = std::min(total - done, kReplayIoFloats);
      in.read(piece.data(), n);
      ctx_.copy_to_device(env_slots + done, piece.data(), size_t(n) * sizeof(float));
      done += n;
    }
  }
  const uint64_t count = uint64_t(pushes);
  ctx_.copy_to_device(device_pushes_.data(), &count, sizeof(count));
  pushes_ = pushes;
}

// One thread per float of the E transitions: 141 KB per env at G = 40, written once.
void write_replay_slot(const Context& ctx, const ReplayLayout& layout, const uint64_t* pushes, const float* state,
                       const float* action, const float* reward, const float* next_state, float* storage) {
  const int64_t T = layout.transition(), S = layout.state_floats, M = layout.map_floats, K = layout.capacity;
  for_each(ctx, layout.envs * T, [=] STREHL_HD(int64_t i) {
    const int64_t e = i / T, j = i % T;
    const int64_t slot = int64_t(*pushes % uint64_t(K));
    float v;
    if (j < S)
      v = state[e * S + j];
    else if (j < S + M)
      v = action[e * M + (j - S)];
    else if (j < S + 2 * M)
      v = reward[e * M + (j - S - M)];
    else
      v = next_state[e * S + (j - S - 2 * M)];
    storage[(e * K + slot) * T + j] = v;
  });
}

void draw_replay_slots(const Context& ctx, const ReplayLayout& layout, const uint32_t* seeds, const uint64_t* pushes,
                       int batch, uint64_t step, const uint64_t* step_on_device, int64_t* slots) {
  const uint64_t K = uint64_t(layout.capacity);
  for_each(ctx, int64_t(layout.envs) * batch, [=] STREHL_HD(int64_t i) {
    const int64_t e = i / batch;
    const int b = int(i % batch);
    const uint64_t written = *pushes < K ? *pushes : K;
    const uint64_t counter = step_on_device ? *step_on_device : step;
    const RandomKey key{seeds[e], uint32_t(RandomStream::replay_sampling)};
    const uint32_t word = philox_words(key, counter, uint32_t(b / 4)).v[b % 4];
    slots[i] = int64_t((uint64_t(word) * written) >> 32);
  });
}

// One thread per gathered float: batch x 141 KB per env at G = 40 (36 MB for a batch of 256).
void gather_replay_slots(const Context& ctx, const ReplayLayout& layout, const float* storage, const int64_t* slots,
                         int batch, float* states, float* actions, float* rewards, float* next_states) {
  const int64_t T = layout.transition(), S = layout.state_floats, M = layout.map_floats, K = layout.capacity;
  for_each(ctx, int64_t(layout.envs) * batch * T, [=] STREHL_HD(int64_t i) {
    const int64_t row = i / T, j = i % T;  // row = e * batch + b
    const int64_t e = row / batch;
    const float v = storage[(e * K + slots[row]) * T + j];
    if (j < S)
      states[row * S + j] = v;
    else if (j < S + M)
      actions[row * M + (j - S)] = v;
    else if (j < S + 2 * M)
      rewards[row * M + (j - S - M)] = v;
    else
      next_states[row * S + (j - S - 2 * M)] = v;
  });
}

}  // namespace strehl
