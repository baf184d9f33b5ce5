#include "rl/replay_checkpoint.h"

#include <filesystem>
#include <vector>

#include <yaml-cpp/yaml.h>

#include "engine/core/atomic_write.h"
#include "engine/core/error.h"
#include "engine/core/json_writer.h"

namespace strehl {
namespace {

std::vector<std::string> ring_files(const std::string& dir, const char* prefix, int agents) {
  std::vector<std::string> paths;
  for (int a = 0; a < agents; ++a) paths.push_back(dir + "/" + prefix + std::to_string(a) + ".npy");
  return paths;
}

// Each env's file written atomically: a cut mid-write leaves no file that looks whole.
int64_t save_ring(const ReplayRing& ring, const std::vector<std::string>& paths) {
  for (int e = 0; e < ring.envs(); ++e)
    write_atomically(paths[e], [&](const std::string& tmp) { ring.save_env(e, tmp); });
  return int64_t(ring.envs()) * ring.size() * ring.transition_floats() * int64_t(sizeof(float));
}

}  // namespace

int64_t save_replay_checkpoint(SacTraining& training, const std::string& checkpoints, int64_t frame) {
  const std::string json = checkpoints + "/replay.json";
  std::filesystem::remove(json);  // the rings below are no longer the ones a stale replay.json names
  ReplayRing& ring = training.replay();
  int64_t bytes = save_ring(ring, ring_files(checkpoints, "replay_", ring.envs()));
  JsonObject info;
  info.set("frame", (long long)frame)
      .set("pushes", (long long)ring.pushes())
      .set("capacity", (long long)ring.capacity())
      .set("transition_floats", (long long)ring.transition_floats());
  if (ReplayRing* scratch = training.scratch_replay()) {
    bytes += save_ring(*scratch, ring_files(checkpoints, "scratch_replay_", scratch->envs()));
    info.set("scratch_pushes", (long long)scratch->pushes());
  }
  write_atomically(json, [&](const std::string& tmp) { info.save(tmp); });
  return bytes;
}

std::string restore_replay_checkpoint(SacTraining& training, const std::string& checkpoints, int64_t frame) {
  const std::string json = checkpoints + "/replay.json";
  if (!std::filesystem::exists(json))
    return "the replay rings start empty (no " + json + ": run with --save-replay to keep them)";
  YAML::Node info;
  try {
    info = YAML::LoadFile(json);
  } catch (const YAML::Exception& e) {
    fail("--resume: cannot read ", json, " (", e.what(), ")");
  }
  auto count = [&](const char* key) -> int64_t {
    STREHL_REQUIRE(info[key], "--resume: ", json, " has no '", key, "'");
    try {
      return info[key].as<int64_t>();
    } catch (const YAML::Exception&) {
      fail("--resume: ", json, ": '", key, "' is not an integer");
    }
  };
  const int64_t saved_frame = count("frame");
  if (saved_frame != frame)
    return "the replay rings start empty (" + json + " holds frame " + std::to_string(saved_frame) +
           ", the checkpoints frame " + std::to_string(frame) + ")";
  ReplayRing& ring = training.replay();
  STREHL_REQUIRE(count("capacity") == ring.capacity(), "--resume: ", json, " holds rings of capacity ",
                 count("capacity"), ", this run's sac.replay is ", ring.capacity(), ": resume with the same sac.replay");
  STREHL_REQUIRE(count("transition_floats") == ring.transition_floats(), "--resume: ", json,
                 " holds transitions of ", count("transition_floats"), " floats, this run's are ",
                 ring.transition_floats(), " (another grid?)");
  ring.restore(ring_files(checkpoints, "replay_", ring.envs()), count("pushes"));
  if (ReplayRing* scratch = training.scratch_replay())
    scratch->restore(ring_files(checkpoints, "scratch_replay_", scratch->envs()), count("scratch_pushes"));
  return "the replay rings restored from " + checkpoints + " (" + std::to_string(ring.size()) + " transitions per agent)";
}

}  // namespace strehl
