"""Typed, frozen configuration for DDPG (handout Algorithm 1), TD3 (Algorithm 2)
and the training loop.

Every hyperparameter of the handout has a field named after what it means, with
the handout's symbol in its help text.  Two fields are documented deviations
from the handout, each a real switch:

* ``learning_starts``: uniform-random actions and no updates for the first steps
  (the TD3 paper does this; the handout updates from t = 1);
* ``behavior_actor``: which actor explores. The handout selects
  a_t = Π(μ(s_t; θ_tar) + N(0, σ²)), the DDPG and TD3 papers use μ(s_t; θ).
  One rule, fixed before the runs, decided each default: the online actor only if
  its ten-pair paired t on the last-three score at 300k is at least 2.26
  (results/README.md).  TD3 explores with μ(s_t; θ) by default (t = 3.08); DDPG
  with the handout's target actor (t = -0.08).  The reported runs, results/td3
  and results/ddpg, both explore with the target actor.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, asdict, dataclass, field, fields
from typing import Any, Literal

from . import protocol
from .errors import UsageError

BEHAVIOR_ACTORS = ("target", "online")
UPDATE_DTYPES = ("float32", "bfloat16")
UPDATE_PATHS = ("auto", "manual", "autograd")
MATMULS = ("auto", "blas", "onednn")
DEVICES = ("cpu", "cuda", "auto")


def _field(default: Any, help: str) -> Any:
    """A dataclass field whose help text the CLI shows next to its flag."""
    if isinstance(default, (list, dict, set)):  # never share a mutable default
        return field(default_factory=lambda: type(default)(default), metadata={"help": help})
    return field(default=default, metadata={"help": help})


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise UsageError(message)


def _positive_int(name: str, value: Any) -> None:
    _check(isinstance(value, int) and not isinstance(value, bool) and value > 0,
           f"{name} must be a positive integer, got {value!r}")


def _finite_at_least(name: str, value: Any, low: float, strict: bool) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value > low if strict else value >= low)
    bound = f"> {low:g}" if strict else f">= {low:g}"
    _check(ok, f"{name} must be a finite number {bound}, got {value!r}")


@dataclass(frozen=True)
class DDPGConfig:
    """Hyperparameters of handout Algorithm 1 (DDPG)."""

    gamma: float = _field(0.99, "discount factor γ, in [0, 1)")
    tau: float = _field(0.005, "target-network step τ: φ_tar ← τ φ + (1 - τ) φ_tar, in (0, 1]")
    actor_lr: float = _field(1e-3, "actor learning rate λ (Adam)")
    critic_lr: float = _field(1e-3, "critic learning rate η (Adam)")
    exploration_noise: float = _field(
        0.1, "exploration noise σ: a_t = Π(μ(s_t) + N(0, σ² I)), in unit action space [-1, 1]")
    buffer_size: int = _field(1_000_000, "replay buffer capacity N")
    batch_size: int = _field(256, "minibatch size M")
    hidden_sizes: tuple[int, ...] = _field((400, 300), "hidden layer widths of actor and critic")
    learning_starts: int = _field(
        10_000, "deviation: uniform-random actions and no updates for this many env steps (handout: 0)")
    behavior_actor: Literal["target", "online"] = _field(  # target: online no better on ten seed pairs
        "target",
        "deviation switch: 'target' explores with μ(s; θ_tar) as the handout, 'online' with μ(s; θ) as the papers")
    update_dtype: Literal["float32", "bfloat16"] = _field(
        "float32", "'bfloat16' runs the update's forward passes under torch.autocast (faster matrix products on "
                   "CPUs with AMX/AVX-512 bf16); parameters, Adam, acting and evaluation stay float32")
    # how the gradients are computed, not what they are: compare=False keeps it out of a run's settings (two
    # runs that differ only here are one group's, and a run continues on the path config.json records)
    update_path: Literal["auto", "manual", "autograd"] = field(default="auto", compare=False, metadata={"help": (
        "how the update's gradients are computed: 'manual' (hand-derived, handgrad.py; float32 only), "
        "'autograd' (the losses as written, then backward(): the readable reference); 'auto': manual for float32, "
        "autograd for bfloat16. The same equations, equal to float32 rounding")})
    # which kernels multiply the manual path's matrices; compare=False as update_path, recorded as taken
    matmul: Literal["auto", "blas", "onednn"] = field(default="auto", compare=False, metadata={"help": (
        "the manual path's matrix products: 'blas' (torch's BLAS, MKL on x86), 'onednn' (oneDNN's float32 "
        "kernels, CPU only); 'auto': onednn where it was measured to pay (AMD Zen 5, where MKL leaves half of "
        "AVX-512 unused, and hidden layers 128 wide or more: docs/speed.md), else blas; the autograd path always "
        "blas. Equal to float32 rounding")})

    def __post_init__(self) -> None:
        _check(isinstance(self.gamma, (int, float)) and 0.0 <= self.gamma < 1.0,
               f"gamma must be in [0, 1), got {self.gamma!r}")
        _check(isinstance(self.tau, (int, float)) and 0.0 < self.tau <= 1.0,
               f"tau must be in (0, 1], got {self.tau!r}")
        _finite_at_least("actor_lr", self.actor_lr, 0.0, strict=True)
        _finite_at_least("critic_lr", self.critic_lr, 0.0, strict=True)
        _finite_at_least("exploration_noise", self.exploration_noise, 0.0, strict=False)
        _positive_int("buffer_size", self.buffer_size)
        _positive_int("batch_size", self.batch_size)
        _check(isinstance(self.learning_starts, int) and self.learning_starts >= 0,
               f"learning_starts must be an integer >= 0, got {self.learning_starts!r}")
        object.__setattr__(self, "hidden_sizes", tuple(self.hidden_sizes))
        _check(len(self.hidden_sizes) >= 1, "hidden_sizes must name at least one layer width")
        for width in self.hidden_sizes:
            _positive_int("each of hidden_sizes", width)
        _check(self.behavior_actor in BEHAVIOR_ACTORS,
               f"behavior_actor must be one of {', '.join(BEHAVIOR_ACTORS)}; got {self.behavior_actor!r}")
        _check(self.update_dtype in UPDATE_DTYPES,
               f"update_dtype must be one of {', '.join(UPDATE_DTYPES)}; got {self.update_dtype!r}")
        _check(self.update_path in UPDATE_PATHS,
               f"update_path must be one of {', '.join(UPDATE_PATHS)}; got {self.update_path!r}")
        _check(not (self.update_path == "manual" and self.update_dtype == "bfloat16"),
               f"update_path {self.update_path!r} computes in float32; with update_dtype 'bfloat16' use 'autograd' "
               f"(or 'auto')")
        # "auto" stays "auto": what this machine takes is machine.resolve_route's, recorded with the run
        _check(self.matmul in MATMULS, f"matmul must be one of {', '.join(MATMULS)}; got {self.matmul!r}")

    @property
    def algo(self) -> str:
        return "ddpg"


@dataclass(frozen=True)
class TD3Config(DDPGConfig):
    """Algorithm 2 (TD3): DDPG plus twin critics, target smoothing and a delayed actor."""

    behavior_actor: Literal["target", "online"] = _field(  # online: better on ten seed pairs (results/README.md)
        "online",
        "deviation switch: 'target' explores with μ(s; θ_tar) as the handout, 'online' with μ(s; θ) as the papers")
    target_noise: float = _field(0.2, "target policy smoothing noise σ' (std of ε before clipping)")
    noise_clip: float = _field(0.5, "smoothing noise clip c: ε ~ Π_[-c, c](N(0, σ'² I))")
    policy_delay: int = _field(2, "actor and target networks update when t mod n = 0 (n = policy_delay)")

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite_at_least("target_noise", self.target_noise, 0.0, strict=False)
        _finite_at_least("noise_clip", self.noise_clip, 0.0, strict=False)
        _positive_int("policy_delay", self.policy_delay)

    @property
    def algo(self) -> str:
        return "td3"


@dataclass(frozen=True)
class TrainConfig:
    """The training loop: environment, budget, evaluation and checkpoints."""

    env_id: str = _field(protocol.ENV_ID,
                         "gymnasium id of an env with a bounded Box action space (module:Env-v0 works)")
    total_steps: int = _field(protocol.TOTAL_STEPS, "environment steps to train for")
    seed: int = _field(0, "seed of networks, buffer sampling, noise and the env")
    eval_every: int = _field(protocol.EVAL_EVERY, "evaluate deterministically every this many env steps")
    eval_episodes: int = _field(protocol.EVAL_EPISODES, "episodes per deterministic evaluation (on a separate env)")
    checkpoint_every: int = _field(
        20_000, "save a resumable checkpoint at the first episode end after every this many steps")
    torch_threads: int = _field(1, "torch intra-op threads for this run")
    flush_denormals: bool = _field(
        True, "flush subnormal floats to zero: the Adam moments of dead ReLU units decay into subnormals, "
              "which made late-training updates 1.6x slower")
    device: Literal["cpu", "cuda", "auto"] = _field(
        "cpu", "where the networks train: 'cpu', 'cuda', or 'auto' (CUDA when available); a run resumes only on "
               "the device type it started on")

    def __post_init__(self) -> None:
        _check(isinstance(self.env_id, str) and self.env_id.strip() != "",
               f"env_id must be a non-empty string, got {self.env_id!r}")
        _positive_int("total_steps", self.total_steps)
        _check(isinstance(self.seed, int) and self.seed >= 0, f"seed must be an integer >= 0, got {self.seed!r}")
        _positive_int("eval_every", self.eval_every)
        _positive_int("eval_episodes", self.eval_episodes)
        _positive_int("checkpoint_every", self.checkpoint_every)
        _positive_int("torch_threads", self.torch_threads)
        _check(isinstance(self.flush_denormals, bool),
               f"flush_denormals must be true or false, got {self.flush_denormals!r}")
        _check(self.device in DEVICES, f"device must be one of {', '.join(DEVICES)}; got {self.device!r}")


AGENT_CONFIGS: dict[str, type[DDPGConfig]] = {"ddpg": DDPGConfig, "td3": TD3Config}


def check_budget(agent_config: DDPGConfig, train_config: TrainConfig) -> None:
    """Refuse a budget that is all warm-up: the loop updates only after ``learning_starts`` steps, so a run
    of ``total_steps <= learning_starts`` would train nothing and report an untrained policy as its result."""
    total, warmup = train_config.total_steps, agent_config.learning_starts
    _check(total > warmup, f"--total-steps {total:,} is not above --learning-starts {warmup:,}: every step would "
                           f"be warm-up and no update would run; give a larger --total-steps or a smaller "
                           f"--learning-starts")


def agent_config_for(algo: str, **overrides: Any) -> DDPGConfig:
    """The config class of ``algo`` ('ddpg' or 'td3') built with ``overrides``."""
    if algo not in AGENT_CONFIGS:
        raise UsageError(f"unknown algorithm {algo!r}; choose one of {', '.join(AGENT_CONFIGS)}")
    return AGENT_CONFIGS[algo](**overrides)


def to_dict(config: Any) -> dict[str, Any]:
    data = asdict(config)
    return {k: list(v) if isinstance(v, tuple) else v for k, v in data.items()}


def differences(a: Any, b: Any) -> dict[str, tuple[Any, Any]]:
    """Fields in which two configs differ: name -> (value in a, value in b); a field one lacks counts as None.
    A field outside the configs' equality (``compare=False``: how a run computes, not what) is no difference."""
    names = [f.name for f in fields(a) if f.compare]
    names += [f.name for f in fields(b) if f.compare and f.name not in names]
    return {n: (getattr(a, n, None), getattr(b, n, None)) for n in names if getattr(a, n, None) != getattr(b, n, None)}


def from_dict(cls: type, data: dict[str, Any]) -> Any:
    """Rebuild a config from ``to_dict`` output; unknown keys are an error."""
    names = {f.name for f in fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise UsageError(f"unknown {cls.__name__} fields: {', '.join(sorted(unknown))}")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


def field_help(cls: type) -> dict[str, tuple[Any, str]]:
    """name -> (default, help) for every field, in declaration order."""
    out = {}
    for f in fields(cls):
        default = f.default if f.default is not MISSING else f.default_factory()  # type: ignore[misc]
        out[f.name] = (default, f.metadata.get("help", ""))
    return out
