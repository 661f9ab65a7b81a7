"""Two builds' `rewardmux bench updates` rows side by side, in interleaved rounds (A, B, A, B, ...), so
that a machine whose speed drifts within minutes slows both alike; per build, the median over rounds of
each row's updates/s, of its time over its agent's `none` row, and of the microseconds it adds to `none`.

    python3 scripts/bench/updates_ab.py OLD_BINARY NEW_BINARY [--rounds 6] [--seconds 1]
        [--only "4-64-64-2 select"]

Both binaries must have `bench updates --only` (00da0f3 or later). Standard library only.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess


def rows(binary: str, seconds: float, only: str | None) -> dict[str, float]:
    command = [binary, "bench", "updates", "--json", "--seconds", str(seconds)]
    if only:
        command += ["--only", only]
    out = subprocess.run(command, check=True, capture_output=True, text=True).stdout
    return {row["name"]: row["updates_per_s"] for row in json.loads(out)}


def baseline_of(name: str, rates: dict[str, float]) -> float:
    """The rate of the `none` row of `name`'s agent (rows are named "<agent> <strategy label>")."""
    agents = [row[: -len(" none")] for row in rates if row.endswith(" none")]
    return rates[max((a for a in agents if name.startswith(a + " ")), key=len) + " none"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("old")
    parser.add_argument("new")
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--seconds", type=float, default=1.0)
    parser.add_argument("--only")
    args = parser.parse_args()
    runs: dict[str, list[dict[str, float]]] = {args.old: [], args.new: []}
    for round_ in range(args.rounds):
        for binary in (args.old, args.new):
            runs[binary].append(rows(binary, args.seconds, args.only))
            rates = runs[binary][-1]
            print(f"round {round_ + 1} {binary}: " + ", ".join(f"{n} {r:.0f}" for n, r in rates.items()))
    print("\n| build | row | updates/s (median) | vs none | µs over none |\n|---|---|---:|---:|---:|")
    for binary, rounds in runs.items():
        for name in rounds[0]:
            rate = statistics.median(r[name] for r in rounds)
            ratio = statistics.median(baseline_of(name, r) / r[name] for r in rounds)
            added = statistics.median(1e6 / r[name] - 1e6 / baseline_of(name, r) for r in rounds)
            print(f"| {binary} | {name} | {rate:.0f} | {ratio:.3f} | {added:.2f} |")


if __name__ == "__main__":
    main()
