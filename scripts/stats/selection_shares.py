"""The share of trained transitions each signal was selected for, early and late in training, per seed.

Reads `episodes.csv` of every run `<cell>-<strategy>-seed<N>` in an experiment folder and prints, for
the chosen signal, the median over seeds (and the IQR) of its mean per-episode selection share over
the first and the last episodes. Rows before the first update (all shares 0) are left out.

    python3 scripts/stats/selection_shares.py docs/results/study-cartpole-gated misleading-select bad
"""

import argparse
import csv
import statistics
from pathlib import Path


def quartiles(values: list[float]) -> tuple[float, float, float]:
    q1, median, q3 = statistics.quantiles(values, n=4, method="inclusive")
    return q1, median, q3


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("experiment", type=Path)
    parser.add_argument("prefix", help="the runs' name before -seed<N>, e.g. misleading-select")
    parser.add_argument("signal")
    parser.add_argument("--first", type=int, default=20)
    parser.add_argument("--last", type=int, default=100)
    args = parser.parse_args()

    early, late = [], []
    runs = sorted((args.experiment / "runs").glob(f"{args.prefix}-seed*"))
    for run in runs:
        with open(run / "episodes.csv", newline="") as f:
            rows = [r for r in csv.DictReader(f) if int(r["updates"]) > 0]
        shares = [float(r[f"selected_{args.signal}"]) for r in rows]
        early.append(statistics.fmean(shares[: args.first]))
        late.append(statistics.fmean(shares[-args.last :]))
    for label, values in ((f"first {args.first} episodes", early), (f"last {args.last} episodes", late)):
        q1, median, q3 = quartiles(values)
        print(f"{args.prefix}, {args.signal}, {label}: median {100 * median:.0f} % [{100 * q1:.0f}, {100 * q3:.0f}] over {len(values)} seeds")


if __name__ == "__main__":
    main()
