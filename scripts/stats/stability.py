#!/usr/bin/env python3
"""The stability criterion of a base agent, per seed, from an experiment's raw episodes.csv files.

A seed is stable when the mean return of its last ``--last`` episodes is at least ``--reach`` and its
50-episode moving average, once it first reaches ``--reach``, never falls below ``--floor`` again (a seed
that never reaches it is not stable). A candidate (cell) passes when at least ``--need`` of its seeds
are stable. The moving average is the report's: full windows only, the first at episode 50.

    python3 scripts/stats/stability.py docs/results/pilot-stable-zoo --reach 475 --floor 200 --need 9

Standard library only, so it runs wherever the runs are.
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import re
import statistics
import sys

WINDOW = 50
RUN_NAME = re.compile(r"^(?P<cell>.+)-(?P<strategy>[a-z]+)-seed(?P<seed>\d+)$")


def moving_average(returns: list[float], window: int = WINDOW) -> list[float]:
    """Entry k is the mean of returns k … k + window − 1 (episode k + window, 1-based)."""
    if len(returns) < window:
        return []
    total = sum(returns[:window])
    out = [total / window]
    for k in range(window, len(returns)):
        total += returns[k] - returns[k - window]
        out.append(total / window)
    return out


def seed_row(returns: list[float], reach: float, floor: float, last: int) -> dict:
    ma = moving_average(returns)
    first = next((k for k, v in enumerate(ma) if v >= reach), None)
    after = min(ma[first:]) if first is not None else None
    tail = statistics.fmean(returns[-last:]) if len(returns) >= last else float("nan")
    stable = first is not None and after is not None and after >= floor and tail >= reach
    return {
        "episodes": len(returns),
        "first_reach": None if first is None else first + WINDOW,
        "min_after": after,
        "last_mean": tail,
        "mean_return": statistics.fmean(returns) if returns else float("nan"),
        "stable": stable,
    }


def read_returns(path: pathlib.Path) -> list[float]:
    text = path.read_text()
    # A run still training may be halfway through writing its last row: only whole lines count.
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines.pop()
    return [float(row["env_return"]) for row in csv.DictReader(lines)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("experiment", type=pathlib.Path, help="the experiment's --out folder")
    parser.add_argument("--reach", type=float, default=475.0)
    parser.add_argument("--floor", type=float, default=200.0)
    parser.add_argument("--last", type=int, default=100)
    parser.add_argument("--need", type=int, default=9, help="stable seeds a candidate needs")
    parser.add_argument("--episodes", type=int, help="refuse runs with fewer episodes (unfinished)")
    args = parser.parse_args()
    runs = sorted((args.experiment / "runs").glob("*/episodes.csv"))
    if not runs:
        print(f"no runs under {args.experiment / 'runs'}", file=sys.stderr)
        return 2
    cells: dict[tuple[str, str], list[tuple[int, dict]]] = {}
    for path in runs:
        match = RUN_NAME.match(path.parent.name)
        if not match:
            continue
        row = seed_row(read_returns(path), args.reach, args.floor, args.last)
        if args.episodes is not None and row["episodes"] < args.episodes:
            print(f"{path.parent.name}: {row['episodes']} of {args.episodes} episodes, unfinished", file=sys.stderr)
            return 2
        cells.setdefault((match["cell"], match["strategy"]), []).append((int(match["seed"]), row))
    print(f"stable: last-{args.last} mean ≥ {args.reach:g} and no 50-episode mean below {args.floor:g} after")
    print(f"first reaching {args.reach:g}; a candidate passes with ≥ {args.need} stable seeds\n")
    for (cell, strategy), seeds in sorted(cells.items()):
        stable = sum(row["stable"] for _, row in seeds)
        verdict = "passes" if stable >= args.need else "fails"
        median = statistics.median(row["mean_return"] for _, row in seeds)
        print(f"## {cell}/{strategy}: {stable} of {len(seeds)} seeds stable, {verdict}; median mean return {median:.2f}")
        print("| seed | episodes | first reach | min after | last mean | mean return | stable |")
        print("|---|---|---|---|---|---|---|")
        for seed, row in sorted(seeds):
            first = "never" if row["first_reach"] is None else str(row["first_reach"])
            after = "–" if row["min_after"] is None else f"{row['min_after']:.2f}"
            print(
                f"| {seed} | {row['episodes']} | {first} | {after} | {row['last_mean']:.2f} | "
                f"{row['mean_return']:.2f} | {'yes' if row['stable'] else 'no'} |"
            )
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
