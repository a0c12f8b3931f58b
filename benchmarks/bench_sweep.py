"""Wall time of one 4-run sweep (2 arms x 2 seeds) on each backend, side by side, and what starting each costs.

* local: ``hw4lib sweep --backend local`` makes a LocalCluster of 2 single-threaded worker processes;
* dask: a ``dask scheduler`` and two ``dask worker --nthreads 1`` processes started by hand on 127.0.0.1
  (as on a cluster), then ``hw4lib sweep --backend dask``;
* none: the same 4 runs as plain ``hw4lib train`` processes, two at a time: the floor the engines add to.

The wall time is the sweep command's: for local it includes making the cluster, for dask the cluster is
already up (as on a cluster). Start-up: local, a LocalCluster and its client made and closed on their
own; dask, from starting the scheduler to both workers registered. The backends alternate over
``--rounds``, so a drift in the machine's load falls on all of them. Prints a table and writes
benchmarks/results/sweep.json.

    python benchmarks/bench_sweep.py [--env Hopper-v5] [--steps 3000] [--rounds 2] [--out F]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import record  # this folder is on sys.path: the script's own; it puts the repository root there too

ROOT = record.ROOT
RESULTS = ROOT / "benchmarks" / "results" / "sweep.json"
DASK = Path(sys.executable).parent / "dask"
ARMS = {"td3": {"behavior_actor": "target"}, "td3-online": {"behavior_actor": "online"}}


def grid(env: str, steps: int, learning_starts: int) -> str:
    arms = "".join(f'\n[arms.{name}]\nalgo = "td3"\noverrides = {{ learning_starts = {learning_starts}'
                   + "".join(f', {k} = "{v}"' for k, v in extra.items()) + " }\n" for name, extra in ARMS.items())
    return (f'env = "{env}"\ntotal_steps = {steps}\nseeds = [0, 1]\nroot = "out"\n\n[train]\neval_every = {steps}\n'
            f"eval_episodes = 2\ncheckpoint_every = {max(steps // 4, 1)}\n{arms}")


# ---- a loopback Dask cluster, as on a cluster (the same command lines as the cluster tests' own) ----------
def scheduler_command(scheduler_file: Path, host: str = "127.0.0.1") -> list[str]:
    """``dask scheduler`` on a free port of ``host``, its address written to ``scheduler_file``; its HTTP server
    (started even with ``--no-dashboard``) on ``host`` too, not on every interface."""
    return [str(DASK), "scheduler", "--host", host, "--port", "0", "--no-dashboard", "--dashboard-address",
            f"{host}:0", "--scheduler-file", str(scheduler_file)]


def worker_command(address: str, name: str, host: str = "127.0.0.1") -> list[str]:
    """A single-threaded ``dask worker`` (and its nanny) named ``name``, every listener on ``host``."""
    return [str(DASK), "worker", address, "--host", host, "--nthreads", "1", "--no-dashboard",
            "--dashboard-address", f"{host}:0", "--name", name]


def stop_group(proc: subprocess.Popen, timeout: float = 30) -> None:
    """SIGKILL the process group ``proc`` leads (started with ``start_new_session=True``), then reap it."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=timeout)


def timed_local(work: Path) -> tuple[float, float]:
    from hw4lib import sweep

    start = time.perf_counter()
    with sweep.connect("local", None, 2):
        startup = time.perf_counter() - start
    begin = time.perf_counter()  # the sweep makes its own cluster: its wall time includes that start-up again
    sweep.run_sweep(sweep.load_sweep(work / "grid.toml"), backend="local", workers=2, progress=False)
    return time.perf_counter() - begin, startup


