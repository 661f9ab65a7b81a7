"""The typical size of a potential's difference on visited CartPole transitions, to match signals' sizes.

A study of selection between a good and a bad signal means something only if the bad one does not
win by being larger: Eq. 6 favours the larger |ΔΦ| (`size_rule_probe.py`). This steps Gymnasium's
CartPole-v1 with uniformly random actions (seeded) and prints, for each candidate potential form at
weight 1, the median and mean of |ΔΦ| = |γφ(s′) − φ(s)| over the transitions (γ = 0.95, φ(s′) observed at
a terminal s′, as the gated study's sets). Two signals have equal size when weight × median is equal;
the ratio of the medians is the factor between their weights.

    .native/worker-venv/bin/python scripts/stats/signal_sizes.py
"""

import argparse

import numpy as np
from cartpole_transitions import random_transitions

FORMS = {
    "abs(pole_angle)": lambda s: np.abs(s[:, 2]),
    "abs(pole_angular_velocity)": lambda s: np.abs(s[:, 3]),
    "abs(cart_position)": lambda s: np.abs(s[:, 0]),
    "abs(cart_velocity)": lambda s: np.abs(s[:, 1]),
    "pole_angle * pole_angle": lambda s: s[:, 2] ** 2,
}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--gamma", type=float, default=0.95)
    args = parser.parse_args()

    s, s2 = random_transitions(args.steps, args.seed)
    print(f"{len(s)} random-policy CartPole-v1 transitions (seed {args.seed}), γ = {args.gamma}, terminal φ observed")
    print("| potential at weight 1 | median |ΔΦ| | mean |ΔΦ| |")
    print("|---|---:|---:|")
    for name, form in FORMS.items():
        size = np.abs(args.gamma * form(s2) - form(s))
        print(f"| `{name}` | {np.median(size):.5f} | {np.mean(size):.5f} |")


if __name__ == "__main__":
    main()
