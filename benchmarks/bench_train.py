"""Training speed of hw4lib's DDPG and TD3 on a laptop CPU, side by side with Stable-Baselines3.

Measures, in one run and alternating between contenders so that load from
other processes hits all of them alike:

* the fp32 (and, for reference, bf16) matmul peak of this machine: a large
  square ``torch.mm`` at 1 and 2 threads;
* update-only throughput of our DDPG and TD3 (256-256, batch 256) on a filled
  buffer at 1 and 2 torch threads, with the FLOPs of one update counted from the
  layer sizes (``update_flops``) and the fraction of the matmul roofline reached;
  also with ``update_dtype='bfloat16'`` (opt-in autocast) at 1 thread;
* full training throughput on Hopper-v5 (env steps/s, one gradient step per
  env step) of the real ``hw4lib.train`` loop (float32, and bfloat16 updates) and
  of SB3's ``model.learn``, configured identically, measured over a window after
  warm-up;
* aggregate env steps/s of two seeds trained at once with
  ``python -m hw4lib train --seeds 0 1 --workers 2``.

Prints a markdown table and writes benchmarks/results/train.json. Needs
``pip install -r requirements-bench.txt`` (SB3 is a benchmark-only dependency).

    .venv/bin/python benchmarks/bench_train.py [--rounds 3] [--window 1000] [--out F]
"""

from __future__ import annotations

import argparse
import csv
import functools
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "benchmarks" / "results" / "train.json"

from hw4lib import DDPGConfig, TD3Config, TrainConfig, make_agent, train  # noqa: E402
from hw4lib.buffer import ReplayBuffer  # noqa: E402
from hw4lib.envs import EnvSpec  # noqa: E402

HIDDEN = (256, 256)
BATCH = 256
LR = 3e-4
HOPPER = EnvSpec("Hopper-v5", obs_dim=11, act_dim=3, action_low=(-1.0,) * 3, action_high=(1.0,) * 3)


def agent_config(algo: str, learning_starts: int = 1000, buffer_size: int = 100_000,
                 update_dtype: str = "float32", hidden=HIDDEN) -> DDPGConfig:
    """Ours, set up like the SB3 baseline below (SB3 explores with the online actor)."""
    common = dict(hidden_sizes=hidden, batch_size=BATCH, actor_lr=LR, critic_lr=LR, tau=0.005, gamma=0.99,
                  exploration_noise=0.1, learning_starts=learning_starts, buffer_size=buffer_size,
                  behavior_actor="online", update_dtype=update_dtype)
    if algo == "td3":
        return TD3Config(**common, target_noise=0.2, noise_clip=0.5, policy_delay=2)
    return DDPGConfig(**common)


# ---- FLOPs ------------------------------------------------------------------
def layer_flops(sizes: list[int], batch: int) -> list[int]:
    """2·B·in·out multiply-adds per linear layer (biases and activations are not counted)."""
    return [2 * batch * i * o for i, o in zip(sizes[:-1], sizes[1:])]


def update_flops(algo: str, obs_dim: int = 11, act_dim: int = 3, hidden=HIDDEN, batch: int = BATCH) -> int:
    """Matmul FLOPs of one ``update`` call, averaged over the policy delay.

    A = actor forward, C = one critic's forward; a backward pass costs 2x its
    forward except that the first layer needs no input gradient (its input is data):
      critic step = A (target actor) + K·C (target critics) + K·C (online critics)
                    + K·(2C - C_1) (critic backward)
      actor step  = A + C (critic 1 on μ(s)) + C (input gradients back through critic 1)
                    + (2A - A_1) (actor backward), once every d critic steps.
    """
    d = 2 if algo == "td3" else 1
    phases = phase_flops(algo, obs_dim, act_dim, hidden, batch)
    return phases["critic_step"] + phases["actor_step"] // d


