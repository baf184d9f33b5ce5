"""Learning curves of strehl train-rl runs (experiments 4, 6 and 7): the long-exposure Strehl per logged
window against the frame, mean +- spread (min to max) over the seeds for each role (rl, baseline and,
with a change of conditions, scratch), one panel per run, at most three in a row. A dotted line marks the end of sampled
actions, a dashed one the change of conditions.
Usage: python3 rl_curves.py OUT.png TITLE LABEL=METRICS.csv [LABEL=METRICS.csv ...]"""
import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

STYLES = {"rl": ("tab:red", "RL"), "baseline": ("tab:blue", "integrator (baseline)"),
          "scratch": ("tab:green", "RL from scratch")}


def curves(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    out = {}
    for r in rows:
        if r["sr_le"] == "":
            continue
        out.setdefault(r["role"], {}).setdefault(int(r["frame"]), []).append(float(r["sr_le"]))
    before = [int(r["frame"]) for r in rows if r.get("phase") == "before"]
    change = max(before) if before and any(r.get("phase") == "after" for r in rows) else None
    sampled = [int(r["frame"]) for r in rows if r["role"] == "rl" and r["exploring"] == "1"]
    mean_action = [int(r["frame"]) for r in rows if r["role"] == "rl" and r["exploring"] == "0"]
    explore_end = max(sampled) if sampled and mean_action else None
    return out, change, explore_end


def main(out, title, runs):
    columns = min(3, len(runs))  # rows of at most three panels
    rows = (len(runs) + columns - 1) // columns
    fig, axes = plt.subplots(rows, columns, figsize=(5.5 * columns, 4.2 * rows), squeeze=False)
    for ax in axes.flat[len(runs):]:
        ax.set_visible(False)
    for ax, run in zip(axes.flat, runs):
        label, path = run.split("=", 1)
        roles, change, explore_end = curves(path)
        for role, windows in roles.items():
            colour, name = STYLES.get(role, ("grey", role))
            frames = sorted(windows)
            if role == "scratch" and change is not None:
                frames = [f for f in frames if f > change]
            if not frames:
                continue
            mean = [sum(windows[f]) / len(windows[f]) for f in frames]
            ax.plot(frames, mean, color=colour, lw=1.4, marker="o" if len(frames) < 15 else None, ms=3,
                    label=f"{name} ({len(windows[frames[0]])} seed{'s' if len(windows[frames[0]]) > 1 else ''})")
            if any(len(windows[f]) > 1 for f in frames):
                ax.fill_between(frames, [min(windows[f]) for f in frames], [max(windows[f]) for f in frames],
                                color=colour, alpha=0.2, lw=0)
        if explore_end is not None:
            ax.axvline(explore_end, color="grey", ls=":", lw=1, label="mean action from here")
        if change is not None:
            ax.axvline(change, color="black", ls="--", lw=1, label="change of conditions")
        ax.set_title(label)
        ax.set_xlabel("frame")
        ax.set_ylabel("LE Strehl at 1.6 um (per window)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2], sys.argv[3:])
