// The SAC replay ring and the delayed assignment: sizes and wrap-around, samples drawn only from
// written slots, covering all of them about uniformly, keyed by step / env / seed, reset, every
// gathered float from the sampled slot's transition; (s_{k-2}, a_{k-2}, r_k, s_k) stored at frame
// k; and GPU against CPU, slot for slot and bit for bit (skips without a GPU).
#include <cmath>
#include <set>

#include "engine/core/error.h"
#include "engine/core/npy.h"
#include "kernels/random.h"
#include "rl/delayed_transition.h"
#include "rl/replay_ring.h"
#include "tests/rl_inputs.h"
#include "tests/test_support.h"

namespace strehl {
namespace {

using testing::download;

constexpr int kPx = 4;  // a 4 x 4 grid: 160 state floats, 16 per map

// Float j of field f (0 state, 1 action, 2 reward; a next state is a state) of transition t of env
// e: exact in float, and decodable from j = 0.
float code(int e, int t, int f, int64_t j) { return float(e * 10000 + t * 10 + f) + float(j % 7) * 0.125f; }
int transition_of(float v, int e, int f) { return int(std::lround((v - float(e * 10000 + f)) / 10.f)); }

struct Fields {
  Buffer<float> state, action, reward;
};
// Transition t of every env, field by field (envs x field size), on ctx.
Fields frame_fields(const Context& ctx, int envs, int t) {
  const int64_t S = kSacStateChannels * kPx * kPx, M = kPx * kPx;
  std::vector<float> s(size_t(envs * S)), a(size_t(envs * M)), r(size_t(envs * M));
  for (int e = 0; e < envs; ++e) {
    for (int64_t j = 0; j < S; ++j) s[e * S + j] = code(e, t, 0, j);
    for (int64_t j = 0; j < M; ++j) {
      a[e * M + j] = code(e, t, 1, j);
      r[e * M + j] = code(e, t, 2, j);
    }
  }
  return {Buffer<float>::from_host(ctx, {envs, S}, s), Buffer<float>::from_host(ctx, {envs, M}, a),
          Buffer<float>::from_host(ctx, {envs, M}, r)};
}

// Pushes transition t (next state: the state of t + 1) and records which t each slot holds.
void push(const Context& ctx, ReplayRing& ring, int t, std::vector<int>& slot_holds) {
  Fields now = frame_fields(ctx, ring.envs(), t), next = frame_fields(ctx, ring.envs(), t + 1);
  ring.push(now.state.data(), now.action.data(), now.reward.data(), next.state.data());
  slot_holds[t % ring.capacity()] = t;
}

struct Sample {
  std::vector<float> states, actions, rewards, next_states;
  std::vector<int64_t> slots;
};

Sample sample(const Context& ctx, ReplayRing& ring, int batch, uint64_t step, const uint64_t* step_on_device = nullptr) {
  const int envs = ring.envs();
  Buffer<float> s(ctx, {envs, batch, ring.state_floats()}), a(ctx, {envs, batch, ring.map_floats()}),
      r(ctx, {envs, batch, ring.map_floats()}), n(ctx, {envs, batch, ring.state_floats()});
  if (step_on_device)
    ring.sample(batch, step_on_device, s.data(), a.data(), r.data(), n.data());
  else
    ring.sample(batch, step, s.data(), a.data(), r.data(), n.data());
  return {s.download(), a.download(), r.download(), n.download(),
          download(ctx, ring.sampled_slots(), size_t(envs) * batch)};
}

// Every gathered float is the code of the transition its slot holds (pushed by push() above).
void expect_gathered_from_slots(const Sample& got, int envs, int batch, const std::vector<int>& slot_holds) {
  const int64_t S = kSacStateChannels * kPx * kPx, M = kPx * kPx;
  int wrong = 0;
  for (int e = 0; e < envs; ++e)
    for (int b = 0; b < batch; ++b) {
      const int64_t row = int64_t(e) * batch + b;
      const int t = slot_holds.at(size_t(got.slots[row]));
      ASSERT_GE(t, 0) << "env " << e << " draw " << b << " took unwritten slot " << got.slots[row];
      for (int64_t j = 0; j < S; ++j) {
        wrong += got.states[row * S + j] != code(e, t, 0, j);
        wrong += got.next_states[row * S + j] != code(e, t + 1, 0, j);
      }
      for (int64_t j = 0; j < M; ++j) {
        wrong += got.actions[row * M + j] != code(e, t, 1, j);
        wrong += got.rewards[row * M + j] != code(e, t, 2, j);
      }
    }
  EXPECT_EQ(wrong, 0);
}

TEST(ReplayRing, SizeCountsPushesAndWrapsAtCapacity) {
  auto ctx = testing::cpu_context();
  const int envs = 2, batch = 64;
  ReplayRing ring(*ctx, consecutive_seeds(5, envs), 3, kPx);
  EXPECT_EQ(ring.size(), 0);
  EXPECT_EQ(ring.transition_floats(), 2 * 160 + 2 * 16);
  std::vector<int> slot_holds(3, -1);
  for (int t = 0; t < 5; ++t) {
    push(*ctx, ring, t, slot_holds);
    EXPECT_EQ(ring.pushes(), t + 1);
    EXPECT_EQ(ring.size(), std::min(t + 1, 3));
  }
  // Slots 0, 1, 2 hold transitions 3, 4, 2: the two oldest were overwritten.
  EXPECT_EQ(slot_holds, (std::vector<int>{3, 4, 2}));
  const Sample got = sample(*ctx, ring, batch, 0);
  expect_gathered_from_slots(got, envs, batch, slot_holds);
  std::set<int64_t> seen(got.slots.begin(), got.slots.end());
  EXPECT_EQ(seen, (std::set<int64_t>{0, 1, 2}));
}

// A ring saved after wrapping (7 pushes into 5 slots) on `saving` and restored into a new one on
// `restoring` samples the same draws and, pushed on, overwrites the same slot as the original; a
// file of another shape (the capacity or an older push count) is refused, naming the file.
void expect_save_and_restore_continue_the_ring(const Context& saving, const Context& restoring, const std::string& name) {
  const int envs = 2, batch = 16;
  const std::string dir = ::testing::TempDir();
  ReplayRing ring(saving, consecutive_seeds(3, envs), 5, kPx);
  std::vector<int> slot_holds(5, -1);
  for (int t = 0; t < 7; ++t) push(saving, ring, t, slot_holds);
  std::vector<std::string> paths;
  for (int e = 0; e < envs; ++e) {
    paths.push_back(dir + "/" + name + "_replay_" + std::to_string(e) + ".npy");
    ring.save_env(e, paths[e]);
  }
  const NpyArray saved = read_npy(paths[1]);
  EXPECT_EQ(saved.shape, (std::vector<int64_t>{5, ring.transition_floats()}));
  EXPECT_EQ(saved.data[0], code(1, 5, 0, 0));  // slot 0 holds transition 5 after the wrap

  ReplayRing restored(restoring, consecutive_seeds(3, envs), 5, kPx);
  restored.restore(paths, ring.pushes());
  EXPECT_EQ(restored.pushes(), 7);
  EXPECT_EQ(restored.size(), 5);
  auto same_draws = [&](uint64_t step) {
    const Sample a = sample(saving, ring, batch, step), b = sample(restoring, restored, batch, step);
    EXPECT_EQ(a.slots, b.slots) << "step " << step;
    EXPECT_EQ(a.states, b.states) << "step " << step;
    EXPECT_EQ(a.next_states, b.next_states) << "step " << step;
    EXPECT_EQ(a.actions, b.actions) << "step " << step;
    EXPECT_EQ(a.rewards, b.rewards) << "step " << step;
  };
  same_draws(11);
  std::vector<int> ignored(5, -1);
  push(saving, ring, 7, slot_holds);  // both write slot 2
  push(restoring, restored, 7, ignored);
  same_draws(12);
  expect_gathered_from_slots(sample(restoring, restored, batch, 13), envs, batch, slot_holds);

  ReplayRing larger(restoring, consecutive_seeds(3, envs), 6, kPx);
  try {
    larger.restore(paths, 7);  // 6 rows expected, the files hold 5
    ADD_FAILURE() << "a file of another shape was restored";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(paths[0]), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("expected 6 transitions"), std::string::npos) << e.what();
  }
}

TEST(ReplayRing, SaveAndRestoreContinueTheRingExactly) {
  auto ctx = testing::cpu_context();
  expect_save_and_restore_continue_the_ring(*ctx, *ctx, "cpu");
}

TEST(ReplayRing, SamplesOnlyWrittenSlotsAndCoversThemEvenly) {
  auto ctx = testing::cpu_context();
  const int envs = 2, batch = 30;
  ReplayRing ring(*ctx, consecutive_seeds(9, envs), 10, kPx);
  std::vector<int> slot_holds(10, -1);
  for (int t = 0; t < 3; ++t) push(*ctx, ring, t, slot_holds);
  // 3 of 10 written: 50 steps x 30 draws = 1500 per env, ~500 per slot (binomial sd 18).
  std::vector<std::vector<int>> count(envs, std::vector<int>(10, 0));
  for (uint64_t step = 0; step < 50; ++step) {
    const Sample got = sample(*ctx, ring, batch, step);
    if (step == 0) expect_gathered_from_slots(got, envs, batch, slot_holds);
    for (int e = 0; e < envs; ++e)
      for (int b = 0; b < batch; ++b) ++count[e][got.slots[e * batch + b]];
  }
  for (int e = 0; e < envs; ++e)
    for (int s = 0; s < 10; ++s) {
      if (s < 3)
        EXPECT_TRUE(count[e][s] > 420 && count[e][s] < 580) << "env " << e << " slot " << s << ": " << count[e][s];
      else
        EXPECT_EQ(count[e][s], 0) << "env " << e << " slot " << s;
    }
  // Wrapped (12 pushes): all 10 slots, 2000 draws per env, ~200 each (sd 13).
  for (int t = 3; t < 12; ++t) push(*ctx, ring, t, slot_holds);
  ASSERT_EQ(ring.size(), 10);
  for (auto& c : count) std::fill(c.begin(), c.end(), 0);
  for (uint64_t step = 100; step < 200; ++step) {
    const Sample got = sample(*ctx, ring, 20, step);
    if (step == 100) expect_gathered_from_slots(got, envs, 20, slot_holds);
    for (int e = 0; e < envs; ++e)
      for (int b = 0; b < 20; ++b) ++count[e][got.slots[e * 20 + b]];
  }
  for (int e = 0; e < envs; ++e)
    for (int s = 0; s < 10; ++s)
      EXPECT_TRUE(count[e][s] > 140 && count[e][s] < 260) << "env " << e << " slot " << s << ": " << count[e][s];
}

TEST(ReplayRing, DrawsAreKeyedByStepEnvAndSeed) {
  auto ctx = testing::cpu_context();
  const int envs = 2;
  ReplayRing ring(*ctx, {7, 8}, 1000, kPx), other(*ctx, {17, 18}, 1000, kPx);
  std::vector<int> holds(1000, -1), other_holds(1000, -1);
  for (int t = 0; t < 1000; ++t) {
    push(*ctx, ring, t, holds);
    push(*ctx, other, t, other_holds);
  }
  const auto a = sample(*ctx, ring, 32, 4).slots, again = sample(*ctx, ring, 32, 4).slots;
  const auto next = sample(*ctx, ring, 32, 5).slots, small = sample(*ctx, ring, 8, 4).slots;
  EXPECT_EQ(a, again);
  EXPECT_NE(a, next);
  EXPECT_NE(std::vector<int64_t>(a.begin(), a.begin() + 32), std::vector<int64_t>(a.begin() + 32, a.end()));
  // Draw b of a step does not depend on the batch size.
  for (int e = 0; e < envs; ++e)
    for (int b = 0; b < 8; ++b) EXPECT_EQ(small[e * 8 + b], a[e * 32 + b]) << "env " << e << " draw " << b;
  // Other seeds, other draws.
  EXPECT_NE(sample(*ctx, other, 32, 4).slots, a);
}

TEST(ReplayRing, DeviceStepCounterDrawsLikeTheHostStep) {
  auto ctx = testing::cpu_context();
  ReplayRing ring(*ctx, consecutive_seeds(1, 2), 50, kPx);
  std::vector<int> holds(50, -1);
  for (int t = 0; t < 20; ++t) push(*ctx, ring, t, holds);
  auto counter = Buffer<uint64_t>::from_host(*ctx, {1}, {123});
  const Sample on_device = sample(*ctx, ring, 16, 0, counter.data());
  EXPECT_EQ(on_device.slots, sample(*ctx, ring, 16, 123).slots);
  expect_gathered_from_slots(on_device, 2, 16, holds);
}

TEST(ReplayRing, ResetEmptiesTheRing) {
  auto ctx = testing::cpu_context();
  ReplayRing ring(*ctx, consecutive_seeds(3, 2), 3, kPx);
  std::vector<int> holds(3, -1);
  for (int t = 0; t < 4; ++t) push(*ctx, ring, t, holds);
  ring.reset();
  EXPECT_EQ(ring.size(), 0);
  EXPECT_EQ(ring.pushes(), 0);
  EXPECT_THROW(sample(*ctx, ring, 4, 0), Error);
  std::fill(holds.begin(), holds.end(), -1);
  push(*ctx, ring, 30, holds);  // written at slot 0 (30 % 3 == 0), the only one sampled
  EXPECT_EQ(ring.size(), 1);
  const Sample got = sample(*ctx, ring, 16, 2);
  for (int64_t s : got.slots) EXPECT_EQ(s, 0);
  expect_gathered_from_slots(got, 2, 16, holds);
}

TEST(ReplayRing, RejectsBadArguments) {
  auto ctx = testing::cpu_context();
  EXPECT_THROW(ReplayRing(*ctx, {1}, 0, kPx), Error);
  EXPECT_THROW(ReplayRing(*ctx, {}, 10, kPx), Error);
  ReplayRing ring(*ctx, {1}, 4, kPx);
  EXPECT_THROW(sample(*ctx, ring, 4, 0), Error);  // empty
  std::vector<int> holds(4, -1);
  push(*ctx, ring, 0, holds);
  EXPECT_THROW(sample(*ctx, ring, 0, 0), Error);
}

// On the GPU, and across devices: a ring saved on the GPU goes on on the CPU, draw for draw.
TEST(ReplayRingParity, GpuSaveAndRestoreContinueTheRing) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  expect_save_and_restore_continue_the_ring(*gpu, *gpu, "gpu");
  expect_save_and_restore_continue_the_ring(*gpu, *cpu, "gpu_to_cpu");
}

