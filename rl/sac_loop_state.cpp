// SacTraining::save_loop_state / load_loop_state: the arrays that carry the loop from one frame to
// the next (CarriedState), downloaded into one safetensors file, and the held-transition counts as
// float32 scalars ("<set>.delayed_held": 0, 1 or 2).
#include <map>

#include "engine/core/error.h"
#include "nn/safetensors.h"
#include "rl/sac_training.h"

namespace strehl {
namespace {

const char* set_prefix(int set) { return set == 0 ? "agents." : "scratch."; }

}  // namespace

std::vector<CarriedState> SacTraining::carried_state() {
  std::vector<CarriedState> out = integrator_.carried_state();
  Learners* const sets[] = {learners_.get(), scratch_.get()};
  for (int set = 0; set < 2; ++set) {
    if (!sets[set]) continue;
    for (CarriedState& c : sets[set]->state.carried_state(set_prefix(set))) out.push_back(c);
    for (CarriedState& c : sets[set]->delayed.carried_state(set_prefix(set))) out.push_back(c);
  }
  return out;
}

void SacTraining::save_loop_state(const std::string& path) {
  const Context& ctx = env_.context();
  std::vector<nn::NamedArray> arrays;
  for (const CarriedState& c : carried_state()) {
    nn::NamedArray a{c.name, c.shape, std::vector<float>(size_t(Shape(c.shape).count()))};
    ctx.copy_to_host(a.data.data(), c.data, a.data.size() * sizeof(float));
    arrays.push_back(std::move(a));
  }
  Learners* const sets[] = {learners_.get(), scratch_.get()};
  for (int set = 0; set < 2; ++set)
    if (sets[set]) arrays.push_back({std::string(set_prefix(set)) + "delayed_held", {}, {float(sets[set]->delayed.held())}});
  nn::write_safetensors(path, arrays);
}

void SacTraining::load_loop_state(const std::string& path) {
  std::map<std::string, nn::NamedArray> found;
  for (nn::NamedArray& a : nn::read_safetensors(path)) found[a.name] = std::move(a);
  auto require = [&](const std::string& name, const Shape& shape) -> const nn::NamedArray& {
    auto it = found.find(name);
    STREHL_REQUIRE(it != found.end(), "loop state ", path, " has no tensor '", name, "' (shape ", shape.str(),
                   "): a run with other agents, baselines or scratch agents?");
    const Shape stored(it->second.shape);
    STREHL_REQUIRE(stored == shape, "loop state ", path, ": tensor '", name, "' has shape ", stored.str(),
                   " but this run's is ", shape.str(), " (another system, delay or number of environments?)");
    return it->second;
  };
  const std::vector<CarriedState> carried = carried_state();
  for (const CarriedState& c : carried) require(c.name, Shape(c.shape));
  Learners* const sets[] = {learners_.get(), scratch_.get()};
  int held[2] = {0, 0};
  for (int set = 0; set < 2; ++set) {
    if (!sets[set]) continue;
    const std::string name = std::string(set_prefix(set)) + "delayed_held";
    const float v = require(name, Shape{}).data[0];
    STREHL_REQUIRE(v == 0.f || v == 1.f || v == 2.f, "loop state ", path, ": ", name, " = ", v, ", expected 0, 1 or 2");
    held[set] = int(v);
  }
  STREHL_REQUIRE(found.size() == carried.size() + (scratch_ ? 2 : 1), "loop state ", path, " holds ", found.size(),
                 " tensors, this run carries ", carried.size() + (scratch_ ? 2 : 1), " (scratch agents in one only?)");
  const Context& ctx = env_.context();
  for (const CarriedState& c : carried) {
    const nn::NamedArray& a = found.at(c.name);
    ctx.copy_to_device(c.data, a.data.data(), a.data.size() * sizeof(float));
  }
  for (int set = 0; set < 2; ++set)
    if (sets[set]) sets[set]->delayed.restore_held(held[set]);
}

}  // namespace strehl
