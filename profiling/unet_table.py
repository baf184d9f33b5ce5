#!/usr/bin/env python3
"""Experiments 1 and 2 as markdown, from the folders of profiling/unet_experiments.sh: the closed-loop
table of linear (the committed baseline CSV), U-Net alone and linear + U-Net with optimised gains on
the same 5 fresh seeds, and the open-loop accuracy at n=1 and n=10 per level.
Usage: unet_table.py LINEAR_BASELINE.csv RESULTS_DIR > table.md"""
import csv
import os
import sys

AUTHORS = {(9, 0.08): "0.5 / 0.4", (9, 0.12): "0.5 / 0.3", (9, 0.16): "0.5 / 0.3"}  # g_nl / g_lin, SPEC.md 4


def read(path):
    if not os.path.exists(path):
        return []
    with open(path) as f:
        return list(csv.DictReader(f))


def by_case(rows):
    return {(round(float(r["magnitude"])), round(float(r["r0_m"]), 3)): r for r in rows}


def sr(r):
    return float(r["eval_sr_le_mean"]), float(r["eval_sr_le_std"])


def main(linear_csv, results):
    linear = by_case(read(linear_csv))
    magnitudes = sorted({m for m, _ in linear})
    alone, combined = {}, {}
    for m in magnitudes:
        alone.update(by_case(read(f"{results}/m{m}-scan-unet/best.csv")))
        combined.update(by_case(read(f"{results}/m{m}-scan-unet+linear/best.csv")))
    print("| M | r0 (m) | linear (g) | U-Net alone (g_nl) | linear + U-Net (g_nl / g_lin) | authors' g_nl / g_lin | best |")
    print("|---|---|---|---|---|---|---|")
    for key in sorted(linear, key=lambda k: (-k[0], k[1])):
        cells, values = [], {}
        lin = linear[key]
        values["linear"] = sr(lin)[0]
        cells.append(f"{sr(lin)[0]:.3f} +- {sr(lin)[1]:.3f} ({float(lin['best_gain_hddm']):.2f})")
        for name, table, gains in (("U-Net", alone, lambda r: f"{float(r['best_gain_nl']):.2f}"),
                                   ("linear + U-Net", combined,
                                    lambda r: f"{float(r['best_gain_nl']):.2f} / {float(r['best_gain_hddm']):.2f}")):
            r = table.get(key)
            if r is None:
                cells.append("(not run)")
                continue
            values[name] = sr(r)[0]
            cells.append(f"{sr(r)[0]:.3f} +- {sr(r)[1]:.3f} ({gains(r)})")
        best = max(values, key=values.get)
        print(f"| {key[0]} | {key[1]:.2f} | " + " | ".join(cells) + f" | {AUTHORS.get(key, '-')} | {best} |")
    for m in magnitudes:
        rows = read(f"{results}/m{m}-accuracy/summary.csv")
        if not rows:
            continue
        n = rows[0]["iterations"]
        print(f"\nOpen-loop accuracy, M = {m} (mean residual RMS in um over the shapes; `m{m}-accuracy/summary.csv`):\n")
        print(f"| HDDM sigma (um) | TT sigma (mas) | input RMS | linear n=1 | U-Net n=1 | linear n={n} | U-Net n={n} |")
        print("|---|---|---|---|---|---|---|")
        levels = sorted({int(r["level"]) for r in rows})
        for level in levels:
            get = {r["reconstructor"]: r for r in rows if int(r["level"]) == level}
            lin, net = get.get("linear"), get.get("unet")
            if lin is None or net is None:
                continue
            print(f"| {float(lin['hddm_sigma_um']):g} | {float(lin['tt_sigma_mas']):g} | {float(lin['input_rms_um']):.4f} | "
                  f"{float(lin['residual_n1_um']):.4f} | {float(net['residual_n1_um']):.4f} | "
                  f"{float(lin['residual_n_um']):.4f} | {float(net['residual_n_um']):.4f} |")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
