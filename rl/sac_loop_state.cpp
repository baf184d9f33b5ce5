// SacTraining::save_loop_state / load_loop_state: the arrays that carry the loop from one frame to
// the next (CarriedState) in one safetensors file, and the held-transition counts as float32
// scalars ("<set>.delayed_held": 0, 1 or 2).
#include "engine/core/error.h"
#include "nn/safetensors.h"
#include "rl/sac_training.h"

namespace strehl {
namespace {

const char* set_prefix(int set) { return set == 0 ? "agents." : "scratch."; }

}  // namespace

std::vector<CarriedState> SacTraining::carried_state() {
  std::vector<CarriedState> out = integrator_.carried_state();
  const std::array<Learners*, 2> sets = learner_sets();
  for (int set = 0; set < 2; ++set) {
    if (!sets[set]) continue;
    for (CarriedState& c : sets[set]->state.carried_state(set_prefix(set))) out.push_back(c);
    for (CarriedState& c : sets[set]->delayed.carried_state(set_prefix(set))) out.push_back(c);
  }
  return out;
}

void SacTraining::save_loop_state(const std::string& path) {
  std::vector<nn::NamedArray> arrays;
  for (const CarriedState& c : carried_state()) arrays.push_back({c.name, c.buffer->shape().dims, c.buffer->download()});
  const std::array<Learners*, 2> sets = learner_sets();
  for (int set = 0; set < 2; ++set)
    if (sets[set]) arrays.push_back({std::string(set_prefix(set)) + "delayed_held", {}, {float(sets[set]->delayed.held())}});
  nn::write_safetensors(path, arrays);
}

void SacTraining::load_loop_state(const std::string& path) {
  const nn::TensorsByName found(nn::read_safetensors(path), "loop state " + path);
  const std::string hint = "another system, delay or number of environments?";
  const std::vector<CarriedState> carried = carried_state();
  for (const CarriedState& c : carried) found.require(c.name, c.buffer->shape(), "this run", hint);
  const std::array<Learners*, 2> sets = learner_sets();
  int held[2] = {0, 0};
  for (int set = 0; set < 2; ++set) {
    if (!sets[set]) continue;
    const std::string name = std::string(set_prefix(set)) + "delayed_held";
    const float v = found.require(name, Shape{}, "this run", hint).data[0];
    STREHL_REQUIRE(v == 0.f || v == 1.f || v == 2.f, "loop state ", path, ": ", name, " = ", v, ", expected 0, 1 or 2");
    held[set] = int(v);
  }
  found.refuse_unknown(
      [&](const std::string& name) {
        bool known = name == "agents.delayed_held" || (scratch_ && name == "scratch.delayed_held");
        for (const CarriedState& c : carried) known = known || c.name == name;
        return known;
      },
      "this run (scratch agents in one run only?)");
  for (const CarriedState& c : carried) c.buffer->upload(found.at(c.name).data);
  for (int set = 0; set < 2; ++set)
    if (sets[set]) sets[set]->delayed.restore_held(held[set]);
}

}  // namespace strehl
