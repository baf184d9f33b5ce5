// SacAgent::save / load: every network, log_alpha, the Adam moments and the counters in one
// safetensors file (nn/safetensors.h; nn/checkpoint.h writes one slab per file). Keys: the authors'
// state_dict names under policy., critic., critic_target. (mask_valid_actuators included, so a
// file of another grid is refused by shape), log_alpha, {policy,critic,alpha}_optim.exp_avg.<name>
// and .exp_avg_sq.<name>, the optimisers' step counts and noise_step as float32 scalars (as torch
// keeps Adam's step), exact below 2^24.
#include <vector>

#include "nn/safetensors.h"
#include "rl/sac_agent.h"

namespace strehl {
namespace {

constexpr double kExactInFloat = 16777216.0;  // 2^24

struct Entry {
  std::string name;
  Shape shape;
  float* device;
  bool is_mask;
};

void add_values(std::vector<Entry>& out, nn::ParameterSlab& slab, const std::string& prefix) {
  for (int id = 0; id < int(slab.tensors().size()); ++id) {
    const nn::SlabTensor& t = slab.tensor(id);
    out.push_back({prefix + t.name, t.shape, slab.value(id), t.name == "mask_valid_actuators"});
  }
}

void add_moments(std::vector<Entry>& out, nn::ParameterSlab& slab, const std::string& optimiser) {
  for (const nn::SlabTensor& t : slab.tensors()) {
    if (!t.trainable) continue;
    out.push_back({optimiser + ".exp_avg." + t.name, t.shape, slab.adam_m() + t.offset, false});
    out.push_back({optimiser + ".exp_avg_sq." + t.name, t.shape, slab.adam_v() + t.offset, false});
  }
}

std::vector<Entry> entries_of(SacAgent& agent) {
  std::vector<Entry> out;
  add_values(out, agent.policy_slab(), "policy.");
  add_values(out, agent.critic_slab(), "critic.");
  add_values(out, agent.target_slab(), "critic_target.");
  add_values(out, agent.alpha_slab(), "");
  add_moments(out, agent.policy_slab(), "policy_optim");
  add_moments(out, agent.critic_slab(), "critic_optim");
  add_moments(out, agent.alpha_slab(), "alpha_optim");
  return out;
}

}  // namespace

void SacAgent::save(const std::string& path) {
  std::vector<nn::NamedArray> arrays;
  for (const Entry& e : entries_of(*this)) {
    nn::NamedArray a{e.name, e.shape.dims, std::vector<float>(size_t(e.shape.count()))};
    ctx_.copy_to_host(a.data.data(), e.device, a.data.size() * sizeof(float));
    arrays.push_back(std::move(a));
  }
  const std::pair<const char*, double> counters[] = {{"policy_optim.step", double(actor_steps_)},
                                                     {"critic_optim.step", double(critic_steps_)},
                                                     {"alpha_optim.step", double(alpha_steps_)},
                                                     {"noise_step", double(read_noise_step())}};
  for (const auto& [name, value] : counters) {
    STREHL_REQUIRE(value < kExactInFloat, "SAC checkpoint ", path, ": ", name, " = ", value,
                   " is past 2^24, which a float32 scalar cannot hold exactly");
    arrays.push_back({name, {}, {float(value)}});
  }
  nn::write_safetensors(path, arrays);
}

void SacAgent::load(const std::string& path) {
  const nn::TensorsByName found(nn::read_safetensors(path), "SAC checkpoint " + path);
  const std::vector<Entry> entries = entries_of(*this);
  const char* counters[] = {"policy_optim.step", "critic_optim.step", "alpha_optim.step", "noise_step"};
  // Check everything before writing anything, so that a refused file leaves the agent as it was.
  auto require = [&](const std::string& name, const Shape& shape) -> const nn::NamedArray& {
    return found.require(name, shape, "this agent", "another grid or network width?");
  };
  for (const Entry& e : entries) {
    const nn::NamedArray& a = require(e.name, e.shape);
    if (!e.is_mask) continue;
    std::vector<float> mine(a.data.size());
    ctx_.copy_to_host(mine.data(), e.device, mine.size() * sizeof(float));
    STREHL_REQUIRE(mine == a.data, "SAC checkpoint ", path, ": tensor '", e.name,
                   "' holds another actuator mask than this agent's");
  }
  double counter_values[4];
  for (int k = 0; k < 4; ++k) {
    const double v = require(counters[k], Shape{}).data[0];
    STREHL_REQUIRE(v >= 0 && v == double(int64_t(v)), "SAC checkpoint ", path, ": ", counters[k], " = ", v,
                   " is not a count");
    counter_values[k] = v;
  }
  found.refuse_unknown(
      [&](const std::string& name) {
        bool known = false;
        for (const Entry& e : entries) known = known || e.name == name;
        for (const char* c : counters) known = known || name == c;
        return known;
      },
      "this agent");
  for (const Entry& e : entries) {
    const nn::NamedArray& a = found.at(e.name);
    ctx_.copy_to_device(e.device, a.data.data(), a.data.size() * sizeof(float));
  }
  actor_steps_ = int64_t(counter_values[0]);
  critic_steps_ = int64_t(counter_values[1]);
  alpha_steps_ = int64_t(counter_values[2]);
  sync_adam_steps();
  const uint64_t noise_step = uint64_t(counter_values[3]);
  ctx_.copy_to_device(noise_step_.data(), &noise_step, sizeof(noise_step));
  log_prob_batch_ = 0;
}

}  // namespace strehl