def phase_flops(algo: str, obs_dim: int = 11, act_dim: int = 3, hidden=HIDDEN, batch: int = BATCH) -> dict[str, int]:
    """Matmul FLOPs of the parts of ``update`` (see ``update_flops``): ``td_target`` (A + K·C, inside
    the critic step), ``critic_step`` and ``actor_step``."""
    k = 2 if algo == "td3" else 1
    la = layer_flops([obs_dim, *hidden, act_dim], batch)
    lc = layer_flops([obs_dim + act_dim, *hidden, 1], batch)
    a, c = sum(la), sum(lc)
    return {"td_target": a + k * c,
            "critic_step": a + k * c + k * c + k * (2 * c - lc[0]),
            "actor_step": a + c + c + (2 * a - la[0])}


# ---- matmul peak ------------------------------------------------------------
def matmul_peak(threads: int, dtype=torch.float32, n: int = 2048, reps: int = 8) -> float:
    """GFLOP/s of an n x n torch.mm, best of a few timings."""
    torch.set_num_threads(threads)
    a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
    for _ in range(2):
        torch.mm(a, b)
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        for _ in range(reps):
            torch.mm(a, b)
        best = min(best, (time.perf_counter() - t) / reps)
    return 2 * n**3 / best / 1e9


# ---- update-only throughput ---------------------------------------------------
def filled_buffer(n: int = 50_000) -> ReplayBuffer:
    buffer = ReplayBuffer(HOPPER.obs_dim, HOPPER.act_dim, n, seed=0)
    g = torch.Generator().manual_seed(0)
    buffer.obs[:] = torch.randn(n, HOPPER.obs_dim, generator=g)
    buffer.next_obs[:] = torch.randn(n, HOPPER.obs_dim, generator=g)
    buffer.action[:] = torch.rand(n, HOPPER.act_dim, generator=g) * 2 - 1
    buffer.reward[:] = torch.randn(n, generator=g)
    buffer.terminated[:] = (torch.rand(n, generator=g) < 0.01).float()
    buffer.size = buffer.pos = n
    return buffer


def in_turns(agents: dict, batch_size: int, updates: int, warmup: int) -> dict[str, float]:
    """µs per update of each agent, the agents taking turns update by update on the same batches (which goes
    first alternates), the first ``warmup`` turns not timed: this VM's speed drifts by a third within seconds,
    so timings of whole seconds one agent after another differed as much between two agents alike."""
    buffer, seconds = filled_buffer(), dict.fromkeys(agents, 0.0)
    for i in range(warmup + updates):
        batch = buffer.sample(batch_size)
        for name in list(agents)[::(-1) ** i]:
            t = time.perf_counter()
            agents[name].update(batch)
            if i >= warmup:
                seconds[name] += time.perf_counter() - t
    return {name: s / updates * 1e6 for name, s in seconds.items()}


def update_throughput(rounds: int, seconds: float) -> dict:
    """updates/s (median over rounds) of ours per case, keyed "algo/threads" (float32) and
    "algo/1/bf16", and TD3 at the shipped 400-300 network ("td3-400-300/1", "td3-400-300/1/bf16");
    the cases alternate each round.

    Each timing runs for ``seconds`` rather than a fixed count, so that a case slowed down by
    other processes (two threads on two busy cores can be 50x slower) cannot stall the benchmark.
    """
    buffer = filled_buffer()
    cases = {f"{algo}/{threads}": (algo, threads, "float32", HIDDEN) for algo in ("ddpg", "td3") for threads in (1, 2)}
    cases |= {f"{algo}/1/bf16": (algo, 1, "bfloat16", HIDDEN) for algo in ("ddpg", "td3")}
    cases |= {f"td3-400-300/1{tag}": ("td3", 1, dtype, (400, 300)) for tag, dtype in (("", "float32"),
                                                                                       ("/bf16", "bfloat16"))}
    agents = {key: make_agent(HOPPER, agent_config(algo, update_dtype=dtype, hidden=hidden), seed=0)
              for key, (algo, _, dtype, hidden) in cases.items()}
    samples: dict = {key: [] for key in cases}
    for r in range(rounds + 1):  # round 0 warms up
        for key, (_, threads, _, _) in cases.items():
            torch.set_num_threads(threads)
            agent, n = agents[key], 0
            t = time.perf_counter()
            while n < 3 or time.perf_counter() - t < seconds:
                agent.update(buffer.sample(BATCH))  # sampling is part of a real update step
                n += 1
            if r:
                samples[key].append(n / (time.perf_counter() - t))
    torch.set_num_threads(1)
    return {key: statistics.median(values) for key, values in samples.items()}


