"""Wall time of filming a trained run offscreen: the full-rate path against render_run's every k-th step.

One episode of the run's trained agent (deterministic, from its first evaluation start state, under
its numerics) at ``--size`` x ``--size``, three ways, each in its own subprocess (MuJoCo binds its
OpenGL backend, MUJOCO_GL, once per process):

* full rate: ``render._film_env`` + ``rollout.run_episode(frame_every=1)`` + ``write_mp4`` at 1/dt
  frames/s, a frame before every env step (what rendering did before render_run filmed every k-th);
* every k-th: the same with k = round(1 / (fps dt)), the default (fps 25: every 5th step of Hopper);
* ``render_run``: the same episode end to end as the CLI makes it (agent loading, mp4, filmstrip PNG).

Prints wall seconds (env and GL context, rollout with frames, mp4), frames, frames/s, the video's
duration and the episode's simulated time (length * dt), the CPU model and whether it has AMX-bf16,
and writes benchmarks/results/render.json.

    python benchmarks/bench_render.py [RUN_DIR] [--size 480] [--fps 25] [--backend egl|osmesa]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "render.json"
MODES = ("full rate", "every k-th", "render_run")


def cpu() -> dict:
    """The CPU model and whether it multiplies bf16 in AMX tiles (from /proc/cpuinfo; Linux only)."""
    model, flags = platform.processor() or platform.machine(), set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and model in ("", platform.machine(), platform.processor()):
                model = value.strip()
            elif key.strip() == "flags" and not flags:
                flags = set(value.split())
    except OSError:
        return {"model": model, "amx_bf16": None}
    return {"model": model, "amx_bf16": "amx_bf16" in flags}


def worker(mode: str, run_dir: str, size: int, fps: float, backend: str | None) -> dict:
    sys.path.insert(0, str(ROOT))
    from hw4lib import render

    chosen = render.select_backend(backend)  # before anything imports mujoco
    from hw4lib.rollout import deterministic, evaluation_seeds, numerics, run_episode
    from hw4lib.runs import load_agent, read_train_config

    cfg = read_train_config(run_dir)
    seed = evaluation_seeds(cfg.seed, 1)[0]  # the episode render_run films by default
    with tempfile.TemporaryDirectory() as folder:
        video = Path(folder) / "hopper.mp4"
        if mode == "render_run":
            t0 = time.perf_counter()
            (result,) = render.render_run(run_dir, video, width=size, height=size, fps=fps, backend=backend)
            total = time.perf_counter() - t0
            return {"mode": mode, "backend": chosen, "seed": result["seed"], "return": result["return"],
                    "length": result["length"], "frames": result["frames"], "video_fps": result["fps"],
                    "dt": _dt(cfg),
                    "total_s": total, "mp4_MB": video.stat().st_size / 1e6}
        t0 = time.perf_counter()
        agent = load_agent(run_dir)
        env = render._film_env(cfg.env_id, size, size, quality=False)
        t1 = time.perf_counter()
        try:
            dt = env.unwrapped.dt
            every = 1 if mode == "full rate" else max(1, round(1 / (fps * dt)))
            with numerics(cfg):
                episode = run_episode(env, deterministic(agent), seed, frame_every=every)
            t2 = time.perf_counter()
        finally:
            env.close()
        render.write_mp4(episode.frames, video, fps=1 / (every * dt))
        t3 = time.perf_counter()
        return {"mode": mode, "backend": chosen, "seed": seed, "return": episode.episode_return,
                "length": episode.length, "frames": len(episode.frames), "video_fps": 1 / (every * dt), "dt": dt,
                "setup_s": t1 - t0, "rollout_s": t2 - t1, "mp4_s": t3 - t2, "total_s": t3 - t0,
                "mp4_MB": video.stat().st_size / 1e6}


def _dt(cfg) -> float:
    """The env's control step, without rendering (only render_run's row needs it looked up)."""
    from hw4lib.envs import make_env

    env = make_env(cfg.env_id)
    try:
        return env.unwrapped.dt
    finally:
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", nargs="?", type=Path, default=ROOT / "results" / "td3" / "seed0",
                        help="a trained run folder (default: results/td3/seed0)")
    parser.add_argument("--size", type=int, default=480, help="frame width and height in pixels (default: 480)")
    parser.add_argument("--fps", type=float, default=25.0, help="render_run's --fps (default: 25)")
    parser.add_argument("--backend", choices=["egl", "osmesa"], default=None,
                        help="OpenGL backend (default: MUJOCO_GL if set, else EGL, then OSMesa)")
    parser.add_argument("--json", type=Path, default=RESULTS, help=f"results file (default: {RESULTS.relative_to(ROOT)})")
    parser.add_argument("--worker", choices=MODES, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker, str(args.run_dir), args.size, args.fps, args.backend)))
        return
    if not (args.run_dir / "config.json").exists():
        parser.error(f"{args.run_dir} is not a run folder (no config.json); train one or name another")

    started = time.perf_counter()
    load_before = os.getloadavg()[0]  # the numbers drop when other jobs share the CPUs
    rows = [run_worker(["--worker", mode, str(args.run_dir), "--size", str(args.size), "--fps", str(args.fps)]
                       + (["--backend", args.backend] if args.backend else []), mode=mode) for mode in MODES]
    processor = cpu()

    print(f"Filming {args.run_dir} at {args.size}x{args.size} (one episode, default quality), load average "
          f"{load_before:.1f} at the start, {os.cpu_count()} CPUs: {processor['model']} "
          f"(amx_bf16: {'yes' if processor['amx_bf16'] else 'no' if processor['amx_bf16'] is False else 'unknown'})\n")
    print("| path | backend | wall s | setup s | rollout s | mp4 s | frames | frames/wall s | video s | simulated s "
          "| return | mp4 MB |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for row in rows:
        if "total_s" not in row:
            print(f"| {row['mode']} | {row.get('failed')} |" + " - |" * 10)
            continue
        split = " | ".join(f"{row[k]:.2f}" if k in row else "-" for k in ("setup_s", "rollout_s", "mp4_s"))
        print(f"| {row['mode']} | {row['backend']} | {row['total_s']:.2f} | {split} | {row['frames']} | "
              f"{row['frames'] / row['total_s']:.1f} | {row['frames'] / row['video_fps']:.2f} | "
              f"{row['length'] * row['dt']:.2f} | {row['return']:.1f} | {row['mp4_MB']:.2f} |")
    done = [r for r in rows if "total_s" in r]
    if len({(r["seed"], r["return"], r["length"]) for r in done}) > 1:
        print("\nwarning: the three paths filmed different episodes (seed, return, length differ)")
    full, default = (next((r for r in done if r["mode"] == m), None) for m in MODES[:2])
    if full and default:
        print(f"\none frame every {round(1 / (default['dt'] * default['video_fps']))} steps instead of every step: "
              f"{full['total_s'] / default['total_s']:.1f}x less wall time "
              f"({full['total_s']:.1f} s -> {default['total_s']:.1f} s)")
    elapsed = time.perf_counter() - started
    print(f"\n({elapsed:.0f} s in all)")

    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({
        "benchmark": "benchmarks/bench_render.py",
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "run_dir": str(args.run_dir),
        "size": args.size,
        "fps": args.fps,
        "cpus": os.cpu_count(),
        "cpu": processor,
        "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]},
        "python": platform.python_version(),
        "seconds": elapsed,
        "rows": rows,
    }, indent=2) + "\n")


def run_worker(argv: list[str], **labels: str) -> dict:
    """Run this file in a fresh interpreter (its own MUJOCO_GL) and parse its JSON line."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    proc = subprocess.run([sys.executable, __file__, *argv], env=env, capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        tail = proc.stderr.strip().splitlines()[-1:] or [f"exit {proc.returncode}"]
        return {**labels, "failed": tail[0]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    main()
