"""Experiment 4's table from strehl train-rl runs (profiling/rl_experiments.sh): per case the LE Strehl of the
agents (role rl) and of their linear + U-Net integrators on the same turbulence (role baseline), over the
windows of the last 10k frames (all windows of a shorter run) and in the last window, mean +- std over the
seeds; how many seeds beat their own baseline over those windows; the first window where RL's seed mean beats the
baseline's, and whether RL stays ahead from there on; and the worst window of any one seed against its own baseline
after the first 10k frames (where a seed that collapses for a few windows shows, which the means smooth over).
Usage: python3 profiling/rl_table.py CASE=METRICS.csv [CASE=METRICS.csv ...]   (markdown on stdout)"""
import csv
import statistics
import sys


def read(path):
    """{role: {frame: [sr_le per agent]}}, from the rows that carry a Strehl."""
    out = {}
    with open(path) as f:
        for r in csv.DictReader(f):
            if r["sr_le"] != "":
                out.setdefault(r["role"], {}).setdefault(int(r["frame"]), []).append(float(r["sr_le"]))
    return out


def mean_std(values):
    if not values:
        return "-"
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{statistics.mean(values):.3f} +- {sd:.3f}"


def per_seed_mean(windows, frames):
    """Each seed's mean over the given windows (the seeds are in the same order in every window)."""
    seeds = len(windows[frames[0]])
    return [statistics.mean(windows[f][s] for f in frames) for s in range(seeds)]


def row(case, path):
    roles = read(path)
    rl, base = roles.get("rl", {}), roles.get("baseline", {})
    frames = sorted(set(rl) & set(base))
    if not frames:
        return f"| {case} | no windows with both roles in {path} | | | | | | | | |"
    end = frames[-1]
    last = [f for f in frames if f > end - 10000] or frames
    rl_last, base_last = per_seed_mean(rl, last), per_seed_mean(base, last)
    margin = 100 * (statistics.mean(rl_last) - statistics.mean(base_last))
    seeds_ahead = sum(r > b for r, b in zip(rl_last, base_last))  # agent a and its baseline share a seed
    ahead = [statistics.mean(rl[f]) > statistics.mean(base[f]) for f in frames]
    first = next((f for f, a in zip(frames, ahead) if a), None)
    stays = first is not None and all(ahead[frames.index(first):])
    later = [f for f in frames if f > 10000] or frames
    worst, worst_seed, worst_frame = min((rl[f][s] - base[f][s], s, f) for f in later for s in range(len(rl[f])))
    return (f"| {case} | {end} | {len(rl[end])} | {mean_std(rl_last)} | {mean_std(base_last)} | {margin:+.1f} | "
            f"{seeds_ahead} of {len(rl_last)} | "
            f"{mean_std(rl[end])} vs {mean_std(base[end])} | "
            f"{first if first is not None else 'never'}{' (stays ahead)' if stays else ' (not after every window)' if first else ''} | "
            f"{100 * worst:+.1f} (agent {worst_seed}, frame {worst_frame}) |")


def main(runs):
    print("| case | frames | seeds | RL, last 10k frames | baseline, last 10k frames | RL - baseline (points) | "
          "seeds ahead, last 10k frames | last window: RL vs baseline | first window RL > baseline | "
          "worst window of a seed vs its baseline, after 10k frames (points) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for run in runs:
        case, path = run.split("=", 1)
        print(row(case, path))


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
