"""Per-seed diagnostics of one strehl train-rl run: every agent (and its baseline) as its own line, so that a
seed that drives the loop off shows where the learning curves' mean and spread hide it. Panels: LE Strehl,
the TT and HDDM parts of the reward and the neighbour penalty (as costs, log scale), the RMS of the residual
the policy adds to the HDDM and to the TT commands, the share of HDDM commands at the clip, the critic loss.
Panels whose columns an older metrics.csv lacks are left out.
Usage: python3 rl_diagnostics.py OUT.png TITLE METRICS.csv"""
import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.ticker import NullFormatter

PANELS = [  # column, axis label, sign (costs are plotted positive), log scale, roles drawn
    ("sr_le", "LE Strehl (per window)", 1, False, ("rl", "baseline")),
    ("reward_tt", "TT cost (-reward_tt)", -1, True, ("rl", "baseline")),
    ("reward_hddm", "HDDM cost (-reward_hddm)", -1, True, ("rl", "baseline")),
    ("reward_penalty", "neighbour penalty", 1, True, ("rl", "baseline")),
    ("action_rms_v", "policy residual, HDDM RMS (V)", 1, False, ("rl",)),
    ("tt_action_rms_v", "policy residual, TT RMS (V)", 1, False, ("rl",)),
    ("clipped_fraction", "HDDM commands at the clip", 1, False, ("rl", "baseline")),
    ("critic_loss", "critic loss", 1, True, ("rl",)),
]
COLOURS = ["tab:red", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive"]


def series(rows, column, sign, roles):
    """{(role, agent): ([frames], [values])} of the rows that have the column."""
    out = {}
    for r in rows:
        if r["role"] not in roles or r.get(column, "") == "":
            continue
        xs, ys = out.setdefault((r["role"], int(r["agent"])), ([], []))
        xs.append(int(r["frame"]))
        ys.append(sign * float(r[column]))
    return out


def main(out, title, path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    panels = [p for p in PANELS if rows and p[0] in rows[0]]
    if not panels:
        sys.exit(f"{path}: no metrics to plot")
    cols = 2
    fig, axes = plt.subplots((len(panels) + cols - 1) // cols, cols, figsize=(11, 2.8 * ((len(panels) + 1) // cols)),
                             squeeze=False)
    for ax, (column, label, sign, log, roles) in zip(axes.flat, panels):
        for (role, agent), (xs, ys) in sorted(series(rows, column, sign, roles).items()):
            colour = COLOURS[agent % len(COLOURS)]
            ax.plot(xs, ys, color=colour, lw=1.2 if role == "rl" else 0.9, ls="-" if role == "rl" else "--",
                    label=f"{'agent' if role == 'rl' else 'baseline'} {agent}")
        if log and any(v > 0 for line in ax.get_lines() for v in line.get_ydata()):
            ax.set_yscale("log")
            ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_ylabel(label, fontsize=8)
        ax.set_xlabel("frame", fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7, ncol=2)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=100)


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2], sys.argv[3])
