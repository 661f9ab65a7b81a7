"""The matrix products of an update, timed apart: how their layout changes their cost, and what stacking
twin critics into one product per layer would save, measured before building it.

    .native/pyenv/bin/python scripts/bench/products.py        # after scripts/bench/compare.sh made the venv

Layouts: each 64x256x256 product of a 2x256 update with both operands as they are (what `bench updates`
timed for its bound before 2595388) and as the update stores them (input · Wᵀ forward, gᵀ · input weight
gradient, on transposed views). Stacking: times, on one thread of libtorch (PyTorch's, the same MKL that rewardmux links), each product of one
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

from arithmetic import PORTABLE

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


def layout_rows():
    """(product, plain µs, as the update stores it µs) for the 64x256x256 products of a 2x256 update."""
    import torch

    torch.set_num_threads(1)
    b, w = BATCH, WIDTH
    x, weights, out = torch.randn(b, w), torch.randn(w, w), torch.empty(b, w)
    g, g_rows, grad_w = torch.randn(b, w), torch.randn(w, b), torch.empty(w, w)
    weights_t = torch.randn(w, w).t()
    return [
        (
            "forward, input · Wᵀ",
            microseconds(lambda: torch.mm(x, weights, out=out)),
            microseconds(lambda: torch.mm(x, weights_t, out=out)),
        ),
        (
            "weight gradient, gᵀ · input",
            microseconds(lambda: torch.mm(g_rows, x, out=grad_w)),
            microseconds(lambda: torch.mm(g.t(), x, out=grad_w)),
        ),
    ]


def child(kind):
    for name, first, second in (rows() if kind == "stacking" else layout_rows()):
        print(f"{name}\t{first}\t{second}")


def table(kind, header):
    print(header)
    print("|---|---|---:|---:|---:|")
    for arithmetic in ["portable", "native"]:
        env = {k: v for k, v in os.environ.items() if k not in PORTABLE}
        if arithmetic == "portable":
            env.update(PORTABLE)
        command = [sys.executable, __file__, "--child", kind]
        out = subprocess.run(command, env=env, check=True, capture_output=True, text=True)
        for line in out.stdout.splitlines():
            name, first, second = line.split("\t")
            ratio = float(second) / float(first)
            print(f"| {arithmetic} | {name} | {float(first):.1f} | {float(second):.1f} | {ratio:.2f} |")
    print()


def main():
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        child(sys.argv[2])
        return
    table("layout", "| arithmetic | product 64x256x256 | plain, µs | as the update stores it, µs | ratio |")
    table("stacking", "| arithmetic | product (m x k x n) | two products, µs | one stacked, µs | stacked / two |")


main()
