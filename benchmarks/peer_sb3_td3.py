"""Stable-Baselines3's TD3 on our protocol: the peer of ``results/ablations/td3-online``.

Trains SB3's TD3 with the settings of our online-actor TD3 arm (SETTINGS below) on Hopper-v5 and
writes each seed as a run folder of our contract (``results/peers/sb3-td3/seed<S>``), so that
``python -m hw4lib summary``, ``hw4lib.analysis`` and the notebooks read it like any group:

* evaluated by our episode runner (``hw4lib.rollout.run_episode``), every ``--eval-every`` env steps
  after that step's update, 10 deterministic episodes from the evaluation start states our runs of
  the same seed use (``evaluation_seeds``);
* ``config.json`` holds our TD3Config / TrainConfig of the same settings (so the folder loads as a TD3
  run) and, under ``peer``, the library, its version, every SB3 argument and where SB3 and we differ;
* ``final.pt`` holds SB3's actor and critics converted to our layout, so ``python -m hw4lib evaluate``
  and ``render`` work on the folder too.

SB3 is a benchmark-only dependency (``requirements-bench.txt``); nothing in hw4lib or tests imports it.
A run is not resumable (SB3 keeps no exact-resume state): a folder left unfinished is refused until it
is moved away, so a restarted seed is always one stretch from step 0.

    .venv/bin/python benchmarks/peer_sb3_td3.py --seeds 0 1          # one process per seed, at once
    .venv/bin/python benchmarks/peer_sb3_td3.py --seeds 0 --total-steps 20000 --out /tmp/peer   # a try
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hw4lib import runs  # noqa: E402
from hw4lib.config import TD3Config, TrainConfig  # noqa: E402
from hw4lib.envs import env_spec, make_env  # noqa: E402
from hw4lib.rollout import evaluation_seeds, run_episode  # noqa: E402

ENV_ID = "Hopper-v5"
HIDDEN = (400, 300)
# SB3's TD3 arguments: those of results/ablations/td3-online, one by one
SETTINGS = dict(learning_rate=1e-3, buffer_size=1_000_000, learning_starts=10_000, batch_size=256, tau=0.005,
                gamma=0.99, train_freq=1, gradient_steps=1, policy_delay=2, target_policy_noise=0.2,
                target_noise_clip=0.5, exploration_noise=0.1, net_arch=list(HIDDEN), device="cpu")
# the same settings in our configs: the folder then loads, plots and pairs as a TD3 run
OURS = TD3Config(hidden_sizes=HIDDEN, actor_lr=1e-3, critic_lr=1e-3, batch_size=256, buffer_size=1_000_000,
                 learning_starts=10_000, behavior_actor="online", exploration_noise=0.1, target_noise=0.2,
                 noise_clip=0.5, policy_delay=2, tau=0.005, gamma=0.99)
DIFFERENCES = [
    "actor and critics: nn.Linear's default initialisation in both, drawn from different generators",
    "critics: two separate MLPs (SB3) vs one module holding both as stacked weights (ours); the same loss, "
    "the sum of the two critics' mean squared TD errors, and one Adam over both critics in each",
    "Adam: torch.optim.Adam with defaults (SB3) vs the same rule with fused=True (ours); lr 1e-3, eps 1e-8 both",
    "random numbers: SB3 draws exploration noise from numpy's global generator, warm-up actions from "
    "action_space.sample() and minibatch indices from numpy's global generator; ours from one generator each",
    "truncation: SB3 stores done with a timeout flag (handle_timeout_termination) and the real final "
    "observation, so only termination stops bootstrapping; ours stores `terminated` alone: the same targets",
    "evaluation: ours runs after the update of the evaluation step; so does this script (at rollout start)",
    "observations: float32 in SB3's buffer and ours; no normalisation in either",
    "subnormal floats flushed to zero in both (torch.set_flush_denormal, as TrainConfig.flush_denormals)",
]


def _our_weights(model) -> dict:
    """SB3's actor and twin critics as our ``final.pt``: Actor.net.{0,2,4} and Critic's stacked (K, in, out)."""
    actor = {f"net.{i}.{p}": model.actor.mu[i].state_dict()[p].clone() for i in (0, 2, 4) for p in ("weight", "bias")}
    critic = {}
    for layer, i in enumerate((0, 2, 4)):
        critic[f"weights.{layer}"] = torch.stack([q[i].weight.detach().T for q in model.critic.q_networks]).contiguous()
        critic[f"biases.{layer}"] = torch.stack([q[i].bias.detach()[None] for q in model.critic.q_networks])
    return {"actor": actor, "critic": critic}


def peer_record(seed: int, version: str) -> dict:
    """What config.json records under ``peer``: the library, its version, every SB3 argument, the differences."""
    settings = {k: v for k, v in SETTINGS.items() if k not in ("exploration_noise", "net_arch")}
    return {"library": "stable-baselines3", "version": version, "class": "stable_baselines3.TD3",
            "policy": "MlpPolicy",
            "arguments": {**settings, "seed": seed,
                          "action_noise": f"NormalActionNoise(mean=0, sigma={SETTINGS['exploration_noise']})",
                          "policy_kwargs": {"net_arch": SETTINGS["net_arch"]}},
            "differences": DIFFERENCES}


def evaluator(folder, metadata: dict, eval_env, seed: int, eval_episodes: int, wall):
    """Our evaluation of an SB3 model: ``eval_episodes`` deterministic episodes from the start states our runs
    of ``seed`` use, appended to evaluations.csv with the progress recorded."""
    seeds = evaluation_seeds(seed, eval_episodes)

    def evaluate(model) -> None:
        policy = lambda obs: model.predict(obs, deterministic=True)[0]  # noqa: E731
        returns = np.array([run_episode(eval_env, policy, s).episode_return for s in seeds])
        step = model.num_timesteps
        folder.append_evaluation((step, float(returns.mean()), float(returns.std()),
                                  ";".join(f"{r:.3f}" for r in returns), wall()))
        folder.record_progress(metadata, "running", step, wall())
        print(f"sb3-td3 seed {seed} step {step} eval {returns.mean():.1f} ({wall():.0f} s)", flush=True)

    return evaluate


def protocol(folder, evaluate, eval_every: int, wall):
    """The SB3 callback of our protocol: training episodes as episodes.csv rows, and ``evaluate`` after each
    evaluation step's update."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Protocol(BaseCallback):
        def __init__(self):
            super().__init__()
            self.episode, self.ret, self.length, self.evaluated = 0, 0.0, 0, 0

        def _on_step(self) -> bool:
            self.ret += float(self.locals["rewards"][0])
            self.length += 1
            if self.locals["dones"][0]:
                self.episode += 1
                folder.append_episode((self.episode, self.num_timesteps, round(self.ret, 6), self.length, wall()))
                self.ret, self.length = 0.0, 0
            return True

        def _on_rollout_start(self) -> None:  # after train(): the update of the last step is done
            if self.num_timesteps and self.num_timesteps % eval_every == 0 and self.num_timesteps > self.evaluated:
                self.evaluated = self.num_timesteps
                evaluate(self.model)

    return Protocol()


