"""Frames per second of offscreen Hopper-v5 rendering, per backend and quality.

Each (backend, setting) runs in its own subprocess, because MuJoCo binds its
OpenGL backend (MUJOCO_GL) once per process. A worker makes the env and the
renderer, renders a few warm-up frames (shader compilation), then times
``--frames`` frames of env.step + render at 480x480 with random actions
(resetting when the hopper falls). Prints a markdown table and writes
benchmarks/results/render.json.

    python benchmarks/bench_render.py [--frames 200] [--size 480]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "render.json"

# name -> (quality, samples); see hw4lib.render.OffscreenRenderer
SETTINGS = {
    "default": (False, None),  # no shadows, reflections or multisampling
    "no shadows, 4x MSAA": (False, 4),  # what multisampling alone costs
    "quality=True": (True, None),  # MuJoCo's defaults: shadows, reflections, 4x MSAA
}


def worker(backend: str, setting: str, frames: int, size: int) -> dict:
    sys.path.insert(0, str(ROOT))
    from hw4lib.render import OffscreenRenderer, select_backend

    select_backend(backend)
    import gymnasium as gym
    import mujoco
    import numpy as np

    quality, samples = SETTINGS[setting]
    env = gym.make("Hopper-v5")
    env.reset(seed=0)
    env.action_space.seed(0)
    with OffscreenRenderer(env, size, size, quality=quality, samples=samples) as renderer:
        try:
            from OpenGL import GL

            gl_renderer = GL.glGetString(GL.GL_RENDERER).decode()
        except Exception as err:  # only a label for the table
            gl_renderer = f"unknown ({type(err).__name__})"
        frame = np.empty((size, size, 3), dtype=np.uint8)
        for _ in range(5):
            renderer.render(out=frame)
        step_s = render_s = 0.0
        for _ in range(frames):
            t0 = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()
            t1 = time.perf_counter()
            renderer.render(out=frame)
            t2 = time.perf_counter()
            step_s += t1 - t0
            render_s += t2 - t1
    env.close()
    return {
        "backend": backend,
        "setting": setting,
        "quality": quality,
        "samples": samples,
        "frames": frames,
        "size": size,
        "render_fps": frames / render_s,
        "step_and_render_fps": frames / (step_s + render_s),
        "ms_per_frame": 1000 * render_s / frames,
        "gl_renderer": gl_renderer,
        "mujoco": mujoco.__version__,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--size", type=int, default=480)
    parser.add_argument("--worker", nargs=2, metavar=("BACKEND", "SETTING"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(*args.worker, args.frames, args.size)))
        return

    sys.path.insert(0, str(ROOT))
    from hw4lib.render import BACKENDS, probe_backend

    started = time.perf_counter()
    rows = []
    for backend in BACKENDS:
        reason = probe_backend(backend)
        for setting in SETTINGS:
            if reason is not None:
                rows.append({"backend": backend, "setting": setting, "unavailable": reason})
                continue
            env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
            proc = subprocess.run(
                [sys.executable, __file__, "--worker", backend, setting,
                 "--frames", str(args.frames), "--size", str(args.size)],
                env=env, capture_output=True, text=True, timeout=170,
            )
            if proc.returncode != 0:
                tail = proc.stderr.strip().splitlines()[-1:] or [f"exit {proc.returncode}"]
                rows.append({"backend": backend, "setting": setting, "failed": tail[0]})
            else:
                rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))

    print(f"Hopper-v5 offscreen rendering at {args.size}x{args.size}, {args.frames} frames each "
          f"({os.cpu_count()} CPUs, {platform.processor() or platform.machine()})\n")
    print("| backend | setting | render frames/s | ms/frame | step+render frames/s | GL renderer |")
    print("|---|---|---:|---:|---:|---|")
    for row in rows:
        if "render_fps" in row:
            print(f"| {row['backend']} | {row['setting']} | {row['render_fps']:.1f} | "
                  f"{row['ms_per_frame']:.1f} | {row['step_and_render_fps']:.1f} | {row['gl_renderer']} |")
        else:
            print(f"| {row['backend']} | {row['setting']} | - | - | - | "
                  f"{row.get('unavailable') or row.get('failed')} |")
    elapsed = time.perf_counter() - started
    print(f"\n({elapsed:.0f} s in all)")

    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        "benchmark": "benchmarks/bench_render.py",
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "cpus": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
        "python": platform.python_version(),
        "seconds": elapsed,
        "rows": rows,
    }, indent=2) + "\n")


if __name__ == "__main__":
    main()