TEST(ReplayRingParity, GpuMatchesCpu) {
  STREHL_GPU_OR_SKIP(gpu);
  auto cpu = testing::cpu_context();
  const int envs = 3, px = 5, K = 4, batch = 16;
  const int64_t S = kSacStateChannels * px * px, M = px * px;
  Sample results[2];
  int i = 0;
  for (const Context* ctx : {cpu.get(), gpu.get()}) {
    ReplayRing ring(*ctx, consecutive_seeds(21, envs), K, px);
    for (int t = 0; t < 6; ++t) {
      auto s = Buffer<float>::from_host(*ctx, {envs, S}, testing::random_volts(size_t(envs * S), 100 + t, 1.f));
      auto a = Buffer<float>::from_host(*ctx, {envs, M}, testing::random_volts(size_t(envs * M), 200 + t, 1.f));
      auto r = Buffer<float>::from_host(*ctx, {envs, M}, testing::random_volts(size_t(envs * M), 300 + t, 1.f));
      auto n = Buffer<float>::from_host(*ctx, {envs, S}, testing::random_volts(size_t(envs * S), 400 + t, 1.f));
      ring.push(s.data(), a.data(), r.data(), n.data());
    }
    Buffer<float> s(*ctx, {envs, batch, S}), a(*ctx, {envs, batch, M}), r(*ctx, {envs, batch, M}),
        n(*ctx, {envs, batch, S});
    ring.sample(batch, uint64_t(9), s.data(), a.data(), r.data(), n.data());
    results[i++] = {s.download(), a.download(), r.download(), n.download(),
                    download(*ctx, ring.sampled_slots(), size_t(envs) * batch)};
  }
  EXPECT_EQ(results[1].slots, results[0].slots);
  EXPECT_EQ(results[1].states, results[0].states);
  EXPECT_EQ(results[1].actions, results[0].actions);
  EXPECT_EQ(results[1].rewards, results[0].rewards);
  EXPECT_EQ(results[1].next_states, results[0].next_states);
}

