"""One float32 matrix product, 256 x 256 x 256, on one thread, through each library a contender uses.

torch's ``mm`` (MKL in the x86 wheels), oneDNN's linear (``torch.ops.mkldnn._linear_pointwise``, what the
manual path's ``matmul='onednn'`` calls, with and without its fused ReLU), XLA's dot (JAX, what SBX's
networks compile to) and numpy's (OpenBLAS). On a CPU where MKL dispatches to AVX2 kernels (AMD's) and
oneDNN to AVX-512 ones, the two differ by about 2x: the measurement behind ``config.onednn_pays``.
Needs JAX for its row (``requirements-bench.txt``); pin it: ``taskset -c 0 .venv/bin/python benchmarks/bench_gemm.py``.
"""

import os
import sys
import time
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from hw4lib.config import cpu_info  # noqa: E402
from hw4lib.runs import cpu_model  # noqa: E402

N = 256


def seconds(f, n: int = 400) -> float:
    for _ in range(30):
        f()
    start = time.perf_counter()
    for _ in range(n):
        f()
    return (time.perf_counter() - start) / n


def main() -> None:
    torch.set_num_threads(1)
    x, w, b = torch.randn(N, N), torch.randn(N, N), torch.randn(N)
    linear = torch.ops.mkldnn._linear_pointwise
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
    print(f"CPU: {cpu_model()} (family {cpu_info().get('cpu family', '?')}), one thread; {N}³ float32 product, {2 * N ** 3 / 1e6:.1f} MFLOP\n")
    print("| library | µs | GFLOP/s |\n|---|---|---|")
    for name, f in rows.items():
        t = seconds(f)
        print(f"| {name} | {t * 1e6:.0f} | {2 * N ** 3 / t / 1e9:.0f} |")


if __name__ == "__main__":
    main()
