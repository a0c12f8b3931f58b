"""Where one TD3 training step's time goes: ours on each update path, and SBX's, on one core, step by step in turn.

Ours: the loop's pieces timed one by one on a Hopper-v5 env and a buffer filled by 2,000 random steps
(act with exploration noise, env step, store, sample, the critics' gradients, their Adam step, the
actor's gradients, its Adam step, the soft updates: the last three every second step), next to the
matrix products' floor, the FLOPs of one update (``bench_train.update_flops``) at the speed this
process measures for a 256 x 256 x 256 ``torch.mm``. Then ``torch.profiler``'s table of the manual
update's operators. SBX: its ``train()`` (one gradient step, blocking until XLA is done) and its
``predict`` + env step. Pinned to one core, one thread everywhere; writes
benchmarks/results/step_profile.json.

    .venv/bin/python benchmarks/profile_step.py [--core 1] [--steps 400] [--no-sbx] [--out F]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "step_profile.json"
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))


def soft_pairs(agent) -> list[tuple[list, list]]:
    """(target, online) tensors of the soft updates as ``agent.update`` steps them, φ_tar then θ_tar: on the
    manual path each network's parameters are views of one flat tensor (one kernel per network), so that
    tensor, seen through the parameters' shared storage; on the autograd path the parameters themselves."""
    import torch

    def tensors(net) -> list:
        params = list(net.parameters())
        if len({p.untyped_storage().data_ptr() for p in params}) > 1:
            return params
        p = params[0]
        return [torch.empty(0, dtype=p.dtype, device=p.device).set_(p.untyped_storage())]

    return [(tensors(agent.critic_target), tensors(agent.critic)),
            (tensors(agent.actor_target), tensors(agent.actor))]


def ours(path: str, steps: int, hidden: tuple[int, ...]) -> dict:
    import numpy as np

    from bench_peers import SETTINGS
    from hw4lib import TD3Config, make_agent
    from hw4lib.buffer import ReplayBuffer
    from hw4lib.envs import env_spec, make_env
    from hw4lib.networks import soft_update

    s = SETTINGS
    env = make_env("Hopper-v5")
    spec = env_spec(env, "Hopper-v5")
    agent = make_agent(spec, TD3Config(hidden_sizes=hidden, batch_size=s["batch_size"], actor_lr=s["lr"],
                                       critic_lr=s["lr"], behavior_actor="online", update_path=path), seed=0)
    buffer = ReplayBuffer(spec.obs_dim, spec.act_dim, s["buffer_size"], seed=0)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    times: dict[str, list[float]] = {}
    pairs = soft_pairs(agent)

    def timed(name, fn, *args):
        t = time.perf_counter()
        out = fn(*args)
        times.setdefault(name, []).append(time.perf_counter() - t)
        return out

    for i in range(2000 + steps):
        measured = i >= 2000
        if measured:
            unit = timed("act", agent.act_unit, obs, True)
            next_obs, reward, term, trunc, _ = timed("env step", env.step, agent.scaler.to_env(unit))
            timed("store", buffer.add, obs, unit, reward, next_obs, term)
            batch = timed("sample", buffer.sample, s["batch_size"])
            info = timed("critic gradients", agent.critic_grads, batch)
            timed("critic Adam", agent.critic_opt.step)
            agent.updates += 1
            if agent.actor_update_due():
                timed("actor gradients", agent.actor_grads, batch)
                timed("actor Adam", agent.actor_opt.step)
                timed("soft updates", lambda: [soft_update(t, o, agent.config.tau) for t, o in pairs])
            timed("losses to floats", lambda: {k: float(v) for k, v in info.items()})
            yield  # the next contender's step: slow and fast spells of a shared machine hit all alike
        else:  # the warm-up: uniform actions, no updates
            unit = rng.uniform(-1, 1, spec.act_dim).astype(np.float32)
            next_obs, reward, term, trunc, _ = env.step(agent.scaler.to_env(unit))
            buffer.add(obs, unit, reward, next_obs, term)
        obs = env.reset()[0] if term or trunc else next_obs
    per_step = {name: sum(v) / steps * 1e6 for name, v in times.items()}  # µs per env step
    torch_ops = profiler_table(agent, buffer, s["batch_size"]) if path == "manual" else None
    return {"us_per_step": per_step, "total_us": sum(per_step.values()), "profiler_table": torch_ops}


