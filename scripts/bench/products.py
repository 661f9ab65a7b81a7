"""What stacking twin critics into one product per layer would save, measured before building it.

    .native/pyenv/bin/python scripts/bench/stacking.py        # after scripts/bench/compare.sh made the venv

Times, on one thread of libtorch (PyTorch's, the same MKL that rewardmux links), each product of one
TD3/SAC critic update on Pendulum's 2x256 critics at batch 64 done twice as two products (what rewardmux
does: one per critic) against once as one stacked product: the first layer as one `addmm` of the shared
input with both critics' weights side by side, the others as one `bmm` over a stack of two. Both
arithmetics (rewardmux's portable default and native) are timed, each in its own child process, since
MKL and ATen read their switches once. Prints a Markdown table; timings are noisy, compare rows of one run.
"""

import os
import subprocess
import sys
import time

PORTABLE = {"MKL_CBWR": "COMPATIBLE", "ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2"}
BATCH, WIDTH, INPUTS = 64, 256, 4


def microseconds(fn, calls=300, rounds=5):
    fn()
    times = []
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        times.append((time.perf_counter() - start) / calls)
    return sorted(times)[rounds // 2] * 1e6


def rows():
    """(product, two products µs, one stacked µs) for each kind of product of a critic update."""
    import torch

    torch.set_num_threads(1)
    b, w, i = BATCH, WIDTH, INPUTS
    r = torch.randn
    x0, w0, w0_both, b0, b0_both = r(b, i), r(w, i), r(2 * w, i), r(w), r(2 * w)
    out0, out0_both = torch.empty(b, w), torch.empty(b, 2 * w)
    x, wt, out = r(b, w), r(w, w), torch.empty(b, w)
    xs, ws, outs = r(2, b, w), r(2, w, w), torch.empty(2, b, w)
    g, grad_w = r(b, w), torch.empty(w, w)
    gs, grad_ws = r(2, b, w), torch.empty(2, w, w)
    return [
        (
            f"first layer forward {b}x{i}x{w}",
            microseconds(lambda: [torch.addmm(b0, x0, w0.t(), out=out0) for _ in range(2)]),
            microseconds(lambda: torch.addmm(b0_both, x0, w0_both.t(), out=out0_both)),
        ),
        (
            f"hidden layer forward {b}x{w}x{w}",
            microseconds(lambda: [torch.mm(x, wt.t(), out=out) for _ in range(2)]),
            microseconds(lambda: torch.bmm(xs, ws.transpose(1, 2), out=outs)),
        ),
        (
            f"hidden weight gradient {w}x{b}x{w}",
            microseconds(lambda: [torch.mm(g.t(), x, out=grad_w) for _ in range(2)]),
            microseconds(lambda: torch.bmm(gs.transpose(1, 2), xs, out=grad_ws)),
        ),
        (
            f"hidden input gradient {b}x{w}x{w}",
            microseconds(lambda: [torch.mm(g, wt, out=out) for _ in range(2)]),
            microseconds(lambda: torch.bmm(gs, ws, out=outs)),
        ),
    ]


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        for name, two, one in rows():
            print(f"{name}\t{two}\t{one}")
        return
    print("| arithmetic | product (m x k x n) | two products, µs | one stacked, µs | stacked / two |")
    print("|---|---|---:|---:|---:|")
    for arithmetic in ["portable", "native"]:
        env = {k: v for k, v in os.environ.items() if k not in PORTABLE}
        if arithmetic == "portable":
            env.update(PORTABLE)
        out = subprocess.run([sys.executable, __file__, "--child"], env=env, check=True, capture_output=True, text=True)
        for line in out.stdout.splitlines():
            name, two, one = line.split("\t")
            print(f"| {arithmetic} | {name} | {float(two):.1f} | {float(one):.1f} | {float(one) / float(two):.2f} |")


main()
