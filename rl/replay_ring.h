// The SAC replay buffer (SPEC.md section 5: 50k transitions, uniform sampling) as a ring in device
// memory, env-major: each of E independent agents (one per environment / seed) owns K slots of one
// float32 transition [state C x G x G | action G x G | reward G x G | next state C x G x G]
// (C = 10 channels, G = 40 px on the paper system). push() writes every env's transition at the same
// slot, pushes % K; sample() draws `batch` slots per env uniformly among the min(pushes, K) written,
// from Philox words keyed by (env seed, RandomStream::replay_sampling) at counter `step`, so CPU and
// GPU draw the same slots. Memory: 22 G^2 x 4 B = 141 KB a transition at G = 40, 7.0 GB per agent
// at K = 50k. The push count lives in a device counter, so push() and sample() with a device step
// counter can be captured in a CUDA graph; the host keeps its own count for size().
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "engine/core/buffer.h"
#include "rl/sac_state.h"

namespace strehl {

class ReplayRing {
 public:
  // One agent per seed (env e samples with seeds[e]); capacity K slots each; grid_px = G.
  ReplayRing(const Context& ctx, const std::vector<uint32_t>& seeds, int64_t capacity, int grid_px,
             int state_channels = kSacStateChannels);

  // One transition for every env (device, env-major): state, next_state E x C x G x G; action,
  // reward E x G x G.
  void push(const float* state, const float* action, const float* reward, const float* next_state);
  // `batch` uniform draws per env among the written slots, gathered into contiguous device outputs:
  // states, next_states E x batch x C x G x G; actions, rewards E x batch x G x G. Draw b of step s
  // uses word b % 4 of the Philox block (s, b / 4), whatever the batch size.
  void sample(int batch, uint64_t step, float* states, float* actions, float* rewards, float* next_states);
  // The same with the step read from a device counter (kernels/counter.h) when the kernels run.
  void sample(int batch, const uint64_t* step_on_device, float* states, float* actions, float* rewards,
              float* next_states);
  // Empties the ring (changed conditions): size 0, the next push writes slot 0. The data stays but is
  // never sampled again.
  void reset();
  // Env e's written slots, in slot order, as one float32 .npy of shape size() x transition_floats(),
  // streamed through the host in pieces (a full ring is 7 GB an agent on the paper system).
  void save_env(int e, const std::string& path) const;
  // The inverse, for every env at once: paths[e] holds env e's slots as save_env() wrote them after
  // `pushes` pushes; the ring then samples and pushes exactly as the saved one would. A file of
  // another shape (capacity, grid, an older push count) is refused, naming the file.
  void restore(const std::vector<std::string>& paths, int64_t pushes);

  int envs() const { return envs_; }
  int64_t capacity() const { return capacity_; }
  int64_t pushes() const { return pushes_; }                                    // since reset
  int64_t size() const { return pushes_ < capacity_ ? pushes_ : capacity_; }    // transitions per env
  int64_t state_floats() const { return state_floats_; }                        // C x G x G
  int64_t map_floats() const { return map_floats_; }                            // G x G
  int64_t transition_floats() const { return 2 * state_floats_ + 2 * map_floats_; }
  // The slots of the last sample(): envs x batch (device).
  const int64_t* sampled_slots() const { return slots_.data(); }

 private:
  void sample_with(int batch, uint64_t step, const uint64_t* step_on_device, float* states, float* actions,
                   float* rewards, float* next_states);
  const Context& ctx_;
  int envs_;
  int64_t capacity_, state_floats_, map_floats_;
  int64_t pushes_ = 0;
  Buffer<uint32_t> seeds_;
  Buffer<uint64_t> device_pushes_;  // 1
  Buffer<float> storage_;           // E x K x transition_floats
  Buffer<int64_t> slots_;           // E x batch, grown on demand
};

// The kernels (public: CUDA device lambdas need enclosing functions with external linkage).
struct ReplayLayout {
  int envs;
  int64_t capacity, state_floats, map_floats;
  int64_t transition() const { return 2 * state_floats + 2 * map_floats; }
};
void write_replay_slot(const Context& ctx, const ReplayLayout& layout, const uint64_t* pushes, const float* state,
                       const float* action, const float* reward, const float* next_state, float* storage);
// slots[e * batch + b]: uniform in [0, min(*pushes, capacity)) by Lemire's multiply-shift of one
// 32-bit word (bias below size / 2^32). The step is *step_on_device if given, else step.
void draw_replay_slots(const Context& ctx, const ReplayLayout& layout, const uint32_t* seeds, const uint64_t* pushes,
                       int batch, uint64_t step, const uint64_t* step_on_device, int64_t* slots);
void gather_replay_slots(const Context& ctx, const ReplayLayout& layout, const float* storage, const int64_t* slots,
                         int batch, float* states, float* actions, float* rewards, float* next_states);

}  // namespace strehl
