#!/usr/bin/env python3
"""The paper baseline table from scan-gain best.csv files, with the physics checks of issue 3:
every long-exposure Strehl below the fitting-error bound (SPEC.md section 7), M=9 below M=0,
smaller r0 lower. Usage: baseline_table.py best.csv [best.csv ...] > baseline.md"""
import csv
import sys

FITTING_BOUND = {0.08: 0.877, 0.12: 0.935, 0.16: 0.96}
PAPER_GAIN = {(0, 0.08): 0.99, (0, 0.12): 0.99, (0, 0.16): 0.99, (9, 0.08): 0.99, (9, 0.12): 0.9, (9, 0.16): 0.7}

rows = []
for path in sys.argv[1:]:
    with open(path) as f:
        rows += list(csv.DictReader(f))
cases = {}
for r in rows:
    key = (round(float(r["magnitude"])), round(float(r["r0_m"]), 3))
    cases[key] = r

print("| M | r0 (m) | best gain (ours) | gain (authors) | LE SR scan (5 seeds) | LE SR eval (5 fresh seeds) | mean SE SR eval | fitting bound |")
print("|---|---|---|---|---|---|---|---|")
for key in sorted(cases):
    r = cases[key]
    m, r0 = key
    print(f"| {m} | {r0:.2f} | {float(r['best_gain_hddm']):.2f} | {PAPER_GAIN.get(key, float('nan')):.2f} | "
          f"{float(r['scan_sr_le_mean']):.3f} +- {float(r['scan_sr_le_std']):.3f} | "
          f"{float(r['eval_sr_le_mean']):.3f} +- {float(r['eval_sr_le_std']):.3f} | "
          f"{float(r['eval_sr_se_mean']):.3f} | {FITTING_BOUND.get(r0, float('nan')):.3f} |")

checks = []
for (m, r0), r in sorted(cases.items()):
    le = float(r["eval_sr_le_mean"])
    checks.append((f"M={m} r0={r0:.2f}: LE SR {le:.3f} below the fitting bound {FITTING_BOUND[r0]}", le < FITTING_BOUND[r0]))
for r0 in sorted({k[1] for k in cases}):
    if (0, r0) in cases and (9, r0) in cases:
        a, b = float(cases[(9, r0)]["eval_sr_le_mean"]), float(cases[(0, r0)]["eval_sr_le_mean"])
        checks.append((f"r0={r0:.2f}: M=9 ({a:.3f}) below M=0 ({b:.3f})", a < b))
for m in sorted({k[0] for k in cases}):
    r0s = sorted(k[1] for k in cases if k[0] == m)
    les = [float(cases[(m, r0)]["eval_sr_le_mean"]) for r0 in r0s]
    checks.append((f"M={m}: LE SR rises with r0 ({', '.join(f'{x:.3f}' for x in les)})",
                   all(a < b for a, b in zip(les, les[1:]))))
print()
print("Physics checks:")
for text, ok in checks:
    print(f"- [{'x' if ok else ' '}] {text}{'' if ok else '  <- FAILS'}")
