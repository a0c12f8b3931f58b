"""The update alone, on its three ways of computing (manual path on oneDNN, manual on torch's BLAS,
autograd), in one process, in alternating blocks of 30 updates on the same batches: ms per update.
Prints a markdown table with the CPU model and writes benchmarks/results/routes-<hidden>.json
(routes-<hidden>-batch<B>.json for a batch other than 256).

    taskset -c 0 .venv/bin/python benchmarks/bench_routes.py --hidden 256 256 [--batch 256] [--profile] [--quick]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch

import record  # (this folder is on sys.path: the script's own; it puts the root there too)
from hw4lib import TD3Config, make_agent
from hw4lib.buffer import ReplayBuffer
from hw4lib.envs import EnvSpec

ROUTES = {"manual, oneDNN": dict(update_path="manual", matmul="onednn"),
          "manual, BLAS": dict(update_path="manual", matmul="blas"),
          "autograd": dict(update_path="autograd")}
SPEC = EnvSpec("none", obs_dim=11, act_dim=3, action_low=(-1.0,) * 3, action_high=(1.0,) * 3)  # Hopper's


def parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hidden", type=int, nargs="+", default=[256, 256])
    parser.add_argument("--batch", type=int, default=256, help="minibatch size M (default 256)")
    parser.add_argument("--blocks", type=int, default=8, help="alternating blocks of 30 updates each (the first "
                        "is warm-up)")
    parser.add_argument("--profile", action="store_true",
                        help="then torch.profiler's table of 40 updates on the route 'auto' takes here")
    parser.add_argument("--quick", action="store_true", help="2 blocks of 3 updates: a check that it runs")
    parser.add_argument("--out", type=Path, default=None,
                        help="JSON file (default: benchmarks/results/routes-<hidden>.json)")
    args = parser.parse_args(argv)
    batch = "" if args.batch == 256 else f"-batch{args.batch}"
    args.out = args.out or record.RESULTS / f"routes-{'-'.join(map(str, args.hidden))}{batch}.json"
    return args


def batches(n: int, size: int) -> list:
    """``n`` batches of ``size`` from a buffer of 3,000 random transitions (Hopper's sizes)."""
    buffer, rng = ReplayBuffer(11, 3, 100_000, seed=0), np.random.default_rng(0)
    for _ in range(3000):
        buffer.add(rng.standard_normal(11), rng.uniform(-1, 1, 3), rng.standard_normal(), rng.standard_normal(11),
                   False)
    return [buffer.sample(size) for _ in range(n)]


def measure(hidden: tuple[int, ...], blocks: int, batch_list: list) -> dict[str, list[float]]:
    """ms per update of each route, one value per block; the routes alternate block by block."""
    size = len(batch_list[0].reward)
    agents = {name: make_agent(SPEC, TD3Config(hidden_sizes=hidden, batch_size=size, **kw), seed=0)
              for name, kw in ROUTES.items()}
    times: dict[str, list[float]] = {name: [] for name in agents}
    for _ in range(blocks):
        for name, agent in agents.items():
            start = time.perf_counter()
            for batch in batch_list:
                agent.update(batch)
            times[name].append((time.perf_counter() - start) / len(batch_list) * 1e3)
    return times


def profile_table(hidden: tuple[int, ...], batch_list: list) -> tuple[str, str]:
    """torch.profiler's operator table over the batches and 10 more, on the route 'auto' takes here."""
    from torch.profiler import profile

    agent = make_agent(SPEC, TD3Config(hidden_sizes=hidden, batch_size=len(batch_list[0].reward)), seed=0)
    for batch in batch_list:
        agent.update(batch)
    with profile() as prof:
        for batch in batch_list + batch_list[:10]:
            agent.update(batch)
    route = f"update_path {agent.config.update_path}, matmul {agent.config.matmul}"
    return route, prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15, max_name_column_width=40)


def main(argv: list[str] | None = None) -> None:
    args = parse(argv)
    torch.set_num_threads(1)
    hidden = tuple(args.hidden)
    batch_list = batches(3 if args.quick else 30, args.batch)
    times = measure(hidden, 2 if args.quick else args.blocks, batch_list)
    median = {name: statistics.median(t[1:]) for name, t in times.items()}
    print(f"CPU: {record.cpu()['model']}; TD3 {'-'.join(map(str, hidden))}, batch {args.batch}, one thread\n")
    print("| route | ms per update (median of blocks 2..) |\n|---|---|")
    for name, ms in median.items():
        print(f"| {name} | {ms:.2f} |")
    found = {"hidden_sizes": hidden, "batch_size": args.batch, "threads": 1, "updates_per_block": len(batch_list),
             "ms_per_update_blocks": times, "ms_per_update_median": median}
    if args.profile:
        route, table = profile_table(hidden, batch_list)
        print(f"\ntorch.profiler, {len(batch_list) + min(10, len(batch_list))} updates, {route}:\n{table}")
        found |= {"profile_route": route, "profile_table": table}
    record.write(args.out, __file__, found)


if __name__ == "__main__":
    main()
