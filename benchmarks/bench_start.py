"""What hw4lib's own Adam (``agents.Adam``: torch's without its torch.compile wrappers) saves, against
``torch.optim.Adam``, measured side by side and alternating:

* start: a fresh process's seconds from its start to the end of its first TD3 update (import, agent, the first
  optimizer steps), and whether ``torch._dynamo`` was imported on the way;
* per update: one TD3 update's mean microseconds (Hopper's sizes, 256-256, batch 256, one thread, the default
  route) with each optimizer, in one process, the two agents taking turns on the same batches.

    taskset -c 0 .venv/bin/python benchmarks/bench_start.py [--starts 5] [--updates 5000] [--out F]

Prints a markdown table and writes benchmarks/results/start.json (about two minutes).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

import torch

import record  # (this folder is on sys.path: the script's own)
from bench_train import BATCH, HOPPER, RESULTS, agent_config, in_turns
from hw4lib import agents, make_agent

OUT = RESULTS.with_name("start.json")
OPTIMIZERS = {"torch.optim.Adam": torch.optim.Adam, "agents.Adam": agents.Adam}

# One fresh process: its clock starts before `import torch`; argv[1] names the optimizer class to train with.
FIRST_UPDATE = """
import time; start = time.perf_counter()
import json, sys, torch
sys.path[:0] = [{root!r}, {bench!r}]
from bench_train import HOPPER, agent_config, filled_buffer
from hw4lib import agents, make_agent
if sys.argv[1] == "torch.optim.Adam":
    agents.Adam = torch.optim.Adam
agent = make_agent(HOPPER, agent_config("td3"), seed=0)
agent.update(filled_buffer(1000).sample(256))
print(json.dumps({{"seconds": time.perf_counter() - start, "dynamo": "torch._dynamo" in sys.modules}}))
"""


def first_update(name: str) -> dict:
    code = FIRST_UPDATE.format(root=str(record.ROOT), bench=str(Path(__file__).parent))
    out = subprocess.run([sys.executable, "-c", code, name], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def per_update_us(updates: int) -> dict[str, float]:
    """One update's mean time with each optimizer (``bench_train.in_turns``, after 200 untimed turns)."""
    agents = {}
    for name, cls in OPTIMIZERS.items():
        agent = make_agent(HOPPER, agent_config("td3"), seed=0)
        agent.actor_opt = cls(agent.actor_opt.param_groups[0]["params"], lr=agent.config.actor_lr, fused=True)
        agent.critic_opt = cls(agent.critic_opt.param_groups[0]["params"], lr=agent.config.critic_lr, fused=True)
        agents[name] = agent
    return in_turns(agents, BATCH, updates, warmup=200)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--starts", type=int, default=5, help="fresh processes per optimizer (default 5)")
    parser.add_argument("--updates", type=int, default=5000, help="timed updates per optimizer (default 5000)")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    starts: dict[str, list[dict]] = {name: [] for name in OPTIMIZERS}
    for _ in range(args.starts):
        for name in OPTIMIZERS:
            starts[name].append(first_update(name))
    update = per_update_us(args.updates)
    rows = {name: {"start_s_median": statistics.median(s["seconds"] for s in starts[name]),
                   "start_s": [round(s["seconds"], 3) for s in starts[name]],
                   "imports_torch_dynamo": all(s["dynamo"] for s in starts[name]),
                   "update_us_median": update[name]} for name in OPTIMIZERS}
    print("| optimizer | start to first update, s (median) | imports torch._dynamo | one TD3 update, µs |")
    print("|---|---|---|---|")
    for name, row in rows.items():
        print(f"| {name} | {row['start_s_median']:.2f} | {row['imports_torch_dynamo']} "
              f"| {row['update_us_median']:.0f} |")
    record.write(args.out, __file__, {"args": vars(args) | {"out": str(args.out)}, "optimizers": rows})


if __name__ == "__main__":
    main()
