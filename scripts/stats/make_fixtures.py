"""Writes crates/experiment/tests/fixtures/stats.json: SciPy's exact paired statistics on fixed cases, which
crates/experiment/tests/stats_scipy.rs checks `rewardmux_experiment::stats` against.

    python3 -m venv /tmp/stats && /tmp/stats/bin/pip install scipy numpy
    /tmp/stats/bin/python scripts/stats/make_fixtures.py

Wilcoxon: `scipy.stats.wilcoxon(method="exact")` where the differences have no ties and no zeros, and
otherwise the exact sign-flip permutation distribution of the mid-rank statistic W+
(`scipy.stats.permutation_test`, all 2^n patterns), zeros dropped first (SciPy's zero_method="wilcox").
Sign test: `scipy.stats.binomtest`. Hodges–Lehmann: the median of the Walsh averages, its interval from
the exact null distribution of W+ (the largest k with P(W+ <= k - 1) <= 0.025).
"""

import json
import pathlib

import numpy as np
import scipy
from scipy import stats

ROOT = pathlib.Path(__file__).resolve().parents[2]
OUT = ROOT / "crates/experiment/tests/fixtures/stats.json"


def w_plus(x):
    ranks = stats.rankdata(np.abs(x))
    return float(ranks[x > 0].sum())


def wilcoxon_p(d):
    d = np.asarray(d, dtype=float)
    nonzero = d[d != 0]
    if len(np.unique(np.abs(nonzero))) == len(nonzero) and len(nonzero) == len(d):
        return float(stats.wilcoxon(d, method="exact").pvalue), "scipy.stats.wilcoxon(method='exact')"
    result = stats.permutation_test(
        (nonzero,), w_plus, permutation_type="samples", n_resamples=np.inf, alternative="two-sided"
    )
    return float(result.pvalue), "scipy.stats.permutation_test (exact sign flips of mid-ranks)"


def hodges_lehmann(d, level=0.95):
    d = np.asarray(d, dtype=float)
    n = len(d)
    walsh = np.sort([(d[i] + d[j]) / 2 for i in range(n) for j in range(i, n)])
    estimate = float(np.median(walsh))
    # The exact null distribution of W+ without ties, counted here by convolution (independently of
    # the Rust code's doubled-rank counting): P(W+ <= w) for w = 0, 1, ...
    counts = np.zeros(n * (n + 1) // 2 + 1)
    counts[0] = 1
    for r in range(1, n + 1):
        counts[r:] = counts[r:] + counts[: len(counts) - r].copy()
    cdf = np.cumsum(counts) / counts.sum()
    below = [w for w in range(len(cdf)) if cdf[w] <= (1 - level) / 2]
    if not below:
        return estimate, None
    w = below[-1]
    return estimate, [float(walsh[w]), float(walsh[len(walsh) - 1 - w])]


def case(name, d):
    p, source = wilcoxon_p(d)
    positive, negative = int((np.asarray(d) > 0).sum()), int((np.asarray(d) < 0).sum())
    sign_p = float(stats.binomtest(positive, positive + negative, 0.5).pvalue) if positive + negative else 1.0
    estimate, interval = hodges_lehmann(d)
    return {
        "name": name,
        "differences": [float(x) for x in d],
        "wilcoxon_p": p,
        "wilcoxon_source": source,
        "w_plus": w_plus(np.asarray(d, dtype=float)[np.asarray(d) != 0]),
        "sign_p": sign_p,
        "hl_estimate": estimate,
        "hl_interval": interval,
    }


def main():
    rng = np.random.default_rng(19)
    cases = [
        case("five agreeing", [3.0, 1.0, 4.0, 1.5, 5.0]),
        case("ten mixed", [1.2, -0.4, 2.5, 3.1, -1.7, 0.9, 4.4, -2.2, 5.0, 0.3]),
        case("twenty shifted normal", list(np.round(rng.normal(0.5, 1.0, 20), 6))),
        case("twenty normal, another draw", list(np.round(rng.normal(0.0, 1.0, 20), 6))),
        case("twenty with ties and zeros", [3, -3, 0, 2, 2, -1, 5, 0, 4, -4, 1, 1, 6, -2, 7, 3, 8, -5, 9, 2]),
        case("twelve episode counts", [-120, -40, 35, -300, -80, 0, -15, -60, -200, 90, -45, -5]),
    ]
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"scipy": scipy.__version__, "cases": cases}, indent=1) + "\n")
    print(f"wrote {OUT} ({len(cases)} cases)")


if __name__ == "__main__":
    main()
