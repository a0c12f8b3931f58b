"""Whole training steps of our TD3 beside Stable-Baselines3's and SBX's (Stable Baselines Jax), one core each.

Every contender trains TD3 on Hopper-v5 with the same settings (SETTINGS; the network widths from
``--hidden``) in a process of its own, pinned to one core (``--core``) with one thread for torch, XLA
and the BLAS libraries, twice: for ``--short`` and for ``--long`` env steps, both past the same warm-up.
The marginal cost of a training step (env step, act, store, sample, update: everything the loop does)
is then (t_long - t_short) / (long - short): start-up, imports and SBX's XLA compiling cancel out.
The contenders alternate within a round, so that load from other processes hits them alike.

Ours trains with its defaults ("ours": the manual path, its products on the route ``matmul='auto'`` takes
here), on the manual path with torch's BLAS ("ours-blas") and on the autograd path ("ours-autograd"), so the
table also says what the products' route and the hand-derived gradients bring. Prints a markdown table with
the CPU model and writes benchmarks/results/peers-<hidden>.json. Needs ``pip install -r requirements-bench.txt``: SB3, SBX and JAX
are benchmark-only, never imported by hw4lib or its tests.

    .venv/bin/python benchmarks/bench_peers.py --hidden 256 256 --rounds 2
    .venv/bin/python benchmarks/bench_peers.py --hidden 400 300 --rounds 2
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONTENDERS = ("ours", "ours-blas", "ours-autograd", "sb3", "sbx")
# TD3 as the measurements set it up; every contender explores with its online actor, as SB3 does
SETTINGS = dict(batch_size=256, lr=3e-4, tau=0.005, gamma=0.99, policy_delay=2, target_noise=0.2, noise_clip=0.5,
                exploration_noise=0.1, learning_starts=1000, buffer_size=100_000)
ONE_THREAD = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
              "JAX_PLATFORMS": "cpu"}


def ours_matmul() -> str:
    """The products' route "ours" takes here (its config's "auto" resolved, as an agent resolves it)."""
    sys.path.insert(0, str(ROOT))
    from hw4lib import TD3Config, make_agent
    from hw4lib.envs import EnvSpec

    spec = EnvSpec("none", obs_dim=11, act_dim=3, action_low=(-1.0,) * 3, action_high=(1.0,) * 3)
    return make_agent(spec, TD3Config(hidden_sizes=(8, 8))).config.matmul


# ---- one contender, in its own process ----------------------------------------------------------
def train_ours(steps: int, hidden: tuple[int, ...], path: str, matmul: str = "auto") -> float:
    import torch

    from hw4lib import TD3Config, TrainConfig, train

    s = SETTINGS
    agent = TD3Config(hidden_sizes=hidden, batch_size=s["batch_size"], actor_lr=s["lr"], critic_lr=s["lr"],
                      tau=s["tau"], gamma=s["gamma"], policy_delay=s["policy_delay"], target_noise=s["target_noise"],
                      noise_clip=s["noise_clip"], exploration_noise=s["exploration_noise"],
                      learning_starts=s["learning_starts"], buffer_size=s["buffer_size"], behavior_actor="online",
                      update_path=path, matmul=matmul)
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        # one evaluation episode at the end and no checkpoint: the loop's own work only
        config = TrainConfig(env_id="Hopper-v5", total_steps=steps, seed=0, eval_every=10 * steps, eval_episodes=1,
                             checkpoint_every=10 * steps, torch_threads=1)
        started = time.perf_counter()
        train(agent, config, Path(tmp) / "run", progress=False, tensorboard="off")
        return time.perf_counter() - started


def train_peer(library: str, steps: int, hidden: tuple[int, ...]) -> float:
    import gymnasium as gym
    import numpy as np
    from stable_baselines3.common.noise import NormalActionNoise

    if library == "sb3":
        import torch
        from stable_baselines3 import TD3
        torch.set_num_threads(1)
        device = {"device": "cpu"}
    else:
        from sbx import TD3
        device = {}
    s = SETTINGS
    env = gym.make("Hopper-v5")
    act_dim = env.action_space.shape[0]
    model = TD3("MlpPolicy", env, learning_rate=s["lr"], buffer_size=s["buffer_size"],
                learning_starts=s["learning_starts"], batch_size=s["batch_size"], tau=s["tau"], gamma=s["gamma"],
                train_freq=1, gradient_steps=1, policy_delay=s["policy_delay"], target_policy_noise=s["target_noise"],
                target_noise_clip=s["noise_clip"],
                action_noise=NormalActionNoise(np.zeros(act_dim), s["exploration_noise"] * np.ones(act_dim)),
                policy_kwargs=dict(net_arch=list(hidden)), seed=0, verbose=0, **device)
    started = time.perf_counter()
    model.learn(total_timesteps=steps, progress_bar=False)
    elapsed = time.perf_counter() - started
    env.close()
    return elapsed


def child(who: str, steps: int, hidden: tuple[int, ...]) -> None:
    sys.path.insert(0, str(ROOT))
    if who.startswith("ours"):
        elapsed = train_ours(steps, hidden, "autograd" if who == "ours-autograd" else "manual",
                             "blas" if who == "ours-blas" else "auto")
    else:
        elapsed = train_peer(who, steps, hidden)
    print(json.dumps({"seconds": elapsed}))


def timed(who: str, steps: int, hidden: tuple[int, ...], core: int) -> float:
    """Seconds of ``who``'s training call for ``steps`` env steps, in a fresh process pinned to ``core``."""
    cmd = ["taskset", "-c", str(core), sys.executable, __file__, "--child", who, "--steps", str(steps),
           "--hidden", *map(str, hidden)]
    out = subprocess.run(cmd, env={**os.environ, **ONE_THREAD}, cwd=ROOT, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])["seconds"]


