"""The update alone, on its three ways of computing (manual path on oneDNN, manual on torch's BLAS,
autograd), in one process, in alternating blocks of 30 updates on the same batches: ms per update.

    taskset -c 0 .venv/bin/python benchmarks/bench_routes.py --hidden 256 256
"""

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from hw4lib import TD3Config, make_agent  # noqa: E402
from hw4lib.buffer import ReplayBuffer  # noqa: E402
from hw4lib.envs import EnvSpec  # noqa: E402
from hw4lib.runs import cpu_model  # noqa: E402

ROUTES = {"manual, oneDNN": dict(update_path="manual", matmul="onednn"),
          "manual, BLAS": dict(update_path="manual", matmul="blas"),
          "autograd": dict(update_path="autograd")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hidden", type=int, nargs="+", default=[256, 256])
    parser.add_argument("--blocks", type=int, default=8, help="alternating blocks of 30 updates each (the first "
                        "is warm-up)")
    parser.add_argument("--profile", action="store_true",
                        help="then torch.profiler's table of 40 updates on the route 'auto' takes here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    spec = EnvSpec("none", obs_dim=11, act_dim=3, action_low=(-1.0,) * 3, action_high=(1.0,) * 3)  # Hopper's
    buffer, rng = ReplayBuffer(11, 3, 100_000, seed=0), np.random.default_rng(0)
    for _ in range(3000):
        buffer.add(rng.standard_normal(11), rng.uniform(-1, 1, 3), rng.standard_normal(), rng.standard_normal(11),
                   False)
    agents = {name: make_agent(spec, TD3Config(hidden_sizes=tuple(args.hidden), batch_size=256, **kw), seed=0)
              for name, kw in ROUTES.items()}
    batches = [buffer.sample(256) for _ in range(30)]
    times = {name: [] for name in agents}
    for _ in range(args.blocks):
        for name, agent in agents.items():
            start = time.perf_counter()
            for batch in batches:
                agent.update(batch)
            times[name].append((time.perf_counter() - start) / len(batches) * 1e3)
    print(f"CPU: {cpu_model()}; TD3 {'-'.join(map(str, args.hidden))}, batch 256, one thread\n")
    print("| route | ms per update (median of blocks 2..) |\n|---|---|")
    for name, t in times.items():
        print(f"| {name} | {statistics.median(t[1:]):.2f} |")
    if args.profile:
        from torch.profiler import profile

        agent = make_agent(spec, TD3Config(hidden_sizes=tuple(args.hidden), batch_size=256), seed=0)
        for batch in batches:
            agent.update(batch)
        with profile() as prof:
            for batch in batches + batches[:10]:
                agent.update(batch)
        print(f"\ntorch.profiler, 40 updates, update_path {agent.config.update_path}, matmul {agent.config.matmul}:")
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15, max_name_column_width=40))


if __name__ == "__main__":
    main()
