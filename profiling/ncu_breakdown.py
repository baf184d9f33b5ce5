#!/usr/bin/env python3
"""Per-class kernel times of ONE repetition from a profiling/ncu.sh CSV (ncu --page raw).

ncu.sh profiles the first N kernels of an NVTX range, which include the warm-up repetition (and,
with measured cuDNN algorithms, cudnnFind's trial kernels). This takes the last complete repetition,
the kernels after the second-to-last occurrence of END up to its last one, and prints its kernels
grouped by class (a markdown table) and, with --kernels, each kernel over a threshold. Where the CSV
has ncu.sh's throughput columns, each class also gets its time-weighted SM and DRAM throughput (% of
peak), and the repetition its time-weighted max(SM, DRAM): how busy the busier unit is. Kernels of
another stream (a second agent's update) can use only what is left, so 1 - that share bounds what
running agents side by side could save, whatever the overlap.

Usage: python3 profiling/ncu_breakdown.py CSV --end KERNEL_SUBSTRING [--kernels] [--over-us 20]
  e.g. ncu_breakdown.py runs/ncu/sac.csv --end soft_update       (one SAC update)
       ncu_breakdown.py runs/ncu/critical-path.csv --end "integrate(const float *)::[lambda(long) (instance 2)"
"""
import argparse
import csv
import sys

# (class, substrings of the kernel name): the first match wins.
CLASSES = [  # ncu's names and CUPTI's (profiling/timeline_breakdown.py) where they differ: bias_pass<1> / <true>
    ("cuDNN convolution forward", ["fprop", "convolve_common", "ImplicitGemmConvolution", "implicit_convolve_sgemm"]),
    ("cuDNN backward data", ["dgrad"]),
    ("cuDNN backward filter", ["wgrad", "ReduceSplitK"]),
    ("cuDNN Winograd transforms (fp32)", ["winograd"]),
    ("cuDNN layout and padding helpers", ["nhwcAddPadding", "convertTensor", "init_device_workspace"]),
    ("thin convolutions (ours)", ["thin_forward_kernel", "thin_gradient_kernel"]),
    ("bias + ReLU forward", ["bias_pass<1>", "bias_pass<true>", "add_channel_bias_relu"]),
    ("bias forward", ["bias_pass<0>", "bias_pass<false>"]),
    ("ReLU backward", ["activation_backward", "relu_bfloat16_partials"]),
    ("bias gradient (channel sums)", ["channel_sums", "channel_partials", "channel_totals", "partial_totals", "AddPartials"]),
    ("bf16 <-> fp32 conversions", ["bfloat16_to_float", "float_to_bfloat16"]),
    ("tap convolution shifts and sums", ["tap_conv"]),
    ("implicit convolution (ours)", ["implicit_convolution_kernel"]),
    ("weight-streaming GEMM (ours)", ["streamed_gemm_kernel", "launch<"]),
    ("im2col / col2im / concat", ["im2col", "col2im", "Col2im", "concat"]),
    ("cuBLAS GEMM / GEMV", ["gemm", "Gemv", "gemv", "splitKreduce", "internal::kernel", "nvjet"]),
    ("segmented reductions", ["Reduce"]),
    ("layout copies", ["nchw_to_nhwc", "nhwc_to_nchw", "copy_channels", "kcrs_to_krsc", "krsc_to_kcrs"]),
    ("element-wise add", ["add_tensors"]),
    ("cuFFT", ["regular_fft", "vector_fft"]),
    ("environment (atmosphere, mirrors, WFS, camera)",
     ["atmosphere_kernels", "DeformableMirror", "TipTiltStage", "PrunedPyramid", "PyramidWfs", "ScienceCamera"]),
    ("replay ring", ["replay_slots", "ReplayRing"]),
    ("copies and memsets", ["memcpy ", "memset "]),
]


def kernel_class(name):
    for label, keys in CLASSES:
        if any(k in name for k in keys):
            return label
    return "other small kernels"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("csv")
    ap.add_argument("--end", required=True, help="substring of the last kernel of a repetition")
    ap.add_argument("--kernels", action="store_true", help="also list each kernel over --over-us")
    ap.add_argument("--over-us", type=float, default=20.0)
    a = ap.parse_args()
    rows = list(csv.reader(open(a.csv)))
    header, units, rows = rows[0], rows[1], rows[2:]
    t, n = header.index("gpu__time_duration.sum"), header.index("Kernel Name")
    scale = {"ns": 1e-3, "us": 1.0, "usecond": 1.0, "ms": 1e3, "msecond": 1e3}.get(units[t], None)
    if scale is None:
        sys.exit(f"ncu_breakdown: unknown time unit '{units[t]}' in {a.csv}")
    ends = [i for i, r in enumerate(rows) if a.end in r[n]]
    if len(ends) < 2:
        sys.exit(f"ncu_breakdown: '{a.end}' ends {len(ends)} repetition(s) in {a.csv}; two are needed")
    rep = rows[ends[-2] + 1: ends[-1] + 1]
    total = sum(float(r[t]) * scale for r in rep)
    def column(name):  # None where the CSV lacks it (older profiles have no DRAM column)
        return header.index(name) if name in header else None

    sm = column("sm__throughput.avg.pct_of_peak_sustained_elapsed")
    dram = column("dram__throughput.avg.pct_of_peak_sustained_elapsed")

    def pct(r, i):
        return float(r[i].replace(",", "")) if i is not None and r[i] else 0.0

    by = {}  # class: [us, count, us x SM %, us x DRAM %, us x max]
    for r in rep:
        us = float(r[t]) * scale
        s = by.setdefault(kernel_class(r[n]), [0.0, 0, 0.0, 0.0, 0.0])
        s[0] += us
        s[1] += 1
        s[2] += us * pct(r, sm)
        s[3] += us * pct(r, dram)
        s[4] += us * max(pct(r, sm), pct(r, dram))
    print(f"One repetition: {len(rep)} kernels, {total:.1f} us of kernel time (ncu: one kernel at a time, caches flushed).\n")
    busy = sm is not None and dram is not None
    if busy:
        print("| kernels | count | us | share | SM % | DRAM % |\n|---|---|---|---|---|---|")
    else:
        print("| kernels | count | us | share |\n|---|---|---|---|")
    for c, (us, k, s_us, d_us, _) in sorted(by.items(), key=lambda x: -x[1][0]):
        row = f"| {c} | {k} | {us:.1f} | {100 * us / total:.0f}% |"
        print(row + (f" {s_us / us:.0f} | {d_us / us:.0f} |" if busy else ""))
    if busy:
        share = sum(v[4] for v in by.values()) / total
        print(f"\nTime-weighted max(SM, DRAM) throughput: {share:.0f}% of peak. Another stream's kernels can use only"
              f" the rest, so agents side by side could save at most {100 - share:.0f}% of this time.")
    if a.kernels:
        print()
        for r in rep:
            us = float(r[t]) * scale
            if us >= a.over_us:
                print(f"{us:8.1f} us  {r[n][:110]}")


if __name__ == "__main__":
    main()