# ---- the comparison ---------------------------------------------------------------------------------
def parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--hidden", type=int, nargs="+", default=[256, 256], help="hidden widths (default: 256 256)")
    parser.add_argument("--rounds", type=int, default=2, help="alternating rounds (default: 2)")
    parser.add_argument("--short", type=int, default=2000, help="env steps of the short run (default: 2000)")
    parser.add_argument("--long", type=int, default=6000, help="env steps of the long run (default: 6000)")
    parser.add_argument("--core", type=int, default=0, help="the core every contender is pinned to (default: 0)")
    parser.add_argument("--only", nargs="+", choices=CONTENDERS, default=list(CONTENDERS),
                        help="contenders to run (default: all)")
    parser.add_argument("--out", type=Path, default=None, help="JSON file (default: benchmarks/results/peers-H.json)")
    parser.add_argument("--child", choices=CONTENDERS, help=argparse.SUPPRESS)
    parser.add_argument("--steps", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if not args.child and (args.short <= SETTINGS["learning_starts"] or args.long <= args.short):
        parser.error(f"need {SETTINGS['learning_starts']} < --short < --long")
    args.out = args.out or ROOT / "benchmarks" / "results" / f"peers-{'-'.join(map(str, args.hidden))}.json"
    return args


def measure(args: argparse.Namespace) -> dict[str, list[float]]:
    """env steps/s of each contender per round, (long - short) / (t_long - t_short); they alternate."""
    hidden = tuple(args.hidden)
    rates: dict[str, list[float]] = {who: [] for who in args.only}
    for r in range(args.rounds):
        for who in args.only:
            short, long = (timed(who, n, hidden, args.core) for n in (args.short, args.long))
            rates[who].append((args.long - args.short) / (long - short))
            print(f"  round {r}: {who:13s} {short:6.1f} s for {args.short}, {long:6.1f} s for {args.long}: "
                  f"{rates[who][-1]:6.1f} env steps/s", flush=True)
    return rates


def table(rates: dict[str, list[float]], args: argparse.Namespace, cpu: str, load_before: tuple) -> str:
    """The markdown table: each contender's rounds and median, then ours over each peer."""
    median = {who: statistics.median(v) for who, v in rates.items()}
    lines = [f"CPU: {cpu}; {os.cpu_count()} cores, one used; load average before {load_before[0]:.2f}, "
             f"after {os.getloadavg()[0]:.2f}", "",
             f"| TD3 {'-'.join(map(str, args.hidden))}, one core | "
             + " | ".join(f"round {r}" for r in range(args.rounds)) + " | median |",
             "|---|" + "---|" * (args.rounds + 1)]
    for who in args.only:
        shown = " | ".join(f"{v:.1f}" for v in rates[who])
        lines.append(f"| {who}, env steps/s | {shown} | {median[who]:.1f} |")
    for num in ("ours", "ours-blas", "ours-autograd"):
        for den in ("sb3", "sbx"):
            if num in rates and den in rates:
                per_round = [a / b for a, b in zip(rates[num], rates[den])]
                lines.append(f"| **{num} / {den}** | " + " | ".join(f"{v:.2f}" for v in per_round)
                             + f" | {median[num] / median[den]:.2f} |")
    return "\n".join(lines)


def versions() -> dict[str, str | None]:
    found = {}
    for name in ("torch", "stable_baselines3", "sbx", "jax"):
        try:
            found[name] = __import__(name).__version__
        except ImportError:
            found[name] = None
    return found


def main(argv: list[str] | None = None) -> None:
    args = parse(argv)
    hidden = tuple(args.hidden)
    if args.child:
        return child(args.child, args.steps, hidden)
    import record  # this folder is on sys.path: the script's own

    started, load_before, cpu, matmul = time.time(), os.getloadavg(), record.cpu(), ours_matmul()
    print(f"CPU: {cpu['model']} (family {cpu['family']}, ours' products: {matmul}); TD3 {'-'.join(map(str, hidden))}, "
          f"core {args.core}, {args.rounds} rounds", flush=True)
    rates = measure(args)
    shown = table(rates, args, cpu["model"], load_before)
    print("\n" + shown)
    record.write(args.out, __file__, {
        "machine": {"cpu": cpu["model"], "cpu_family": cpu["family"], "ours_matmul": matmul,
                    "platform": platform.platform(), "cpus": os.cpu_count(), "core": args.core,
                    "load_average_before": load_before, "load_average_after": os.getloadavg()},
        "versions": versions(),
        "settings": {**SETTINGS, "hidden_sizes": hidden, "short": args.short, "long": args.long,
                     "rounds": args.rounds},
        "env_steps_per_second": rates, "median": {who: statistics.median(v) for who, v in rates.items()},
        "table": shown, "elapsed_s": time.time() - started,
    })


if __name__ == "__main__":
    main()
