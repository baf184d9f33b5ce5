"""Experiment 5 plot: per-mode mean L1 distance of each run's commands to the delay-0 integrator's
(Btt modes, the two TT-stage modes marked), and modes 4 / 100 / tip over the last 50 frames.
Usage: python3 predictive_check.py OUT.png DIR   (DIR: a predictive-check folder)"""
import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def main(out, folder):
    with open(f"{folder}/modes.csv") as f:
        modes = list(csv.DictReader(f))
    with open(f"{folder}/timeseries.csv") as f:
        series = list(csv.DictReader(f))
    runs = [c[3:] for c in modes[0] if c.startswith("l1_")]
    fig, axes = plt.subplots(1, 4, figsize=(20, 4.2))
    ax = axes[0]
    for run in runs:
        ax.plot([int(r["mode"]) for r in modes], [float(r["l1_" + run]) for r in modes], lw=0.8, label=run)
    tt = [int(r["mode"]) for r in modes if r["kind"] != "hddm"]
    for m in tt:
        ax.axvline(m, color="grey", lw=0.5, ls=":")
    ax.set_yscale("log")
    ax.set_xlabel("Btt mode (TT-stage modes last, dotted)")
    ax.set_ylabel("mean |C - C_delay0| [modal units]")
    ax.legend(fontsize=8)
    ax.set_title("distance to the zero-delay integrator")
    columns = [c for c in series[0] if c not in ("frame", "run")]
    for ax, column in zip(axes[1:], columns):
        for run in sorted({r["run"] for r in series}):
            rows = [r for r in series if r["run"] == run]
            ax.plot([int(r["frame"]) for r in rows], [float(r[column]) for r in rows], lw=1, label=run)
        ax.set_xlabel("frame")
        ax.set_title(column)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
