"""What this machine is and what it resolves a config's "auto" choices to.

A config states what was asked (``update_path='auto'``, ``matmul='auto'``, ``device='auto'``); the run
records what this machine took (``resolve_route``, written into the run's config.json when it starts), so the
same ``TD3Config()`` is the same object on every machine and a run continues on the route it started on.
The one reader of /proc/cpuinfo lives here too, with what a run records of where and with what it ran.
"""

from __future__ import annotations

import functools
import os
import platform
import socket
import subprocess
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch

from .config import DDPGConfig
from .errors import UsageError


@functools.cache
def cpu_info() -> dict[str, str]:
    """The first processor's fields of /proc/cpuinfo ("model name", "cpu family", "flags", ...); {} where it
    cannot be read (not Linux). Read once: the CPU does not change under a running process."""
    info: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                info.setdefault(key.strip(), value.strip())
    except OSError:
        return {}
    return info


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), else what ``platform`` knows: speeds differ by CPU, not by host."""
    return cpu_info().get("model name") or platform.processor() or platform.machine()


def cpu_flags() -> set[str] | None:
    """The CPU's feature flags from /proc/cpuinfo; None where it cannot be read (not Linux)."""
    info = cpu_info()
    flags = info.get("flags", info.get("Features"))  # x86, ARM
    return None if flags is None else set(flags.split())


def onednn_pays() -> bool:
    """Whether this CPU is one where oneDNN's float32 products were measured to beat torch's BLAS: AMD's Zen 5
    (family 26) with AVX-512, where MKL runs its AVX2 kernels (a 256³ product 2.1x faster in oneDNN, 2026-12-24,
    docs/speed.md). On the AVX-512 EPYC of 2026-12-21 (family not recorded) oneDNN was 4% slower over an update;
    other CPU kinds are not measured, so they keep torch's BLAS."""
    info = cpu_info()
    return info.get("vendor_id") == "AuthenticAMD" and info.get("cpu family") == "26" \
        and "avx512f" in (cpu_flags() or set())


# oneDNN's fixed cost per product (about 20 µs) outweighs its faster kernels on narrow layers: on Zen 5 a TD3
# update on BLAS took 0.51 ms against 0.97 at 16-16 (batch 16) and 1.16 against 1.54 at 64-64, on oneDNN 1.93
# against 2.19 at 128-128 and 4.78 against 6.91 at 256-256 (batch 256; bench_routes, 2026-12-24, docs/speed.md)
ONEDNN_MIN_WIDTH = 128


def resolve_route(config: DDPGConfig, device_type: str = "cpu") -> DDPGConfig:
    """``config`` with its "auto" route taken on this machine: the hand-derived update for float32 (autograd for
    bfloat16), its products on oneDNN where that pays (``onednn_pays``, on the CPU, every hidden layer at least
    ONEDNN_MIN_WIDTH wide), else torch's BLAS; the autograd path always multiplies on BLAS. A config that names
    its route keeps it (a run continues on the route its config.json records)."""
    path = config.update_path
    if path == "auto":
        path = "manual" if config.update_dtype == "float32" else "autograd"
    matmul = config.matmul
    if path == "autograd":
        matmul = "blas"  # nn.Linear's products
    elif matmul == "auto":
        wide = min(config.hidden_sizes) >= ONEDNN_MIN_WIDTH
        matmul = "onednn" if device_type == "cpu" and wide and onednn_pays() else "blas"
    return replace(config, update_path=path, matmul=matmul)


def resolve_device(name: str) -> torch.device:
    """'cpu', 'cuda', or 'auto' (CUDA when this machine has it, else the CPU)."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise UsageError("device 'cuda' was asked for, but torch sees no CUDA device on this machine "
                         f"({socket.gethostname()}); use --device cpu or auto")
    return torch.device(name)


def device_type(name: str) -> str:
    """What a device setting means on this machine ('auto' resolved), without refusing a missing CUDA."""
    return ("cuda" if torch.cuda.is_available() else "cpu") if name == "auto" else name


def device_record(device: torch.device) -> str:
    """How metadata.json names a device: 'cpu', or the CUDA card's name."""
    return torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"


def bf16_warning(agent_config: DDPGConfig, device: torch.device) -> str | None:
    """One warning line when bfloat16 updates were chosen on a CPU without bfloat16 matrix units, else None."""
    if agent_config.update_dtype != "bfloat16" or device.type != "cpu":
        return None
    flags = cpu_flags()
    if flags is None or flags & {"amx_bf16", "avx512_bf16"}:
        return None
    return ("warning: update_dtype=bfloat16 on a CPU without bfloat16 matrix units (no amx_bf16 or avx512_bf16 in "
            "/proc/cpuinfo): the update is likely about 4x slower than float32 here (on such a Xeon a bfloat16 "
            "matrix product ran at 16 GFLOP/s against 70 in float32)")


# ---- provenance: what a run records of the code and the machine -------------------------
def git_commit() -> str:
    """The checkout's commit, or "unknown" outside a git checkout (an installed package, the single .py)."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def machine_record(torch_threads: int) -> dict[str, Any]:
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpu": cpu_model(), "cpus": os.cpu_count(), "torch_threads": torch_threads, "host": socket.gethostname()}


def versions_record(**more: str) -> dict[str, Any]:
    try:  # optional: the Lunar Lander fallback trains without MuJoCo
        import mujoco
        mujoco_version = mujoco.__version__
    except ImportError:
        mujoco_version = None
    return {"python": platform.python_version(), "torch": torch.__version__, **more,
            "gymnasium": gymnasium.__version__, "mujoco": mujoco_version, "numpy": np.__version__}