TEST(RlDelayedTransition, StoresStateAndActionOfTwoFramesBefore) {
  auto ctx = testing::cpu_context();
  const int envs = 2, batch = 64;
  ReplayRing ring(*ctx, consecutive_seeds(4, envs), 16, kPx);
  DelayedTransition delayed(*ctx, envs, kPx);
  for (int k = 0; k < 7; ++k) {
    Fields f = frame_fields(*ctx, envs, k);  // s_k, a_k, r_k
    EXPECT_EQ(delayed.step(ring, f.state.data(), f.action.data(), f.reward.data()), k >= 2) << "frame " << k;
    EXPECT_EQ(ring.size(), std::max(0, k - 1)) << "frame " << k;
    EXPECT_EQ(delayed.held(), std::min(k + 1, 2));
  }
  // Held now: frames 5 and 6.
  EXPECT_EQ(download(*ctx, delayed.held_state(0), 1)[0], code(0, 5, 0, 0));
  EXPECT_EQ(download(*ctx, delayed.held_action(1), 1)[0], code(0, 6, 1, 0));
  const Sample got = sample(*ctx, ring, batch, 0);
  const int64_t S = ring.state_floats(), M = ring.map_floats();
  std::set<int> actions_seen;
  for (int e = 0; e < envs; ++e)
    for (int b = 0; b < batch; ++b) {
      const int64_t row = int64_t(e) * batch + b;
      const int state = transition_of(got.states[row * S], e, 0), action = transition_of(got.actions[row * M], e, 1);
      const int reward = transition_of(got.rewards[row * M], e, 2), next = transition_of(got.next_states[row * S], e, 0);
      EXPECT_EQ(action, state);
      EXPECT_EQ(reward, state + 2);
      EXPECT_EQ(next, state + 2);
      actions_seen.insert(action);
    }
  EXPECT_EQ(actions_seen, (std::set<int>{0, 1, 2, 3, 4}));  // pushed at frames 2 .. 6
}