def profiler_table(agent, buffer, batch_size: int) -> str:
    """torch.profiler's operator table (by input shape) over 40 updates."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        for _ in range(40):
            agent.update(buffer.sample(batch_size))
    return prof.key_averages(group_by_input_shape=True).table(
        sort_by="self_cpu_time_total", row_limit=20, max_name_column_width=28, max_shapes_column_width=56)


def sbx(steps: int, hidden: tuple[int, ...]) -> dict:
    import gymnasium as gym
    import jax

    from bench_peers import SETTINGS
    from sbx import TD3

    s = SETTINGS
    env = gym.make("Hopper-v5")
    model = TD3("MlpPolicy", env, learning_rate=s["lr"], buffer_size=s["buffer_size"], learning_starts=1000,
                batch_size=s["batch_size"], policy_kwargs=dict(net_arch=list(hidden)), seed=0, verbose=0)
    model.learn(2000)  # fills the buffer, compiles the update
    obs, _ = env.reset(seed=0)
    train, act = [], []
    for _ in range(steps):
        t = time.perf_counter()
        action, _ = model.predict(obs, deterministic=False)
        obs, _, term, trunc, _ = env.step(action)
        act.append(time.perf_counter() - t)
        if term or trunc:
            obs, _ = env.reset()
        t = time.perf_counter()
        model.train(gradient_steps=1, batch_size=s["batch_size"])
        jax.block_until_ready(model.policy.qf_state.params)
        train.append(time.perf_counter() - t)
        yield
    return {"us_per_step": {"predict + env step": statistics.mean(act) * 1e6,
                            "train() incl. sampling": statistics.mean(train) * 1e6},
            "total_us": (statistics.mean(act) + statistics.mean(train)) * 1e6}


def parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--core", type=int, default=1, help="the core to pin to (default: 1)")
    parser.add_argument("--steps", type=int, default=400, help="measured training steps each (default: 400)")
    parser.add_argument("--hidden", type=int, nargs="+", default=[256, 256], help="hidden widths (default: 256 256)")
    parser.add_argument("--no-sbx", action="store_true", help="ours only")
    parser.add_argument("--out", type=Path, default=OUT, help=f"JSON file (default: {OUT.relative_to(ROOT)})")
    return parser.parse_args(argv)


def in_turn(stepping: dict) -> dict:
    """Run the contenders' generators one training step each in turn; name -> what each returned."""
    found = {}
    while stepping:
        for name, contender in list(stepping.items()):
            try:
                next(contender)
            except StopIteration as done:
                found[name] = done.value
                del stepping[name]
    return found


def table(found: dict, head: str, floor_us: float) -> str:
    lines = [head, "", "| µs per training step | ours, manual | ours, autograd |", "|---|---|---|"]
    for name in found["manual"]["us_per_step"]:
        lines.append(f"| {name} | {found['manual']['us_per_step'][name]:.0f} | "
                     f"{found['autograd']['us_per_step'].get(name, float('nan')):.0f} |")
    manual, autograd = found["manual"]["total_us"], found["autograd"]["total_us"]
    lines.append(f"| **whole step** | **{manual:.0f}** | **{autograd:.0f}** |")
    lines.append(f"| matrix products' floor of the update, at the 256³ mm speed | {floor_us:.0f} | {floor_us:.0f} |")
    if "sbx" in found:
        lines += ["", "| µs per training step | SBX |", "|---|---|"]
        lines += [f"| {k} | {v:.0f} |" for k, v in found["sbx"]["us_per_step"].items()]
        lines.append(f"| **whole step** | **{found['sbx']['total_us']:.0f}** |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    args = parse(argv)
    import record
    from bench_peers import ONE_THREAD
    from bench_train import matmul_peak, update_flops

    os.environ.update(ONE_THREAD)  # before jax is imported; torch's own thread count below
    os.sched_setaffinity(0, {args.core})
    import torch

    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    hidden = tuple(args.hidden)
    load = os.getloadavg()
    speed = matmul_peak(1, n=256, reps=400)  # the products' own size, not the 2048² peak
    floor_us = update_flops("td3", hidden=hidden) / 1e9 / speed * 1e6
    stepping = {"manual": ours("manual", args.steps, hidden), "autograd": ours("autograd", args.steps, hidden)}
    if not args.no_sbx:
        stepping["sbx"] = sbx(args.steps, hidden)
    found = in_turn(stepping)
    cpu = record.cpu()["model"]
    shown = table(found, f"CPU: {cpu}, core {args.core}; load average before {load[0]:.2f}; TD3 "
                  f"{'-'.join(map(str, hidden))}, batch 256; 256³ torch.mm {speed:.0f} GFLOP/s here", floor_us)
    print(shown + "\n\n" + found["manual"]["profiler_table"])
    record.write(args.out, __file__, {"core": args.core, "load_average_before": load,
                                      "load_average_after": os.getloadavg(), "hidden_sizes": hidden,
                                      "mm_256_gflops": speed, "update_flops_floor_us": floor_us, "found": found,
                                      "table": shown})


if __name__ == "__main__":
    main()
