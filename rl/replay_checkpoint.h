// train-rl --save-replay: the agents' replay rings written beside their checkpoints at the run's last
// frame, so that --resume goes on sampling the transitions the uninterrupted run would, instead of
// updating on a few thousand fresh ones (which set a resumed agent back: results/rl_exp4_h100.md,
// thirtieth session). Files in the checkpoint folder: replay_<a>.npy (and scratch_replay_<a>.npy),
// float32 of shape transitions x transition floats in slot order (rl/replay_ring.h), and
// replay.json last, with the frame, the push counts, the capacity and the transition size.
// A full ring is 7 GB an agent on the paper system, so it is written once, not after every window.
#pragma once
#include <cstdint>
#include <string>

#include "rl/sac_training.h"

namespace strehl {

// Writes the rings of `training` into `checkpoints` as of frame `frame`; returns the bytes written.
int64_t save_replay_checkpoint(SacTraining& training, const std::string& checkpoints, int64_t frame);

// Restores the rings saved in `checkpoints` if its replay.json holds `frame` (the frame of the
// agents' checkpoints); returns what happened, for the log and meta.json: "restored ..." or why the
// rings start empty. A replay of another capacity or transition size is refused, naming the key.
std::string restore_replay_checkpoint(SacTraining& training, const std::string& checkpoints, int64_t frame);

}  // namespace strehl