# ---- full training throughput --------------------------------------------------
def window_rate(rows: list[tuple[int, float]], start: int, end: int) -> float:
    """env steps/s between the first episode end at or after ``start`` and the last one before ``end``."""
    inside = [(s, w) for s, w in rows if start <= s < end]
    (s0, w0), (s1, w1) = inside[0], inside[-1]
    return (s1 - s0) / (w1 - w0)


def ours_train_rate(algo: str, threads: int, seed: int, learning_starts: int, warm: int, window: int,
                    update_dtype: str = "float32") -> float:
    total = learning_starts + warm + window
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        train(agent_config(algo, learning_starts, update_dtype=update_dtype),
              TrainConfig(env_id="Hopper-v5", total_steps=total, seed=seed, eval_every=total, eval_episodes=1,
                          checkpoint_every=10 * total, torch_threads=threads),
              run_dir, progress=False)
        return window_rate(episode_rows(run_dir), learning_starts + warm, total)


def episode_rows(run_dir: Path) -> list[tuple[int, float]]:
    with open(run_dir / "episodes.csv", newline="") as f:
        return [(int(r["step"]), float(r["wall_time"])) for r in csv.DictReader(f)]


def sb3_train_rate(algo: str, threads: int, seed: int, learning_starts: int, warm: int, window: int) -> float:
    import gymnasium as gym
    from stable_baselines3 import DDPG as SB3DDPG
    from stable_baselines3 import TD3 as SB3TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    class Window(BaseCallback):
        """perf_counter at the env step where the window starts and where it ends."""

        def __init__(self):
            super().__init__()
            self.marks: dict[int, float] = {}

        def _on_step(self) -> bool:
            if self.num_timesteps in (learning_starts + warm, learning_starts + warm + window):
                self.marks[self.num_timesteps] = time.perf_counter()
            return True

    torch.set_num_threads(threads)
    env = gym.make("Hopper-v5")
    act_dim = env.action_space.shape[0]
    common = dict(learning_rate=LR, buffer_size=100_000, learning_starts=learning_starts, batch_size=BATCH,
                  tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1,
                  action_noise=NormalActionNoise(np.zeros(act_dim), 0.1 * np.ones(act_dim)),
                  policy_kwargs=dict(net_arch=list(HIDDEN)), device="cpu", seed=seed, verbose=0)
    if algo == "td3":
        model = SB3TD3("MlpPolicy", env, policy_delay=2, target_policy_noise=0.2, target_noise_clip=0.5, **common)
    else:  # SB3's DDPG is its TD3 with policy_delay 1, no smoothing noise and one critic
        model = SB3DDPG("MlpPolicy", env, **common)
    callback = Window()
    model.learn(total_timesteps=learning_starts + warm + window, callback=callback, progress_bar=False)
    env.close()
    marks = callback.marks
    return window / (marks[learning_starts + warm + window] - marks[learning_starts + warm])


def train_throughput(rounds: int, threads_list: list[int], learning_starts: int, warm: int, window: int) -> dict:
    """env steps/s, median over rounds; ours (float32, bfloat16 updates) and SB3 alternate within every round."""
    bf16 = functools.partial(ours_train_rate, update_dtype="bfloat16")
    samples: dict = {}
    for r in range(rounds):
        for threads in threads_list:
            for algo in ("ddpg", "td3"):
                for who, fn in (("ours", ours_train_rate), ("ours-bf16", bf16), ("sb3", sb3_train_rate)):
                    rate = fn(algo, threads, r, learning_starts, warm, window)
                    samples.setdefault(f"{who}/{algo}/{threads}", []).append(rate)
                    print(f"  round {r} {who:9s} {algo:4s} {threads} thread(s): {rate:6.1f} env steps/s", flush=True)
    torch.set_num_threads(1)
    return {k: statistics.median(v) for k, v in samples.items()}


