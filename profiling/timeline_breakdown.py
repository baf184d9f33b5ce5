#!/usr/bin/env python3
"""Markdown tables of a `strehl bench ... --timeline DIR` recording: the device work by kernel class
(profiling/ncu_breakdown.py's classes) per recorded frame, the streams' busy time, each CUDA graph's
replays (nodes, first start to last end, busy, waiting between dependent nodes), and each graph's device
time by kernel class per replay (from timeline.json, whose graph nodes carry their graph and launch ids).

Unlike ncu, which times each kernel alone with cold caches, these are the kernels as they ran, side
by side on their streams.

Usage: python3 profiling/timeline_breakdown.py DIR [--frames N] [--replay GRAPH]
  N: the frames the recording holds (5 for bench sac, 30 for bench critical-path), to give per-frame times.
  GRAPH: also list one replay of that graph (the middle one) node by node: start, duration, the gap after the
  previous node's end (negative: the two overlapped), its stream and kernel.
"""
import argparse
import csv
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ncu_breakdown import kernel_class  # noqa: E402


def rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dir")
    ap.add_argument("--frames", type=int, default=1)
    ap.add_argument("--replay", type=int, default=None)
    a = ap.parse_args()
    if a.frames < 1:
        sys.exit("timeline_breakdown: --frames must be at least 1")
    for name in ("timeline_kernels.csv", "timeline_tracks.csv"):
        if not os.path.exists(os.path.join(a.dir, name)):
            sys.exit(f"timeline_breakdown: {a.dir} has no {name} (made by strehl bench sac|critical-path --timeline DIR)")
    kernels = rows(os.path.join(a.dir, "timeline_kernels.csv"))
    tracks = rows(os.path.join(a.dir, "timeline_tracks.csv"))
    busy = next((float(t["busy_us"]) for t in tracks if t["track"] == "gpu (any stream)"), 0.0)
    by = {}
    for k in kernels:
        s = by.setdefault(kernel_class(k["name"]), [0.0, 0])
        s[0] += float(k["total_us"])
        s[1] += int(k["count"])
    print(f"| kernel class | us per frame | kernels per frame | share of device time |")
    print("|---|---|---|---|")
    total = sum(v[0] for v in by.values())
    for label, (us, count) in sorted(by.items(), key=lambda kv: -kv[1][0]):
        print(f"| {label} | {us / a.frames:.1f} | {count / a.frames:.1f} | {100 * us / total:.1f}% |")
    print(f"| **all** | **{total / a.frames:.1f}** | {sum(v[1] for v in by.values()) / a.frames:.1f} | |")
    print()
    print("| track | spans | busy us per frame |")
    print("|---|---|---|")
    for t in tracks:
        print(f"| {t['track']} | {t['spans']} | {float(t['busy_us']) / a.frames:.1f} |")
    wall = float(tracks[0]["wall_us"]) if tracks else 0.0
    if wall > 0:
        print(f"\nWall {wall / a.frames:.1f} us per frame, GPU busy {100 * busy / wall:.1f}% of it.")
    graphs_csv = os.path.join(a.dir, "timeline_graphs.csv")
    graphs = rows(graphs_csv) if os.path.exists(graphs_csv) else []
    if graphs:
        print()
        print("| graph | stream | replays | nodes | first start to last end, us | busy, us | waiting between nodes, us |")
        print("|---|---|---|---|---|---|---|")
        for g in graphs:
            print(f"| {g['graph']} | {g['track']} | {g['launches']} | {float(g['nodes']):.0f} | {float(g['span_us']):.1f} | "
                  f"{float(g['busy_us']):.1f} | {float(g['idle_us']):.1f} |")
        by_graph = graph_classes(os.path.join(a.dir, "timeline.json"))
        for graph, (replays, classes) in sorted(by_graph.items()):
            print(f"\nGraph {graph}, device time by kernel class per replay ({replays} replays):\n")
            print("| kernel class | us per replay |")
            print("|---|---|")
            for label, us in sorted(classes.items(), key=lambda kv: -kv[1]):
                print(f"| {label} | {us / replays:.1f} |")
    if a.replay is not None:
        print_replay(os.path.join(a.dir, "timeline.json"), a.replay)


def short_name(name):
    """A kernel's name without its parameter list; a for_each kernel by the functor it runs."""
    marker = "for_each_kernel<"
    if marker in name:
        return "for_each " + name[name.index(marker) + len(marker):][:100]
    if name.startswith("std::enable_if") and "::type " in name:  # cuBLAS's kernels: the name after the return type
        name = name[name.index("::type ") + len("::type "):]
    return name.split("(")[0][:110]


def print_replay(trace_path, graph):
    """The middle replay of `graph`, node by node, in order of start."""
    if not os.path.exists(trace_path):
        sys.exit(f"timeline_breakdown: no {trace_path}")
    with open(trace_path) as f:
        events = json.load(f)["traceEvents"]
    replays = {}
    for e in events:
        ids = e.get("args", {})
        if e.get("ph") == "X" and ids.get("graph") == graph:
            replays.setdefault(ids["launch"], []).append(e)
    if not replays:
        sys.exit(f"timeline_breakdown: graph {graph} has no recorded nodes in {trace_path}")
    launch = sorted(replays)[len(replays) // 2]
    nodes = sorted(replays[launch], key=lambda e: e["ts"])
    t0, end = nodes[0]["ts"], 0.0
    print(f"\nGraph {graph}, replay {launch} of {len(replays)}, node by node:\n")
    print("| start, us | duration, us | gap, us | stream | kernel |")
    print("|---|---|---|---|---|")
    for e in nodes:
        start = e["ts"] - t0
        print(f"| {start:.1f} | {e['dur']:.1f} | {start - end:.1f} | {e['tid']} | {short_name(e['name'])} |")
        end = max(end, start + e["dur"])


def graph_classes(trace_path):
    """{graph: (replays, {kernel class: us})} from the trace's graph nodes (their args carry graph and launch)."""
    if not os.path.exists(trace_path):
        return {}
    with open(trace_path) as f:
        events = json.load(f)["traceEvents"]
    out = {}
    for e in events:
        ids = e.get("args", {})
        if e.get("ph") != "X" or "graph" not in ids:
            continue
        launches, classes = out.setdefault(ids["graph"], (set(), {}))
        launches.add(ids["launch"])
        label = kernel_class(e["name"])
        classes[label] = classes.get(label, 0.0) + e["dur"]
    return {g: (len(launches), classes) for g, (launches, classes) in out.items()}


if __name__ == "__main__":
    main()
