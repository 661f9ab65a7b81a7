"""What Eq. 6's magnitude factor does to a pair of signals of different sizes, on real transitions.

Steps Gymnasium's CartPole-v1 with uniformly random actions (seeded), and for every transition computes
ΔΦᵢ = γφᵢ(s′) − φᵢ(s) of the gated study's misleading set (φ_good = −100|θ|, φ_bad = +300|θ|, γ = 0.95,
the terminal potential observed), then the signal each distance picks for a given TD difference δ:
Eq. 6's |δ − ΔΦᵢ| / (|ΔΦᵢ| + c), the plain |δ − ΔΦᵢ|, and the size rule (the larger |ΔΦᵢ|). Prints the
share of transitions on which each picks the bad signal.

    .native/worker-venv/bin/python scripts/stats/size_rule_probe.py --delta 1.0
"""

import argparse

import numpy as np
from cartpole_transitions import random_transitions


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--delta", type=float, nargs="+", default=[1.0, -1.0, 0.1])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--gamma", type=float, default=0.95)
    parser.add_argument("--c", type=float, default=0.001)
    args = parser.parse_args()

    s, s2 = random_transitions(args.steps, args.seed)
    theta, next_theta = np.abs(s[:, 2]), np.abs(s2[:, 2])
    weights = np.array([-100.0, 300.0])  # good, bad: φᵢ = wᵢ·|θ|
    dphi = args.gamma * next_theta[:, None] * weights - theta[:, None] * weights
    size = np.argmax(np.abs(dphi), axis=1)
    print(f"{len(s)} random-policy CartPole-v1 transitions (seed {args.seed}), γ = {args.gamma}, c = {args.c}")
    print(f"size rule (larger |ΔΦ|) picks bad: {100 * np.mean(size == 1):.1f} %")
    for delta in args.delta:
        eq6 = np.argmin(np.abs(delta - dphi) / (np.abs(dphi) + args.c), axis=1)
        plain = np.argmin(np.abs(delta - dphi), axis=1)
        print(
            f"δ = {delta:+g}: Eq. 6 picks bad on {100 * np.mean(eq6 == 1):.1f} %, "
            f"the plain distance on {100 * np.mean(plain == 1):.1f} %"
        )


if __name__ == "__main__":
    main()
