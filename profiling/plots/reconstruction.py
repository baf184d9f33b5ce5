"""Experiment 1 plot: residual RMS after 1 and after n fixed-phase iterations against the input RMS,
linear vs U-Net, one panel per guide-star magnitude.
Usage: python3 reconstruction.py OUT.png DIR [DIR ...]   (each DIR holds an eval-reconstruction summary.csv)"""
import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def main(out, dirs):
    rows = []
    for d in dirs:
        with open(f"{d}/summary.csv") as f:
            rows += list(csv.DictReader(f))
    magnitudes = sorted({float(r["magnitude"]) for r in rows})
    fig, axes = plt.subplots(1, len(magnitudes), figsize=(5.5 * len(magnitudes), 4.5), squeeze=False)
    styles = {"linear": ("tab:blue", "Linear"), "unet": ("tab:red", "U-Net")}
    for ax, m in zip(axes[0], magnitudes):
        for name, (colour, label) in styles.items():
            sel = sorted((r for r in rows if r["reconstructor"] == name and float(r["magnitude"]) == m),
                         key=lambda r: float(r["input_rms_um"]))
            if not sel:
                continue
            x = [float(r["input_rms_um"]) for r in sel]
            n = sel[0]["iterations"]
            ax.errorbar(x, [float(r["residual_n1_um"]) for r in sel], yerr=[float(r["residual_n1_std_um"]) for r in sel],
                        color=colour, ls="--", marker="o", ms=3, capsize=2, label=f"{label}, n=1")
            ax.errorbar(x, [float(r["residual_n_um"]) for r in sel], yerr=[float(r["residual_n_std_um"]) for r in sel],
                        color=colour, ls="-", marker="s", ms=3, capsize=2, label=f"{label}, n={n}")
        lo = min(float(r["input_rms_um"]) for r in rows)
        hi = max(float(r["input_rms_um"]) for r in rows)
        ax.plot([lo, hi], [lo, hi], color="grey", lw=0.8, ls=":", label="residual = input")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("input RMS [um]")
        ax.set_ylabel("residual RMS [um]")
        ax.set_title(f"M = {m:g}")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=120)


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2:])