TEST(RlDelayedTransition, ResetWaitsTwoFramesAgainAndShapesMustMatch) {
  auto ctx = testing::cpu_context();
  ReplayRing ring(*ctx, consecutive_seeds(4, 1), 8, kPx), wrong(*ctx, consecutive_seeds(4, 2), 8, kPx);
  DelayedTransition delayed(*ctx, 1, kPx);
  for (int k = 0; k < 3; ++k) {
    Fields f = frame_fields(*ctx, 1, k);
    delayed.step(ring, f.state.data(), f.action.data(), f.reward.data());
  }
  ASSERT_EQ(ring.size(), 1);
  delayed.reset();
  for (int k = 10; k < 13; ++k) {
    Fields f = frame_fields(*ctx, 1, k);
    EXPECT_EQ(delayed.step(ring, f.state.data(), f.action.data(), f.reward.data()), k == 12);
  }
  EXPECT_EQ(ring.size(), 2);
  const Sample got = sample(*ctx, ring, 32, 1);
  std::set<int> states;
  for (int b = 0; b < 32; ++b) states.insert(transition_of(got.states[b * ring.state_floats()], 0, 0));
  EXPECT_EQ(states, (std::set<int>{0, 10}));  // nothing spans the reset
  Fields f = frame_fields(*ctx, 1, 0);
  EXPECT_THROW(delayed.step(wrong, f.state.data(), f.action.data(), f.reward.data()), Error);
}

}  // namespace
}  // namespace strehl