def timed_dask(work: Path) -> tuple[float, float]:
    from distributed import Client

    from hw4lib import sweep

    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False"}
    procs, log = [], open(work / "cluster.log", "w")
    start = time.perf_counter()
    try:
        procs.append(subprocess.Popen(scheduler_command(work / "scheduler.json"), stdout=log,
                                      stderr=subprocess.STDOUT, start_new_session=True, env=env))
        while not (work / "scheduler.json").exists():
            time.sleep(0.05)
        time.sleep(0.1)  # the file is written whole, but give its writer a moment
        address = json.loads((work / "scheduler.json").read_text())["address"]
        for name in ("w0", "w1"):
            procs.append(subprocess.Popen(worker_command(address, name), stdout=log,
                                          stderr=subprocess.STDOUT, start_new_session=True, env=env, cwd=ROOT))
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=120)
        startup = time.perf_counter() - start
        begin = time.perf_counter()
        sweep.run_sweep(sweep.load_sweep(work / "grid.toml"), backend="dask", scheduler=address, progress=False)
        return time.perf_counter() - begin, startup
    finally:
        for proc in procs:
            stop_group(proc)
        log.close()


def timed_plain(work: Path, env: str, steps: int, learning_starts: int) -> tuple[float, float]:
    common = [sys.executable, "-m", "hw4lib", "train", "--algo", "td3", "--env", env, "--total-steps", str(steps),
              "--learning-starts", str(learning_starts), "--eval-every", str(steps), "--eval-episodes", "2",
              "--checkpoint-every", str(max(steps // 4, 1)), "--no-progress"]
    cells = [(arm, seed) for seed in (0, 1) for arm in ARMS]
    start = time.perf_counter()
    for pair in (cells[:2], cells[2:]):  # two at a time, as two workers would
        procs = [subprocess.Popen(common + ["--seed", str(seed), "--run-dir", str(work / "plain" / arm / f"seed{seed}")]
                                  + [a for k, v in ARMS[arm].items() for a in (f"--{k.replace('_', '-')}", v)],
                                  cwd=ROOT, stdout=subprocess.DEVNULL) for arm, seed in pair]
        assert all(p.wait() == 0 for p in procs)
    return time.perf_counter() - start, 0.0


def parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--steps", type=int, default=3000, help="env steps per run (default: 3000)")
    parser.add_argument("--learning-starts", type=int, default=1000)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", type=Path, default=RESULTS, help=f"JSON file (default: {RESULTS.relative_to(ROOT)})")
    return parser.parse_args(argv)


def measure(args: argparse.Namespace) -> dict[str, list[tuple[float, float]]]:
    """(sweep wall s, start-up s) per backend and round; the backends alternate within each round."""
    times: dict[str, list[tuple[float, float]]] = {"none": [], "local": [], "dask": []}
    for r in range(args.rounds):
        for backend in times:
            work = Path(tempfile.mkdtemp(prefix=f"bench-sweep-{backend}-"))
            (work / "grid.toml").write_text(grid(args.env, args.steps, args.learning_starts))
            try:
                if backend == "none":
                    times[backend].append(timed_plain(work, args.env, args.steps, args.learning_starts))
                else:
                    times[backend].append((timed_local if backend == "local" else timed_dask)(work))
            finally:
                shutil.rmtree(work, ignore_errors=True)
            print(f"round {r + 1} {backend}: 4 runs in {times[backend][-1][0]:.1f} s, start-up "
                  f"{times[backend][-1][1]:.1f} s", flush=True)
    return times


def main(argv: list[str] | None = None) -> None:
    args = parse(argv)
    cpu, load_before = record.cpu(), os.getloadavg()[0]
    times = measure(args)
    best = {k: min(v) for k, v in times.items()}
    print(f"\nCPU: {cpu['model']}, {cpu['cores']} cores (amx_bf16: {cpu['amx_bf16']}), load before "
          f"{load_before:.2f}; 4 runs of TD3 on {args.env}, {args.steps} steps each, 2 at a time\n")
    print("| backend | sweep wall s (best of rounds) | start-up s | wall / plain processes |")
    print("|---|---:|---:|---:|")
    for name, (wall, startup) in best.items():
        print(f"| {name} | {wall:.1f} | {startup:.1f} | {wall / best['none'][0]:.2f} |")
    record.write(args.out, __file__, {"env": args.env, "steps": args.steps, "learning_starts": args.learning_starts,
                                      "load_before": load_before, "rounds": times})


if __name__ == "__main__":
    main()