def seeds_at_once(algo: str, learning_starts: int, warm: int, window: int) -> dict:
    """Two seeds with ``--seeds 0 1 --workers 2`` (one torch thread each): summed window rates."""
    total = learning_starts + warm + window
    with tempfile.TemporaryDirectory() as tmp:
        flags = ["--algo", algo, "--env", "Hopper-v5", "--seeds", "0", "1", "--workers", "2", "--torch-threads", "1",
                 "--total-steps", str(total), "--learning-starts", str(learning_starts),
                 "--eval-every", str(total), "--eval-episodes", "1", "--checkpoint-every", str(10 * total),
                 "--hidden-sizes", *map(str, HIDDEN), "--batch-size", str(BATCH), "--actor-lr", str(LR),
                 "--critic-lr", str(LR), "--buffer-size", "100000", "--behavior-actor", "online",
                 "--run-dir", str(Path(tmp) / "sweep"), "--no-progress"]
        started = time.perf_counter()
        subprocess.run([sys.executable, "-m", "hw4lib", "train", *flags], cwd=ROOT, check=True,
                       stdout=subprocess.DEVNULL)
        elapsed = time.perf_counter() - started
        rates = [window_rate(episode_rows(Path(tmp) / "sweep" / f"seed{s}"), learning_starts + warm, total)
                 for s in (0, 1)]
    return {"per_seed": rates, "aggregate": sum(rates), "command_wall_s": elapsed, "total_steps_each": total}


# ---- report -------------------------------------------------------------------
def parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds of full training (default: 3)")
    parser.add_argument("--window", type=int, default=1000, help="measured env steps per training run (default: 1000)")
    parser.add_argument("--warm", type=int, default=300, help="steps with updates before the window (default: 300)")
    parser.add_argument("--learning-starts", type=int, default=1000, help="random steps before updates (default: 1000)")
    parser.add_argument("--update-rounds", type=int, default=7, help="alternating rounds of update timing (default: 7)")
    parser.add_argument("--seconds", type=float, default=1.5, help="seconds per update timing (default: 1.5)")
    parser.add_argument("--out", type=Path, default=RESULTS, help=f"JSON file (default: {RESULTS.relative_to(ROOT)})")
    return parser.parse_args(argv)


def measure(args: argparse.Namespace) -> dict:
    """Every measurement of the module docstring, in its order; the keys of the JSON record."""
    print("matmul peak ...", flush=True)
    peak = {t: matmul_peak(t) for t in (1, 2)}
    peak_bf16 = {t: matmul_peak(t, torch.bfloat16) for t in (1, 2)}
    print("update-only throughput ...", flush=True)
    updates = update_throughput(args.update_rounds, args.seconds)
    # two threads pay off only on otherwise idle cores; when the update-only timing shows
    # them slower, a 2-thread training run would crawl for minutes and is skipped
    train_threads = [1, 2] if updates["td3/2"] > updates["td3/1"] else [1]
    if train_threads == [1]:
        print(f"  2 threads slower than 1 here ({updates['td3/2']:.0f} vs {updates['td3/1']:.0f} TD3 updates/s, "
              f"load {os.getloadavg()[0]:.1f}): full training at 1 thread only", flush=True)
    print("full training, ours and SB3 alternating ...", flush=True)
    training = train_throughput(args.rounds, train_threads, args.learning_starts, args.warm, args.window)
    print("two seeds at once ...", flush=True)
    sweep = seeds_at_once("td3", args.learning_starts, args.warm, args.window)
    flops = {algo: update_flops(algo) for algo in ("ddpg", "td3")}
    flops["td3-400-300"] = update_flops("td3", hidden=(400, 300))
    # fraction of the fp32 matmul peak each measured update reaches: once, for the table and the JSON
    roofline = {f"{a}/{t}": updates[f"{a}/{t}"] * flops[a] / 1e9 / peak[t] for a in ("ddpg", "td3") for t in (1, 2)}
    roofline["td3-400-300/1"] = updates["td3-400-300/1"] * flops["td3-400-300"] / 1e9 / peak[1]
    return {"train_threads": train_threads, "matmul_peak_gflops": {"fp32": peak, "bf16": peak_bf16},
            "update_flops": flops, "updates_per_second": updates, "roofline_fraction": roofline,
            "train_env_steps_per_second": training,
            "ratio_over_sb3": {k: v / training["sb3/" + k.split("/", 1)[1]]
                               for k, v in training.items() if not k.startswith("sb3/")},
            "two_seeds_td3": sweep}


