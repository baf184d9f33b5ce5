"""One metrics.csv from the parts of a train-rl run that went on by --resume (profiling/rl_experiments.sh with
CHUNK_FRAMES): the parts in the order given, each part's rows up to the frame the next part resumed from (its
meta.json first_frame - 1), so a part cut short after its last checkpoint adds no rows twice.
Usage: python3 profiling/merge_resumed_metrics.py PART_DIR [PART_DIR ...] > metrics.csv"""
import csv
import json
import sys


def first_frame(part):
    with open(f"{part}/meta.json") as f:
        return int(json.load(f).get("first_frame", 1))


def main(parts):
    starts = [first_frame(p) for p in parts]
    for a, b in zip(starts, starts[1:]):
        if b <= a:
            sys.exit(f"merge_resumed_metrics: the parts are out of order (first frames {starts})")
    out = csv.writer(sys.stdout, lineterminator="\n")
    header = None
    for k, part in enumerate(parts):
        end = starts[k + 1] - 1 if k + 1 < len(parts) else None
        with open(f"{part}/metrics.csv") as f:
            rows = csv.reader(f)
            h = next(rows)
            if header is None:
                header = h
                out.writerow(h)
            elif h != header:
                sys.exit(f"merge_resumed_metrics: {part}/metrics.csv has other columns than {parts[0]}/metrics.csv")
            for r in rows:
                if end is None or int(r[0]) <= end:
                    out.writerow(r)


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
