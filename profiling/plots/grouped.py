"""Grouped bars or lines of a tidy table, one panel per value of `panel` (strehl reproduce: experiments
2, 3 and 8). The CSV has the columns panel, x, series, mean, std (std may be empty).
Usage: python3 grouped.py OUT.png TABLE.csv bars|lines|logx YLABEL [XLABEL]"""
import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def number(text):
    try:
        return float(text)
    except ValueError:
        return float("nan")


def ordered(values):
    seen = []
    for v in values:
        if v not in seen:
            seen.append(v)
    return seen


def main(out, table, kind, ylabel, xlabel=""):
    with open(table) as f:
        rows = list(csv.DictReader(f))
    panels = ordered(r["panel"] for r in rows)
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.2), squeeze=False)
    for ax, panel in zip(axes[0], panels):
        sel = [r for r in rows if r["panel"] == panel]
        xs = ordered(r["x"] for r in sel)
        series = ordered(r["series"] for r in sel)
        for k, name in enumerate(series):
            points = [r for r in sel if r["series"] == name]
            if kind == "bars":
                width = 0.8 / len(series)
                pos = [xs.index(r["x"]) - 0.4 + width * (k + 0.5) for r in points]
                ax.bar(pos, [number(r["mean"]) for r in points], width,
                       yerr=[number(r["std"]) if r["std"] else 0 for r in points], capsize=3, label=name)
            else:
                points.sort(key=lambda r: number(r["x"]))
                ax.errorbar([number(r["x"]) for r in points], [number(r["mean"]) for r in points],
                            yerr=[number(r["std"]) if r["std"] else 0 for r in points], marker="o", ms=4, capsize=3,
                            label=name)
        if kind == "bars":
            ax.set_xticks(range(len(xs)))
            ax.set_xticklabels(xs, rotation=20 if max(len(x) for x in xs) > 8 else 0, ha="right" if max(
                len(x) for x in xs) > 8 else "center", fontsize=8)
        if kind == "logx":
            ax.set_xscale("log")
            ticks = sorted({number(x) for x in xs})
            ax.set_xticks(ticks)
            ax.set_xticklabels([f"{t / 1000:g}k" if t >= 1000 else f"{t:g}" for t in ticks])
            ax.minorticks_off()
        ax.set_title(panel)
        ax.set_ylabel(ylabel)
        if xlabel:
            ax.set_xlabel(xlabel)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    if len(sys.argv) not in (5, 6):
        sys.exit(__doc__)
    main(*sys.argv[1:])
