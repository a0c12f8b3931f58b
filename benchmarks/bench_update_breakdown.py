"""Where one TD3 update's time goes, phase by phase, against what its matrix products alone would take.

For TD3 at the benchmark's sizes (256-256, batch 256, float32, one thread) it times each
phase of ``DDPG.update`` on a filled buffer, next to the FLOPs of that phase's matrix
products and the time those FLOPs take at the measured ``torch.mm`` peak. It also times
the whole update with 8-8 networks and batch 8, where the products cost next to nothing:
that is the fixed cost per update (Python, the dispatcher, autograd, Adam's bookkeeping).

    .venv/bin/python benchmarks/bench_update_breakdown.py [--seconds 2] [--rounds 3] [--out F]

Prints a markdown table and writes benchmarks/results/update_breakdown.json (about a minute).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch

import record  # (this folder is on sys.path: the script's own)
from bench_train import BATCH, HIDDEN, HOPPER, RESULTS, agent_config, filled_buffer, matmul_peak, phase_flops
from hw4lib import make_agent
from hw4lib.networks import soft_update

OUT = RESULTS.with_name("update_breakdown.json")


def per_call_us(fn, seconds: float, rounds: int) -> float:
    """Median over rounds of the mean time per call, in microseconds."""
    fn()
    samples = []
    for _ in range(rounds):
        n, start = 0, time.perf_counter()
        while n < 3 or time.perf_counter() - start < seconds:
            fn()
            n += 1
        samples.append((time.perf_counter() - start) / n * 1e6)
    return statistics.median(samples)


def phases(hidden=HIDDEN, batch: int = BATCH) -> tuple[dict, dict]:
    """name -> callable for each phase of one TD3 update, and name -> matmul FLOPs of that phase."""
    agent = make_agent(HOPPER, agent_config("td3", hidden=hidden), seed=0)
    buffer = filled_buffer()
    for _ in range(20):  # past Adam's first steps
        agent.update(buffer.sample(batch))
    b = buffer.sample(batch)
    actor_params = list(agent.actor.parameters())

    def critic_forward_backward() -> None:
        loss, _ = agent.critic_loss(b)
        agent.critic_opt.zero_grad(set_to_none=True)
        loss.backward()

    def actor_forward_backward() -> None:
        loss, _ = agent.actor_loss(b)
        agent.actor_opt.zero_grad(set_to_none=True)
        loss.backward(inputs=actor_params)

    def soft_updates() -> None:
        soft_update(agent.critic_target.parameters(), agent.critic.parameters(), agent.config.tau)
        soft_update(agent.actor_target.parameters(), agent.actor.parameters(), agent.config.tau)

    critic_forward_backward()
    actor_forward_backward()  # both optimizers have gradients to step with
    calls = {
        "sample a batch": lambda: buffer.sample(batch),
        "TD target (Eq. 5), no grad": lambda: agent.td_target(b),
        "critic loss, forward + backward (TD target included)": critic_forward_backward,
        "critic Adam step": agent.critic_opt.step,
        "actor loss (Eq. 6), forward + backward": actor_forward_backward,
        "actor Adam step": agent.actor_opt.step,
        "soft target updates": soft_updates,
    }
    parts = phase_flops("td3", HOPPER.obs_dim, HOPPER.act_dim, hidden, batch)
    flops = {
        "TD target (Eq. 5), no grad": parts["td_target"],
        "critic loss, forward + backward (TD target included)": parts["critic_step"],
        "actor loss (Eq. 6), forward + backward": parts["actor_step"],
    }
    return calls, flops


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="seconds per timing (default: 2)")
    parser.add_argument("--rounds", type=int, default=3, help="timings per phase, median reported (default: 3)")
    parser.add_argument("--out", type=Path, default=OUT, help="JSON file (default: benchmarks/results/"
                        "update_breakdown.json)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    peak = matmul_peak(1)  # GFLOP/s
    calls, flops = phases()
    delay = agent_config("td3").policy_delay
    # per update: the critic phases every time, the actor phases and soft updates once per `delay`
    weight = {name: 1.0 / delay if name.startswith(("actor", "soft")) else 1.0 for name in calls}
    measured = {name: per_call_us(fn, args.seconds, args.rounds) for name, fn in calls.items()}

    def whole(hidden, batch: int) -> float:
        agent, buffer = make_agent(HOPPER, agent_config("td3", hidden=hidden), seed=0), filled_buffer()
        return per_call_us(lambda: agent.update(buffer.sample(batch)), args.seconds, args.rounds)

    full, fixed = whole(HIDDEN, BATCH), whole((8, 8), 8)

    rows = []
    print(f"CPU: {record.cpu()['model']}; TD3 update, {HIDDEN[0]}-{HIDDEN[1]}, batch {BATCH}, float32, 1 thread; "
          f"measured fp32 matmul peak {peak:.0f} GFLOP/s\n")
    print("| phase | per update | µs per call | matmul GFLOP | µs at the matmul peak | measured / peak |")
    print("|---|---|---|---|---|---|")
    for name, us in measured.items():
        f = flops.get(name, 0)
        at_peak = f / (peak * 1e9) * 1e6
        rows.append({"phase": name, "per_update": weight[name], "us": us, "gflop": f / 1e9, "us_at_peak": at_peak})
        ratio = f"{us / at_peak:.2f}x" if f else "-"
        print(f"| {name} | {weight[name]:g} | {us:.0f} | {f / 1e9:.3f} | {at_peak:.0f} | {ratio} |")
    summed = sum(r["us"] * r["per_update"] for r in rows if not r["phase"].startswith("TD target"))
    floor = sum(r["us_at_peak"] * r["per_update"] for r in rows if not r["phase"].startswith("TD target"))
    print(f"\nphases summed per update (TD target counted inside the critic loss): {summed:.0f} µs; "
          f"their matmuls at the peak: {floor:.0f} µs")
    print(f"whole update, {HIDDEN[0]}-{HIDDEN[1]}, batch {BATCH}: {full:.0f} µs ({1e6 / full:.0f} updates/s, "
          f"{floor / full:.0%} of the matmul roofline)")
    print(f"whole update, 8-8, batch 8 (the fixed cost per update): {fixed:.0f} µs")
    record.write(args.out, __file__, {"peak_gflops": peak, "phases": rows, "phases_sum_us": summed,
                                      "matmul_floor_us": floor, "update_us": full, "fixed_update_us": fixed,
                                      "seconds": args.seconds, "rounds": args.rounds})


if __name__ == "__main__":
    main()
