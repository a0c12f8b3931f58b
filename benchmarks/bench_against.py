"""One update's time with this work tree's hw4lib against a commit's, in one process, the two agents taking
turns update by update on the same batches (this VM's speed drifts by a third within seconds, so timings of
two processes, or of whole seconds one after the other, cannot tell a few per cent apart), and whether they
end with the same parameters, bit for bit.

    taskset -c 0 .venv/bin/python benchmarks/bench_against.py REV [--updates 1500] [--out F]

REV's hw4lib is read with ``git archive`` and imported as a package of another name. Cases: TD3 and DDPG,
Hopper's sizes, 256-256 with batch 256 (the benchmark's) and 16-16 with batch 16 (the tests' runs), one thread,
the default route. Prints a markdown table and writes benchmarks/results/against.json (a few minutes).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import io
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import torch

import record  # (this folder is on sys.path: the script's own)
import hw4lib
from bench_train import HOPPER, RESULTS, agent_config, in_turns

OUT = RESULTS.with_name("against.json")
CASES = [(algo, hidden) for algo in ("td3", "ddpg") for hidden in ((256, 256), (16, 16))]
NETS = ("actor", "critic", "actor_target", "critic_target")


def import_at(rev: str, folder: Path):
    """hw4lib as of ``rev``, imported as the package ``hw4lib_<rev>``."""
    data = subprocess.run(["git", "-C", str(record.ROOT), "archive", rev, "hw4lib"], capture_output=True,
                          check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(folder, filter="data")
    name = f"hw4lib_{rev}"
    (folder / "hw4lib").rename(folder / name)
    sys.path.insert(0, str(folder))
    return importlib.import_module(name)


def turn_by_turn(packages: dict, updates: int, algo: str, hidden: tuple[int, int]) -> dict:
    """µs per update of each package's agent (the first 100 updates not timed), and whether they end equal."""
    batch_size = hidden[0]
    config = dataclasses.replace(agent_config(algo, hidden=hidden), batch_size=batch_size)
    # each package's own config class: make_agent tells TD3 from DDPG by it
    agents = {name: pkg.make_agent(HOPPER, getattr(pkg, type(config).__name__)(**dataclasses.asdict(config)), seed=0)
              for name, pkg in packages.items()}
    timed = in_turns(agents, batch_size, updates, warmup=100)
    first, second = agents.values()
    same = all(torch.equal(p, q) for net in NETS
               for p, q in zip(getattr(first, net).parameters(), getattr(second, net).parameters()))
    return {**timed, "same_parameters": same}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rev", help="the commit to compare with (anything git archive takes)")
    parser.add_argument("--updates", type=int, default=1500, help="timed updates per agent and case (default 1500)")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    rev = subprocess.run(["git", "-C", str(record.ROOT), "rev-parse", "--short", args.rev], capture_output=True,
                         text=True, check=True).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        packages = {rev: import_at(rev, Path(tmp)), "work tree": hw4lib}
        cases = {f"{algo} {hidden[0]}-{hidden[1]}": turn_by_turn(packages, args.updates, algo, hidden)
                 for algo, hidden in CASES}
    print(f"| case | {rev}, µs per update | work tree, µs | ratio | same parameters |\n|---|---|---|---|---|")
    for case, row in cases.items():
        print(f"| {case} | {row[rev]:.0f} | {row['work tree']:.0f} | {row['work tree'] / row[rev]:.3f} "
              f"| {row['same_parameters']} |")
    record.write(args.out, __file__, {"against": rev, "updates": args.updates, "cases": cases})


if __name__ == "__main__":
    main()