def train_seed(seed: int, total_steps: int, out: Path, eval_every: int, eval_episodes: int) -> Path:
    import stable_baselines3
    from stable_baselines3 import TD3
    from stable_baselines3.common.noise import NormalActionNoise

    folder = runs.RunFolder(out / f"seed{seed}")
    train_cfg = TrainConfig(env_id=ENV_ID, total_steps=total_steps, seed=seed, eval_every=eval_every,
                            eval_episodes=eval_episodes, torch_threads=1, flush_denormals=True)
    torch.set_num_threads(train_cfg.torch_threads)
    torch.set_flush_denormal(train_cfg.flush_denormals)
    env, eval_env = make_env(ENV_ID), make_env(ENV_ID)
    spec = env_spec(env, ENV_ID)
    with folder.lock():
        folder.write_config(OURS, train_cfg, spec, peer=peer_record(seed, stable_baselines3.__version__))
        folder.begin(train_cfg, stable_baselines3=stable_baselines3.__version__)
        folder.record_stretch("cpu", 0)
        metadata = folder.metadata()
        folder.write_records([], [])
        t0 = time.perf_counter()
        wall = lambda: round(time.perf_counter() - t0, 3)  # noqa: E731
        evaluate = evaluator(folder, metadata, eval_env, seed, eval_episodes, wall)
        noise = NormalActionNoise(np.zeros(spec.act_dim), SETTINGS["exploration_noise"] * np.ones(spec.act_dim))
        settings = {k: v for k, v in SETTINGS.items() if k not in ("exploration_noise", "net_arch")}
        model = TD3("MlpPolicy", env, action_noise=noise, policy_kwargs=dict(net_arch=SETTINGS["net_arch"]),
                    seed=seed, verbose=0, **settings)
        callback = protocol(folder, evaluate, eval_every, wall)
        model.learn(total_timesteps=total_steps, callback=callback, progress_bar=False)
        if callback.evaluated < total_steps:  # the last step's update has no rollout after it
            evaluate(model)
        folder.write_final(_our_weights(model))
        folder.record_progress(metadata, "complete", model.num_timesteps, wall())
    env.close()
    eval_env.close()
    return folder.path


def refuse_used_folders(parser: argparse.ArgumentParser, out: Path, seeds: list[int]) -> None:
    """Exit with one line before anything starts if a seed's folder holds files: never mixed or overwritten."""
    for seed in seeds:
        folder = out / f"seed{seed}"
        if folder.exists() and any(folder.iterdir()):
            parser.error(f"{folder} is not empty; move it away first (a peer run is one stretch from step 0)")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", required=True, help="one process per seed, all at once")
    parser.add_argument("--total-steps", type=int, default=300_000)
    parser.add_argument("--eval-every", type=int, default=5_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "peers" / "sb3-td3")
    args = parser.parse_args(argv)
    refuse_used_folders(parser, args.out, args.seeds)
    jobs = [(s, args.total_steps, args.out, args.eval_every, args.eval_episodes) for s in args.seeds]
    with multiprocessing.get_context("spawn").Pool(len(jobs)) as pool:
        for run_dir in pool.starmap(train_seed, jobs):
            print(f"complete: {run_dir}")


if __name__ == "__main__":
    main()
