"""One float32 matrix product, 256 x 256 x 256, on one thread, through each library a contender uses.

torch's ``mm`` (MKL in the x86 wheels), oneDNN's linear (``torch.ops.mkldnn._linear_pointwise``, what the
manual path's ``matmul='onednn'`` calls, with and without its fused ReLU), XLA's dot (JAX, what SBX's
networks compile to) and numpy's (OpenBLAS). On a CPU where MKL dispatches to AVX2 kernels (AMD's) and
oneDNN to AVX-512 ones, the two differ by about 2x: the measurement behind ``onednn_pays``.
Needs JAX for its row (``requirements-bench.txt``); pin it. Prints a markdown table with the CPU model and
writes benchmarks/results/gemm.json.

    taskset -c 0 .venv/bin/python benchmarks/bench_gemm.py [--reps 400] [--quick] [--out F]
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
import torch  # noqa: E402

import record  # noqa: E402  (this folder is on sys.path: the script's own)

N = 256


def seconds(f: Callable[[], object], n: int = 400) -> float:
    for _ in range(min(30, n)):
        f()
    start = time.perf_counter()
    for _ in range(n):
        f()
    return (time.perf_counter() - start) / n


def contenders() -> dict[str, Callable[[], object]]:
    """name -> one 256³ product through that library (XLA's only where JAX is installed)."""
    x, w, b = torch.randn(N, N), torch.randn(N, N), torch.randn(N)
    linear = torch.ops.mkldnn._linear_pointwise  # torch's op, the one hw4lib's oneDNN route calls
    rows = {"torch.mm (MKL)": lambda: torch.mm(x, w),
            "torch.addmm (MKL, bias)": lambda: torch.addmm(b, x, w),
            "oneDNN linear (bias)": lambda: linear(x, w, b, "none", [], ""),
            "oneDNN linear (bias, ReLU)": lambda: linear(x, w, b, "relu", [], "")}
    try:
        import jax
        jax.config.update("jax_platforms", "cpu")
        dot = jax.jit(lambda p, q: p @ q)
        xj, wj = jax.numpy.asarray(x.numpy()), jax.numpy.asarray(w.numpy())
        rows["XLA dot (JAX)"] = lambda: dot(xj, wj).block_until_ready()
    except ImportError:
        print("(no JAX: pip install -r requirements-bench.txt for its row)")
    xn, wn = x.numpy(), w.numpy()
    rows["numpy dot"] = lambda: xn @ wn
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--reps", type=int, default=400, help="timed products per library (default: 400)")
    parser.add_argument("--quick", action="store_true", help="20 products each: a check that it runs")
    parser.add_argument("--out", type=Path, default=record.RESULTS / "gemm.json",
                        help="JSON file (default: benchmarks/results/gemm.json)")
    args = parser.parse_args(argv)
    reps = 20 if args.quick else args.reps
    torch.set_num_threads(1)
    cpu, rows = record.cpu(), contenders()
    print(f"CPU: {cpu['model']} (family {cpu['family'] or '?'}), one thread; {N}³ float32 product, "
          f"{2 * N ** 3 / 1e6:.1f} MFLOP\n")
    print("| library | µs | GFLOP/s |\n|---|---|---|")
    found = {}
    for name, f in rows.items():
        t = seconds(f, reps)
        found[name] = {"us": t * 1e6, "gflops": 2 * N ** 3 / t / 1e9}
        print(f"| {name} | {found[name]['us']:.0f} | {found[name]['gflops']:.0f} |")
    versions = {"torch": torch.__version__}
    try:
        import jax
        versions["jax"] = jax.__version__
    except ImportError:
        versions["jax"] = None
    record.write(args.out, __file__, {"n": N, "threads": 1, "reps": reps, "versions": versions, "rows": found})


if __name__ == "__main__":
    main()