def table(found: dict, cpu: str, load_before: tuple) -> str:
    peak, peak_bf16 = found["matmul_peak_gflops"]["fp32"], found["matmul_peak_gflops"]["bf16"]
    updates, flops, roofline = found["updates_per_second"], found["update_flops"], found["roofline_fraction"]
    training = found["train_env_steps_per_second"]
    lines = [f"CPU: {cpu}, {os.cpu_count()} cores; torch {torch.__version__}; "
             f"load average before {load_before[0]:.2f}, after {os.getloadavg()[0]:.2f}",
             f"fp32 torch.mm 2048² peak: {peak[1]:.0f} GFLOP/s (1 thread), {peak[2]:.0f} (2 threads); "
             f"bf16: {peak_bf16[1]:.0f} / {peak_bf16[2]:.0f}", "",
             "| measure | threads | DDPG | TD3 |", "|---|---|---|---|"]
    for t in (1, 2):
        lines.append(f"| ours, updates/s (filled buffer) | {t} | {updates[f'ddpg/{t}']:.0f} | "
                     f"{updates[f'td3/{t}']:.0f} |")
    lines.append(f"| ours, bfloat16 updates/s (filled buffer) | 1 | {updates['ddpg/1/bf16']:.0f} | "
                 f"{updates['td3/1/bf16']:.0f} |")
    lines.append(f"| ours at the shipped 400-300, updates/s, float32 / bfloat16 | 1 | - | "
                 f"{updates['td3-400-300/1']:.0f} / {updates['td3-400-300/1/bf16']:.0f} |")
    lines.append(f"| GFLOP per update (matmuls) | - | {flops['ddpg'] / 1e9:.3f} | {flops['td3'] / 1e9:.3f} |")
    for t in (1, 2):
        lines.append(f"| fraction of fp32 matmul roofline | {t} | {roofline[f'ddpg/{t}']:.0%} | "
                     f"{roofline[f'td3/{t}']:.0%} |")
    lines.append(f"| the same at the shipped 400-300 ({flops['td3-400-300'] / 1e9:.3f} GFLOP per update) | 1 | - | "
                 f"{roofline['td3-400-300/1']:.0%} |")
    for t in found["train_threads"]:
        for who in ("ours", "ours-bf16", "sb3"):
            lines.append(f"| {who}, Hopper-v5 env steps/s (training) | {t} | "
                         f"{training[f'{who}/ddpg/{t}']:.0f} | {training[f'{who}/td3/{t}']:.0f} |")
        for who in ("ours", "ours-bf16"):
            lines.append(f"| ratio {who} / SB3 | {t} | {training[f'{who}/ddpg/{t}'] / training[f'sb3/ddpg/{t}']:.2f} | "
                         f"{training[f'{who}/td3/{t}'] / training[f'sb3/td3/{t}']:.2f} |")
    lines.append(f"| ours, 2 seeds at once (--workers 2), aggregate env steps/s | 1 each | - | "
                 f"{found['two_seeds_td3']['aggregate']:.0f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    args = parse(argv)
    import record  # this folder is on sys.path: the script's own

    started, load_before = time.time(), os.getloadavg()
    found = measure(args)
    shown = table(found, record.cpu()["model"], load_before)
    print("\n" + shown)
    record.write(args.out, __file__, {
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "torch": torch.__version__,
                    "load_average_before": load_before, "load_average_after": os.getloadavg()},
        "settings": {"hidden_sizes": HIDDEN, "batch_size": BATCH, "lr": LR, "policy_delay": 2, "target_noise": 0.2,
                     "noise_clip": 0.5, "exploration_noise": 0.1, "learning_starts": args.learning_starts,
                     "warm_steps": args.warm, "window_steps": args.window, "rounds": args.rounds,
                     "train_threads": found["train_threads"]},
        **{k: v for k, v in found.items() if k != "train_threads"},
        "table": shown, "elapsed_s": time.time() - started,
    })


if __name__ == "__main__":
    main()
