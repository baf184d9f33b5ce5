// All tensors of one model in one allocation (the llm.c layout): trainable values, their gradients and
// the two Adam moments are four contiguous fields of equal length, followed by the non-trained state
// (batch-norm running statistics). Layers register tensors while the model is built and keep only
// their offsets; allocate() then makes the slab, so that Adam is one launch and a checkpoint one write.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "engine/core/buffer.h"

namespace strehl::nn {

struct Initialiser {
  enum class Kind { zeros, constant, normal, xavier_uniform };
  Kind kind = Kind::zeros;
  float a = 0.f;  // constant: the value; normal: the mean; xavier_uniform: the gain
  float b = 0.f;  // normal: the standard deviation
  static Initialiser zeros() { return {Kind::zeros, 0.f, 0.f}; }
  static Initialiser constant(float value) { return {Kind::constant, value, 0.f}; }
  static Initialiser normal(float mean, float std) { return {Kind::normal, mean, std}; }
  static Initialiser xavier_uniform(float gain = 1.f) { return {Kind::xavier_uniform, gain, 0.f}; }
};

// A registered tensor: where it lives in its field and what it is called in a checkpoint.
struct SlabTensor {
  std::string name;  // PyTorch state_dict key, e.g. "down.1.conv.weight"
  Shape shape;
  Initialiser init;
  bool trainable = true;  // false: running statistics (no gradient, no Adam)
  int64_t offset = 0;     // into the trainable field or the state field
};

// Doubles, as PyTorch's Python floats: the scalars the update kernel uses (1 - beta2, lr / (1 - beta1^t))
// are then rounded to float once, as PyTorch does.
struct AdamConfig {
  double learning_rate = 1e-3;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double epsilon = 1e-8;
  double weight_decay = 0.0;  // PyTorch Adam's L2 term (added to the gradient), off by default
};

class ParameterSlab {
 public:
  // Registration, before allocate(). The returned id is stable; names must be unique.
  int add_parameter(const std::string& name, Shape shape, Initialiser init);
  int add_state(const std::string& name, Shape shape, Initialiser init);

  // One allocation on ctx's device; every field zeroed, then initialise(seed) fills the values.
  void allocate(const Context& ctx);
  bool allocated() const { return !storage_.empty(); }
  // Deterministic in (seed, tensor offset, element): the CPU and the GPU draw the same numbers.
  void initialise(uint32_t seed);

  float* value(int id);
  float* grad(int id);  // trainable tensors only
  const SlabTensor& tensor(int id) const { return tensors_.at(id); }
  const std::vector<SlabTensor>& tensors() const { return tensors_; }
  int find(const std::string& name) const;  // -1 when absent

  int64_t parameter_count() const { return parameter_count_; }
  int64_t state_count() const { return state_count_; }
  float* values() { return field(0); }
  float* grads() { return field(1); }
  float* adam_m() { return field(2); }
  float* adam_v() { return field(3); }
  float* states() { return field(4); }
  const Context& context() const { return storage_.context(); }

  void zero_grad();
  // One Adam step over every trainable value (PyTorch's rule); `step` counts from 1.
  void adam_step(const AdamConfig& config, int64_t step);
  // The same with the step count kept on the device and advanced by the step itself, so that a CUDA
  // graph replays it unchanged (the SAC update). The count starts at 0; set_adam_step() sets it (a
  // loaded checkpoint's count, or 0 on a reset).
  void adam_step(const AdamConfig& config);
  void set_adam_step(int64_t step);

 private:
  float* field(int index);
  int add(const std::string& name, Shape shape, Initialiser init, bool trainable);
  std::vector<SlabTensor> tensors_;
  int64_t parameter_count_ = 0, state_count_ = 0;
  Buffer<float> storage_;
  Buffer<int64_t> device_step_;   // adam_step(config)'s count
  Buffer<float> device_scalars_;  // its step's scalars (AdamScalars), written on the device
};

}  // namespace strehl::nn
