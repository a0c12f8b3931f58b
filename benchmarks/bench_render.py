"""Wall time of filming a trained run offscreen: the full-rate path against render_run's every k-th step.

One episode of the run's trained agent (deterministic, from its first evaluation start state, under
its numerics) at ``--size`` x ``--size``, three ways, each in its own subprocess (MuJoCo binds its
OpenGL backend, MUJOCO_GL, once per process):

* full rate: ``film_env`` (render_run's offscreen env, written out below) + ``rollout.run_episode(frame_every=1)``
  + ``write_mp4`` at 1/dt
  frames/s, a frame before every env step (what rendering did before render_run filmed every k-th);
* every k-th: the same with k = round(1 / (fps dt)), the default (fps 25: every 5th step of Hopper);
* ``render_run``: the same episode end to end as the CLI makes it (agent loading, mp4, filmstrip PNG).

Prints wall seconds (env and GL context, rollout with frames, mp4), frames, frames/s, the video's
duration and the episode's simulated time (length * dt), the CPU model and whether it has AMX-bf16,
and writes benchmarks/results/render.json.

    python benchmarks/bench_render.py [RUN_DIR] [--size 480] [--fps 25] [--backend egl|osmesa] [--json F]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "render.json"
MODES = ("full rate", "every k-th", "render_run")


def film_env(env_id: str, width: int, height: int):
    """The env as ``render.render_run`` films it at default quality (hw4lib keeps its own maker private):
    gymnasium's offscreen renderer, the ``track`` camera where the model has one, the GL context made with
    multisampling off, and shadows and reflections off."""
    import mujoco

    from hw4lib.envs import make_env

    env = make_env(env_id, render_mode="rgb_array", width=width, height=height)
    base = env.unwrapped
    if (camera := mujoco.mj_name2id(base.model, mujoco.mjtObj.mjOBJ_CAMERA, "track")) >= 0:
        base.mujoco_renderer.camera_id = camera  # gymnasium's default is a free camera the hopper leaves
    base.model.vis.quality.offsamples = 0  # read when the GL context is made, at the first frame
    env.reset(seed=0)
    env.render()
    flags = base.mujoco_renderer.viewer.scn.flags
    flags[mujoco.mjtRndFlag.mjRND_SHADOW] = flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    return env


def worker(mode: str, run_dir: str, size: int, fps: float, backend: str | None) -> dict:
    sys.path.insert(0, str(ROOT))
    from hw4lib import render

    chosen = render.select_backend(backend)  # before anything imports mujoco
    from hw4lib.rollout import deterministic, evaluation_seeds, numerics, run_episode
    from hw4lib.runs import RunFolder, load_agent

    cfg = RunFolder(run_dir).train_config()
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
        env = film_env(cfg.env_id, size, size)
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


def parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", nargs="?", type=Path, default=ROOT / "results" / "td3" / "seed0",
                        help="a trained run folder (default: results/td3/seed0)")
    parser.add_argument("--size", type=int, default=480, help="frame width and height in pixels (default: 480)")
    parser.add_argument("--fps", type=float, default=25.0, help="render_run's --fps (default: 25)")
    parser.add_argument("--backend", choices=["egl", "osmesa"], default=None,
                        help="OpenGL backend (default: MUJOCO_GL if set, else EGL, then OSMesa)")
    parser.add_argument("--json", type=Path, default=RESULTS,
                        help=f"results file (default: {RESULTS.relative_to(ROOT)})")
    parser.add_argument("--worker", choices=MODES, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if not args.worker and not (args.run_dir / "config.json").exists():
        parser.error(f"{args.run_dir} is not a run folder (no config.json); train one or name another")
    return args


def report(rows: list[dict]) -> None:
    """The markdown table of the three paths, then how much filming every k-th step saves."""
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


def main(argv: list[str] | None = None) -> None:
    args = parse(argv)
    if args.worker:
        print(json.dumps(worker(args.worker, str(args.run_dir), args.size, args.fps, args.backend)))
        return
    import record  # this folder is on sys.path: the script's own

    started = time.perf_counter()
    load_before = os.getloadavg()[0]  # the numbers drop when other jobs share the CPUs
    rows = [run_worker(["--worker", mode, str(args.run_dir), "--size", str(args.size), "--fps", str(args.fps)]
                       + (["--backend", args.backend] if args.backend else []), mode=mode) for mode in MODES]
    cpu = record.cpu()
    amx = {True: "yes", False: "no"}.get(cpu["amx_bf16"], "unknown")
    print(f"Filming {args.run_dir} at {args.size}x{args.size} (one episode, default quality), load average "
          f"{load_before:.1f} at the start, {os.cpu_count()} CPUs: {cpu['model']} (amx_bf16: {amx})\n")
    report(rows)
    elapsed = time.perf_counter() - started
    print(f"\n({elapsed:.0f} s in all)")
    record.write(args.json, __file__, {"run_dir": str(args.run_dir), "size": args.size, "fps": args.fps,
                                       "cpus": os.cpu_count(),
                                       "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]},
                                       "seconds": elapsed, "rows": rows})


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
