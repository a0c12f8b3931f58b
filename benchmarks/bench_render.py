"""Frames per second of offscreen Hopper-v5 rendering, per backend and quality.

Each (backend, setting) runs in its own subprocess, because MuJoCo binds its
OpenGL backend (MUJOCO_GL) once per process. A worker makes the env and the
renderer, renders a few warm-up frames (shader compilation), then times
``--frames`` frames (or as many as fit in ``--seconds``) of env.step + render at 480x480 with random actions
(resetting when the hopper falls). Then, under the first working backend,
one 1000-step episode end to end as ``render_policy`` makes it: rollout,
mp4 encoding and filmstrip (``terminate_when_unhealthy=False`` keeps a
random hopper going for the full 1000 steps). Prints markdown tables and
writes benchmarks/results/render.json.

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


def worker(backend: str, setting: str, frames: int, size: int, seconds: float) -> dict:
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
        done = 0
        while done < frames and step_s + render_s < seconds:
            t0 = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()
            t1 = time.perf_counter()
            renderer.render(out=frame)
            t2 = time.perf_counter()
            step_s += t1 - t0
            render_s += t2 - t1
            done += 1
    env.close()
    return {
        "backend": backend,
        "setting": setting,
        "quality": quality,
        "samples": samples,
        "frames": done,
        "size": size,
        "render_fps": done / render_s,
        "step_and_render_fps": done / (step_s + render_s),
        "ms_per_frame": 1000 * render_s / done,
        "gl_renderer": gl_renderer,
        "mujoco": mujoco.__version__,
    }


def episode_worker(backend: str, size: int) -> dict:
    sys.path.insert(0, str(ROOT))
    import tempfile

    import numpy as np

    from hw4lib.render import rollout_frames, save_filmstrip, select_backend, write_mp4

    select_backend(backend)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(1000, 3))
    step = iter(range(1000))

    def policy(obs):  # fixed random actions: same episode every run
        return actions[next(step)]

    t0 = time.perf_counter()
    rollout = rollout_frames(policy, width=size, height=size, max_steps=1000,
                             env_kwargs={"terminate_when_unhealthy": False})
    t1 = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder:
        video = write_mp4(rollout.frames, Path(folder) / "hopper.mp4", fps=50)
        t2 = time.perf_counter()
        save_filmstrip(rollout.frames, Path(folder) / "hopper_filmstrip.png")
        t3 = time.perf_counter()
        mp4_mb = video.stat().st_size / 1e6
    return {"backend": backend, "frames": len(rollout.frames), "size": size,
            "rollout_s": t1 - t0, "mp4_s": t2 - t1, "filmstrip_s": t3 - t2, "total_s": t3 - t0,
            "mp4_MB": mp4_mb}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--size", type=int, default=480)
    parser.add_argument("--seconds", type=float, default=12.0,
                        help="at most this long timing each row (keeps the run under 3 minutes)")
    parser.add_argument("--worker", nargs=2, metavar=("BACKEND", "SETTING"), help=argparse.SUPPRESS)
    parser.add_argument("--episode-worker", metavar="BACKEND", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(*args.worker, args.frames, args.size, args.seconds)))
        return
    if args.episode_worker:
        print(json.dumps(episode_worker(args.episode_worker, args.size)))
        return

    sys.path.insert(0, str(ROOT))
    from hw4lib.render import BACKENDS, probe_backend

    started = time.perf_counter()
    load_before = os.getloadavg()[0]  # the numbers drop when other jobs share the CPUs
    rows = []
    for backend in BACKENDS:
        reason = probe_backend(backend)
        for setting in SETTINGS:
            if reason is not None:
                rows.append({"backend": backend, "setting": setting, "unavailable": reason})
                continue
            argv = ["--worker", backend, setting, "--frames", str(args.frames),
                    "--size", str(args.size), "--seconds", str(args.seconds)]
            rows.append(run_worker(argv, backend=backend, setting=setting))
    working = [b for b in BACKENDS if probe_backend(b) is None]
    # The episode takes ~15 s on two idle cores; skip it when the CPUs are so
    # busy that it would push the run past 3 minutes.
    if working and time.perf_counter() - started < 110:
        episode = run_worker(["--episode-worker", working[0], "--size", str(args.size)], backend=working[0])
    else:
        episode = {"failed": "skipped: no time left"} if working else None

    print(f"Hopper-v5 offscreen rendering at {args.size}x{args.size}, up to {args.frames} frames "
          f"or {args.seconds:.0f} s each, load average {load_before:.1f} at the start "
          f"({os.cpu_count()} CPUs, {platform.processor() or platform.machine()})\n")
    print("| backend | setting | frames | render frames/s | ms/frame | step+render frames/s | GL renderer |")
    print("|---|---|---:|---:|---:|---:|---|")
    for row in rows:
        if "render_fps" in row:
            print(f"| {row['backend']} | {row['setting']} | {row['frames']} | {row['render_fps']:.1f} | "
                  f"{row['ms_per_frame']:.1f} | {row['step_and_render_fps']:.1f} | {row['gl_renderer']} |")
        else:
            print(f"| {row['backend']} | {row['setting']} | - | - | - | - | "
                  f"{row.get('unavailable') or row.get('failed')} |")
    if episode and "total_s" in episode:
        print(f"\nOne 1000-step episode at {args.size}x{args.size} ({episode['backend']}, default quality): "
              f"{episode['frames']} frames, rollout {episode['rollout_s']:.1f} s "
              f"({episode['frames'] / episode['rollout_s']:.0f} frames/s with env creation), "
              f"mp4 {episode['mp4_s']:.1f} s ({episode['mp4_MB']:.1f} MB), "
              f"filmstrip {episode['filmstrip_s']:.1f} s, total {episode['total_s']:.1f} s")
    elif episode:
        print(f"\nEnd-to-end 1000-step episode: {episode.get('failed')}")
    elapsed = time.perf_counter() - started
    print(f"\n({elapsed:.0f} s in all)")

    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        "benchmark": "benchmarks/bench_render.py",
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "cpus": os.cpu_count(),
        "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]},
        "python": platform.python_version(),
        "seconds": elapsed,
        "rows": rows,
        "episode_1000_steps": episode,
    }, indent=2) + "\n")


def run_worker(argv: list[str], **labels: str) -> dict:
    """Run this file in a fresh interpreter (its own MUJOCO_GL) and parse its JSON line."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    proc = subprocess.run([sys.executable, __file__, *argv], env=env, capture_output=True, text=True,
                          timeout=170)
    if proc.returncode != 0:
        tail = proc.stderr.strip().splitlines()[-1:] or [f"exit {proc.returncode}"]
        return {**labels, "failed": tail[0]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    main()
