"""What subnormal floats cost the update, and what ``flush_denormals`` buys back.

Late in a Hopper run many ReLU units are dead: their weights get exactly zero
gradient, so Adam's moments m <- 0.9 m and v <- 0.999 v decay geometrically and
spend thousands of steps in the subnormal range (below 1.2e-38), where x86
arithmetic is about 100x slower. In the 100k-step checkpoint of
results/td3/seed0, 39% of the first moments and 30% of the second moments of
the critics' 400x300 layer were subnormal.

Two measurements, printed as markdown and written to benchmarks/results/subnormal.json:

* update time of the agent and replay buffer of a real checkpoint (default
  results/td3/seed0, present after ``make train``; checkpoints are not
  committed), flushing off vs on, alternating, the checkpoint reloaded before
  every timing;
* from the reference runs' own logs, env steps/s before and after the step at
  which flushing was switched on (``metadata.json`` "extended").

    .venv/bin/python benchmarks/bench_subnormal.py [--checkpoint results/td3/seed0] [--runs results/td3] [--out F]
        [--rounds 3] [--updates 100]

A checkpoint trained with flushing on holds no subnormals (they were flushed), so the
first measurement needs one trained without it (``--flush-denormals false``).
"""

from __future__ import annotations

import argparse
import copy
import statistics
import sys
import time
from pathlib import Path

import torch

import record  # (this folder is on sys.path: the script's own; it puts the repository root there too)
from hw4lib import make_agent
from hw4lib.buffer import ReplayBuffer
from hw4lib import runs

ROOT = record.ROOT
RESULTS = ROOT / "benchmarks" / "results" / "subnormal.json"


def subnormal_share(optimizer: torch.optim.Optimizer) -> float:
    moments = [m for state in optimizer.state.values() for m in (state["exp_avg"], state["exp_avg_sq"])]
    tiny = torch.finfo(torch.float32).tiny
    return sum(int(((m != 0) & (m.abs() < tiny)).sum()) for m in moments) / sum(m.numel() for m in moments)


def update_ms(run_dir: Path, rounds: int, updates: int) -> dict[str, float]:
    """ms per TD3 update from a real checkpoint's agent and buffer, flushing off vs on, alternating;
    the checkpoint's state (subnormals included) is loaded afresh before every timing."""
    torch.set_num_threads(1)
    torch.set_flush_denormal(False)
    folder = runs.RunFolder(run_dir)
    checkpoint = folder.load_checkpoint()
    spec, config = folder.spec(), folder.agent_config()
    buffer = ReplayBuffer(spec.obs_dim, spec.act_dim, config.buffer_size, seed=0)
    buffer.load_state_dict(checkpoint.buffer)
    agent = make_agent(spec, config, seed=0)
    samples: dict[bool, list[float]] = {False: [], True: []}
    share = float("nan")
    for r in range(rounds + 1):  # round 0 warms up
        for flush in (False, True):
            torch.set_flush_denormal(False)
            # a copy: Adam's load_state_dict keeps the given tensors, which a flushed step then rewrites in place
            agent.load_state_dict(copy.deepcopy(checkpoint.agent))
            if r == 0 and not flush:
                share = subnormal_share(agent.critic_opt)
            torch.set_flush_denormal(flush)
            t = time.perf_counter()
            for _ in range(updates):
                agent.update(buffer.sample(config.batch_size))
            if r:
                samples[flush].append((time.perf_counter() - t) / updates * 1e3)
    torch.set_flush_denormal(False)
    return {"checkpoint_step": checkpoint.state.step, "subnormal_share_of_critic_moments": share,
            "unflushed_ms": statistics.median(samples[False]), "flushed_ms": statistics.median(samples[True])}


def run_rates(root: Path, window: int = 15_000) -> list[dict]:
    """env steps/s in the ``window`` steps before and after flushing was switched on, per seed."""
    out = []
    for meta in sorted(root.glob("seed*/metadata.json")):
        run = runs.load_run(meta.parent)
        switch = next((e["from_step"] for e in run.metadata.get("extended", []) if e.get("flush_denormals")), None)
        if switch is None:
            continue
        step, wall = run.episodes["step"], run.episodes["wall_time"]

        def rate(lo: int, hi: int) -> float:
            inside = (step >= lo) & (step <= hi)
            s, w = step[inside], wall[inside]
            return float((s[-1] - s[0]) / (w[-1] - w[0])) if len(s) > 1 else float("nan")

        out.append({"run": str(meta.parent.relative_to(ROOT)), "switch_step": switch,
                    "unflushed_steps_per_s": rate(switch - window, switch),
                    "flushed_steps_per_s": rate(switch + 1, switch + window)})
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=3, help="alternating timing rounds (default: 3)")
    parser.add_argument("--updates", type=int, default=100, help="updates per timing (default: 100)")
    parser.add_argument("--checkpoint", type=Path, default=ROOT / "results" / "td3" / "seed0",
                        help="run folder with a checkpoint late in training (default: results/td3/seed0)")
    parser.add_argument("--out", type=Path, default=RESULTS,
                        help=f"JSON to write (default: {RESULTS.relative_to(ROOT)})")
    parser.add_argument("--runs", type=Path, default=ROOT / "results" / "td3",
                        help="sweep folder whose seeds switched flushing on (default: results/td3)")
    args = parser.parse_args(argv)
    if not (args.checkpoint / "checkpoint.pt").exists():
        sys.exit(f"error: no checkpoint in {args.checkpoint}; train one first (make train), or pass --checkpoint")
    timing = update_ms(args.checkpoint, args.rounds, args.updates)
    rates = run_rates(args.runs.resolve()) if args.runs.is_dir() else []
    print(f"| update from {args.checkpoint.name}'s checkpoint at step {timing['checkpoint_step']} (1 thread) | ms |")
    print("|---|---|")
    print(f"| flushing off ({100 * timing['subnormal_share_of_critic_moments']:.0f}% of the critics' Adam moments "
          f"subnormal) | {timing['unflushed_ms']:.2f} |")
    print(f"| same, `flush_denormals=True` | {timing['flushed_ms']:.2f} |")
    print(f"| speed-up | {timing['unflushed_ms'] / timing['flushed_ms']:.2f}x |")
    if rates:
        print("\n| run | switched at step | steps/s before | steps/s after |\n|---|---|---|---|")
        for r in rates:
            print(f"| {r['run']} | {r['switch_step']} | {r['unflushed_steps_per_s']:.1f} | "
                  f"{r['flushed_steps_per_s']:.1f} |")
    record.write(args.out, __file__, {"checkpoint": str(args.checkpoint), "update": timing, "runs": rates,
                                      "rounds": args.rounds, "updates": args.updates})


if __name__ == "__main__":
    main()
