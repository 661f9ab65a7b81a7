"""What the selector's logged transitions say (`selection.csv`, written with `train.selection_log_every`).

For each cell of an experiment folder whose select runs logged their transitions, over every logged row
of every seed: the median |λΔΦᵢ| per signal and the ratio of each to the first signal's (the size check
a fair design declares), then per seed the share of targets and of choices per signal and the share of
targets that are the larger |ΔΦ| (the size rule), as the median and range over the seeds.

    python3 scripts/stats/selection_log.py docs/results/pilot-fair
"""

import argparse
import csv
import re
import statistics
from collections import defaultdict
from pathlib import Path


def read(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        names = [c[len("dphi_") :] for c in reader.fieldnames or [] if c.startswith("dphi_")]
    return names, rows


def spread(values: list[float]) -> str:
    return f"{100 * statistics.median(values):.0f} % [{100 * min(values):.0f}, {100 * max(values):.0f}]"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("experiment", type=Path)
    args = parser.parse_args()

    cells: dict[str, list[Path]] = defaultdict(list)
    for path in sorted((args.experiment / "runs").glob("*/selection.csv")):
        cells[re.sub(r"-seed\d+$", "", path.parent.name)].append(path)
    print("| runs | seeds | logged transitions | median |λΔΦ| per signal | ratio to the first | targets per signal | choices per signal | targets = larger |ΔΦ| |")
    print("|---|---:|---:|---|---|---|---|---|")
    for cell, paths in cells.items():
        sizes: dict[str, list[float]] = defaultdict(list)
        targets, choices, size_rule = defaultdict(list), defaultdict(list), []
        names: list[str] = []
        count = 0
        for path in paths:
            names, rows = read(path)
            count += len(rows)
            dphi = [[abs(float(r[f"dphi_{n}"])) for n in names] for r in rows]
            for k, n in enumerate(names):
                sizes[n].extend(d[k] for d in dphi)
                targets[n].append(sum(int(r["target"]) == k for r in rows) / len(rows))
                choices[n].append(sum(int(r["choice"]) == k for r in rows) / len(rows))
            larger = [max(range(len(names)), key=lambda k: d[k]) for d in dphi]
            size_rule.append(sum(int(r["target"]) == m for r, m in zip(rows, larger)) / len(rows))
        medians = {n: statistics.median(sizes[n]) for n in names}
        first = medians[names[0]] or 1.0
        print(
            f"| {cell} | {len(paths)} | {count} | "
            + ", ".join(f"{n} {medians[n]:.4g}" for n in names)
            + " | "
            + ", ".join(f"{n} {medians[n] / first:.2f}" for n in names)
            + " | "
            + ", ".join(f"{n} {spread(targets[n])}" for n in names)
            + " | "
            + ", ".join(f"{n} {spread(choices[n])}" for n in names)
            + f" | {spread(size_rule)} |"
        )


if __name__ == "__main__":
    main()
