"""Our online-actor TD3 and Stable-Baselines3's TD3 trained side by side: one seed each, at the same time.

Starts two processes at once, one torch thread each: ``python -m hw4lib train`` with TD3's defaults (the
settings of ``results/ablations/td3-online``) and ``benchmarks/peer_sb3_td3.py`` (the same settings in
SB3), each into a scratch folder, and waits for both. Their env steps/s come from the ``wall_time`` of
each folder's ``evaluations.csv``: over the whole run, and over the part where both were training (from
the end of the 10,000 warm-up steps to the moment the first one finished), which is the ratio to quote:
the same machine, the same load, the same time.

Prints a table and writes benchmarks/results/peer_speed.json. Needs ``requirements-bench.txt`` (SB3).

    .venv/bin/python benchmarks/peer_speed.py --seed 4 --total-steps 100000
    .venv/bin/python benchmarks/peer_speed.py --seed 8 --peer-out results/peers/sb3-td3   # a whole run

With ``--peer-out results/peers/sb3-td3`` SB3's run is that seed's run of the peer grid (the same script
and arguments as ``peer_sb3_td3.py --seeds S``; only what trains beside it differs), so one whole-run
pair costs no run of its own; ours stays in the scratch folder (its seed is in the results already).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import record  # (this folder is on sys.path: the script's own; it puts the repository root there too)
from hw4lib.runs import load_run, machine_record
from peer_sb3_td3 import refuse_used_folders

ROOT = record.ROOT

WARMUP = 10_000  # uniform-random steps before the first update, in both (learning_starts)


def _rate(evaluations: dict, first: int, until: float) -> tuple[float, int]:
    """Env steps/s from the evaluation at step ``first`` to the last one at or before ``until`` s."""
    steps, wall = evaluations["step"], evaluations["wall_time"]
    start, end = int(np.flatnonzero(steps == first)[0]), int(np.flatnonzero(wall <= until)[-1])
    if end <= start:
        raise SystemExit(f"no evaluation past {first:,} steps while both trained: use more --total-steps")
    return float((steps[end] - steps[start]) / (wall[end] - wall[start])), int(steps[end])


def parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--seed", type=int, default=4, help="the seed of both runs")
    parser.add_argument("--total-steps", type=int, default=300_000, help="env steps of each run")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "peer_speed.json",
                        help="where the JSON record goes")
    parser.add_argument("--peer-out", type=Path, default=None,
                        help="where SB3's run folder goes (seed<S> under it), e.g. results/peers/sb3-td3; "
                             "left out, the scratch folder")
    args = parser.parse_args(argv)
    if args.total_steps <= WARMUP:
        parser.error(f"--total-steps must exceed the {WARMUP:,} warm-up steps (the rates are taken after them)")
    if args.peer_out is not None:  # before ours starts, not after SB3's script refuses the same folder
        refuse_used_folders(parser, args.peer_out, [args.seed])
    return args


def train_both(args: argparse.Namespace, scratch: Path, peer_out: Path) -> tuple[float, dict[str, float]]:
    """Start ours and SB3's run at once, one torch thread each; the launch time and each one's seconds to finish."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    commands = {
        "ours": [sys.executable, "-m", "hw4lib", "train", "--algo", "td3", "--seed", str(args.seed),
                 "--total-steps", str(args.total_steps), "--torch-threads", "1", "--no-progress",
                 "--run-dir", str(scratch / "ours")],
        "sb3": [sys.executable, str(ROOT / "benchmarks" / "peer_sb3_td3.py"), "--seeds", str(args.seed),
                "--total-steps", str(args.total_steps), "--out", str(peer_out)],
    }
    began = time.time()
    procs = {name: subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
             for name, cmd in commands.items()}
    print(f"training both at once into {scratch} ({args.total_steps:,} steps each)", flush=True)
    ended: dict[str, float] = {}
    try:
        while len(ended) < len(procs):
            for name, proc in procs.items():
                if name not in ended and proc.poll() is not None:
                    ended[name] = time.time() - began
                    if proc.returncode:
                        raise SystemExit(f"{name} failed ({proc.returncode}): {proc.stderr.read().decode()[-2000:]}")
                    print(f"{name} done after {ended[name]:.0f} s", flush=True)
            time.sleep(2)
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
    return began, ended


def rates(trained: dict, ended: dict[str, float], total_steps: int) -> dict[str, dict]:
    """Each run's env steps/s over its whole run and over the stretch where both were training."""
    both_until = min(ended.values())  # seconds since launch while both were training
    result = {}
    for name in trained:
        evaluations = trained[name].evaluations
        whole = total_steps / evaluations["wall_time"][-1]
        # a run's wall_time counts from its own start, after its imports: shift the launch clock to it
        started = ended[name] - evaluations["wall_time"][-1]
        together, reached = _rate(evaluations, WARMUP, both_until - started)
        result[name] = {"steps_per_second_whole_run": round(whole, 2),
                        "steps_per_second_side_by_side": round(together, 2),
                        "side_by_side_steps": [WARMUP, reached]}
    return result


def main(argv: list[str] | None = None) -> None:
    args = parse(argv)
    scratch = Path(tempfile.mkdtemp(prefix="peer-speed-"))
    peer_out = args.peer_out.resolve() if args.peer_out is not None else scratch / "sb3"
    load_before = os.getloadavg()
    began, ended = train_both(args, scratch, peer_out)
    trained = {name: load_run(folder) for name, folder in
               {"ours": scratch / "ours", "sb3": peer_out / f"seed{args.seed}"}.items()}
    result = rates(trained, ended, args.total_steps)
    ratio = result["ours"]["steps_per_second_side_by_side"] / result["sb3"]["steps_per_second_side_by_side"]
    machine = {**machine_record(torch_threads=1), "load_average_before": load_before,
               "load_average_after": os.getloadavg()}
    commit = trained["ours"].metadata["git_commit"]  # as the runs recorded it
    record.write(args.out, __file__, {
        "date": time.strftime("%Y-%m-%d", time.gmtime(began)), "git_commit": commit, "machine": machine,
        "seed": args.seed, "total_steps": args.total_steps, "runs": result,
        "ratio_ours_over_sb3_side_by_side": round(ratio, 3)})
    print(f"\n{machine['cpu']}, {time.strftime('%Y-%m-%d', time.gmtime(began))}, commit {commit[:7]}, "
          f"seed {args.seed}\n")
    print("| run | env steps/s, whole run | env steps/s, both training | steps of that stretch |")
    print("|---|---|---|---|")
    for name, r in result.items():
        lo, hi = r["side_by_side_steps"]
        print(f"| {name} | {r['steps_per_second_whole_run']:.1f} | {r['steps_per_second_side_by_side']:.1f} | "
              f"{lo:,}-{hi:,} |")
    print(f"\nours / SB3, side by side: {ratio:.2f}  (written to {args.out})")


if __name__ == "__main__":
    main()
