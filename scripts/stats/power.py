"""Power of the exact Wilcoxon signed-rank test over n paired seeds, by simulation: normal paired
differences shifted by `effect` standard deviations, at level `alpha` (0.05, or 0.05 / m for the
first step of Holm over a family of m). Two-sided by default; `--one-sided` for a directional test, a
gate or a non-inferiority test (whose effect is the true difference plus the margin, in SDs).

    python3 -m venv /tmp/stats && /tmp/stats/bin/pip install scipy numpy
    /tmp/stats/bin/python scripts/stats/power.py --n 10 --family 6
    /tmp/stats/bin/python scripts/stats/power.py --n 40 --family 5 --one-sided --effects 0.3 0.5 0.7 1.0
"""

import argparse

import numpy as np
from scipy import stats


def power(n: int, effect: float, alpha: float, trials: int, one_sided: bool, rng: np.random.Generator) -> float:
    alternative = "greater" if one_sided else "two-sided"
    hits = 0
    for _ in range(trials):
        d = rng.normal(effect, 1.0, n)
        hits += stats.wilcoxon(d, method="exact", alternative=alternative).pvalue < alpha
    return hits / trials


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--n", type=int, default=10)
    parser.add_argument("--family", type=int, default=6)
    parser.add_argument("--trials", type=int, default=4000)
    parser.add_argument("--one-sided", action="store_true")
    parser.add_argument("--effects", type=float, nargs="+", default=[0.5, 1.0, 1.5])
    args = parser.parse_args()
    rng = np.random.default_rng(19)
    sides = "one-sided" if args.one_sided else "two-sided"
    print(f"n = {args.n} paired seeds, {args.trials} simulated studies per cell, normal differences, {sides}")
    print("| shift (SD of the differences) | power at 0.05 | power at 0.05 / family (Holm's first step) |")
    print("|---|---|---|")
    for effect in args.effects:
        a = power(args.n, effect, 0.05, args.trials, args.one_sided, rng)
        b = power(args.n, effect, 0.05 / args.family, args.trials, args.one_sided, rng)
        print(f"| {effect} | {a:.2f} | {b:.2f} |")


if __name__ == "__main__":
    main()
