"""DDPG (handout Algorithm 1) and TD3 (Algorithm 2) as one update path.

``DDPG.update`` is the whole algorithm step: regression target (Eq. 4), critic
step, actor step, soft target update. ``TD3`` overrides only the three things
Algorithm 2 changes:

* target policy smoothing: ``target_action`` adds clipped noise;
* double-Q: two critics, ``target_q`` takes the minimum of the two targets (Eq. 5);
* delayed actor update: ``actor_update_due`` is true when t mod n = 0.

The gradients of the two losses come from autograd (``update_path='autograd'``, the losses below) or from
their hand-derived backward (``'manual'``, ``handgrad.py``, the default for float32): the same equations and
the same steps, the second with less time outside the matrix products. What one reads here is what runs:
an agent on the hand-derived route first checks, on one batch drawn for the purpose, that its gradients are
those of ``critic_loss`` and ``actor_loss`` as written (``check_hand_derived``); an edit of the losses that
handgrad.py does not follow stops the run at its start, in one line naming ``--update-path autograd``.

The agent never touches files, envs or progress bars; ``train`` owns those.
"""

from __future__ import annotations

import inspect

import numpy as np
import torch

from . import handgrad
from .buffer import Batch
from .config import DDPGConfig, TD3Config
from .envs import ActionScaler, EnvSpec
from .errors import UsageError
from .machine import resolve_route
from .networks import Actor, Critic, frozen_copy, soft_update


class Adam(torch.optim.Adam):
    """torch's Adam without its torch.compile wrappers. Optimizer's step, zero_grad, state_dict,
    load_state_dict and add_param_group import torch._dynamo on their first call (about 1 s at the start of
    every train, resume and sweep worker) for graph breaks that eager execution never takes. Here they are the
    same functions unwrapped, step under no_grad as its wrapper runs it: the same update, bit for bit."""
    add_param_group = inspect.unwrap(torch.optim.Optimizer.add_param_group)
    zero_grad = inspect.unwrap(torch.optim.Optimizer.zero_grad)
    state_dict = inspect.unwrap(torch.optim.Optimizer.state_dict)
    load_state_dict = inspect.unwrap(torch.optim.Optimizer.load_state_dict)
    _step = inspect.unwrap(torch.optim.Adam.step)

    @torch.no_grad()
    def step(self, closure=None):
        return self._step(closure)


class DDPG:
    """Algorithm 1. Acts and updates; holds θ, θ_tar, φ, φ_tar and their optimizers."""

    num_critics = 1

    def __init__(self, spec: EnvSpec, config: DDPGConfig, seed: int = 0, device: str | torch.device = "cpu"):
        self.spec = spec
        self.device = torch.device(device)
        self.config = config = resolve_route(config, self.device.type)  # "auto" taken: what this agent computes
        self.manual = config.update_path == "manual"  # hand-derived gradients (handgrad.py)
        self.scaler = ActionScaler(spec.action_low, spec.action_high)
        with torch.random.fork_rng(devices=[]):  # seed the init without touching the global RNG
            torch.manual_seed(seed)  # initialised on the CPU on every device: the same θ and φ everywhere
            # manual: the same parameters, drawn alike, with forward passes that keep what the backward needs
            actor, critic = (handgrad.ManualActor, handgrad.ManualCritic) if self.manual else (Actor, Critic)
            self.actor = actor(spec.obs_dim, spec.act_dim, config.hidden_sizes).to(self.device)
            self.critic = critic(spec.obs_dim, spec.act_dim, config.hidden_sizes, self.num_critics).to(self.device)
        if self.manual:  # oneDNN's kernels are CPU ones: on CUDA the products are cuBLAS's either way
            self.actor.onednn = self.critic.onednn = config.matmul == "onednn" and self.device.type == "cpu"
            if self.critic.onednn and not torch.backends.mkldnn.is_available():
                raise UsageError("matmul 'onednn': this torch was built without oneDNN; use --matmul blas "
                                 "(a run records its route: one started on oneDNN continues only where it exists)")
        self.actor_target = frozen_copy(self.actor)     # θ_tar = θ at initialisation
        self.critic_target = frozen_copy(self.critic)   # φ_tar = φ
        # manual: each network's parameters become views of one flat tensor, so that Adam and the soft updates
        # are one kernel per network; fused=True: one kernel per tensor instead of about ten, the same Adam rule
        nets = (self.actor, self.critic, self.actor_target, self.critic_target)
        actor_params, critic_params, actor_target_params, critic_target_params = (
            [handgrad.flatten_(net)] if self.manual else list(net.parameters()) for net in nets)
        self._soft_pairs = ((critic_target_params, critic_params), (actor_target_params, actor_params))
        self.actor_opt = Adam(actor_params, lr=config.actor_lr, fused=True)     # λ
        self.critic_opt = Adam(critic_params, lr=config.critic_lr, fused=True)  # η
        self.rng = np.random.default_rng(seed)                       # exploration noise N(0, σ²I)
        self.generator = torch.Generator(self.device).manual_seed(seed + 1)  # target smoothing noise (TD3)
        self.updates = 0                                             # critic updates so far: t in "t mod n"
        if self.manual:
            check_hand_derived(self)

    # ---- acting ---------------------------------------------------------
    def act_unit(self, obs: np.ndarray, explore: bool) -> np.ndarray:
        """a = Π_A(μ(s) + N(0, σ² I)) in the unit box; no noise when ``explore`` is False."""
        use_target = explore and self.config.behavior_actor == "target"  # handout: μ(s_t; θ_tar)
        actor = self.actor_target if use_target else self.actor
        with torch.no_grad():
            action = actor(torch.as_tensor(obs, dtype=torch.float32, device=self.device)).cpu().numpy()
        if explore:
            action = action + self.rng.normal(0.0, self.config.exploration_noise, size=action.shape)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def act(self, obs: np.ndarray, explore: bool = False) -> np.ndarray:
        """Action in the env's bounds; deterministic μ(s; θ) unless ``explore``."""
        return self.scaler.to_env(self.act_unit(obs, explore))

    def q_values(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        """One estimate per online critic, shape (K,) for one pair or (K, B) for a batch."""
        single = np.ndim(obs) == 1
        with torch.no_grad():
            states = torch.as_tensor(obs, dtype=torch.float32, device=self.device).reshape(-1, self.spec.obs_dim)
            unit = torch.as_tensor(self.scaler.to_unit(action), device=self.device).reshape(-1, self.spec.act_dim)
            q = self.critic(states, unit)
        q = q.cpu().numpy()
        return q[:, 0] if single else q

    # ---- the three places TD3 differs -----------------------------------
    def target_action(self, next_obs: torch.Tensor) -> torch.Tensor:
        """a'_j = μ(s'_j; θ_tar)."""
        return self.actor_target(next_obs)

    def target_q(self, next_obs: torch.Tensor, next_action: torch.Tensor) -> torch.Tensor:
        """Q(s'_j, a'_j; φ_tar), shape (M,)."""
        return self.critic_target(next_obs, next_action)[0]

    def actor_update_due(self) -> bool:
        return True

    # ---- losses: (loss, info) -------------------------------------------
    def td_target(self, batch: Batch) -> torch.Tensor:
        """y_j = r_j if s'_j is terminal, else r_j + γ Q_target (Eq. 4 / Eq. 5)."""
        with torch.no_grad():
            next_action = self.target_action(batch.next_obs)
            target_q = self.target_q(batch.next_obs, next_action)
            y = batch.reward + self.config.gamma * (1.0 - batch.terminated) * target_q
        # critical: every term is (M,); a (M, 1) against (M,) would broadcast to an M x M target
        assert y.shape == batch.reward.shape == target_q.shape, (y.shape, target_q.shape)
        return y

    def critic_loss(self, batch: Batch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Σ_l (1/M) Σ_j (Q(s_j, a_j; φ_l) - y_j)² over the critics l; each one's gradient is its own MSE's."""
        y = self.td_target(batch)
        q = self.critic(batch.obs, batch.action)  # (K, M)
        assert q.shape == (self.num_critics, y.shape[0]), q.shape
        loss = (q - y).pow(2).mean(dim=1).sum()
        return loss, {"critic_loss": loss.detach(), "q": q.detach().mean()}

    def actor_loss(self, batch: Batch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """-(1/M) Σ_j Q(s_j, μ(s_j; θ); φ1): gradient ascent on Q through the first critic (Eq. 6)."""
        q1 = self.critic(batch.obs, self.actor(batch.obs), critics=slice(0, 1))[0]
        loss = -q1.mean()
        return loss, {"actor_loss": loss.detach()}

    # ---- one step of the algorithm --------------------------------------
    def _forward_dtype(self) -> torch.autocast:
        """bfloat16 matrix products for the losses' forward passes when asked (their backward follows
        suit); a no-op for float32. Parameters, gradients and Adam stay float32 either way."""
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.config.update_dtype == "bfloat16")

    def update(self, batch: Batch) -> dict[str, float]:
        """Critic step, then (when due) actor step and soft target updates."""
        info = self.critic_grads(batch)
        self.critic_opt.step()
        self.updates += 1

        if self.actor_update_due():
            info.update(self.actor_grads(batch))
            self.actor_opt.step()
            for target, online in self._soft_pairs:  # φ_tar, then θ_tar
                soft_update(target, online, self.config.tau)
        return {k: float(v) for k, v in info.items()}

    def critic_grads(self, batch: Batch) -> dict[str, torch.Tensor]:
        """∇_φ of the critic loss into the critics' .grad; the loss and the mean Q."""
        if self.manual:
            return handgrad.critic_grads(self.critic, batch, self.td_target(batch))
        with self._forward_dtype():
            critic_loss, info = self.critic_loss(batch)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        return info

    def actor_grads(self, batch: Batch) -> dict[str, torch.Tensor]:
        """∇_θ of the actor loss (Eq. 6) into θ's .grad; the critics' .grad stay untouched."""
        if self.manual:
            return handgrad.actor_grads(self.actor, self.critic, batch)
        with self._forward_dtype():
            actor_loss, info = self.actor_loss(batch)
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward(inputs=list(self.actor.parameters()))
        return info

    # ---- checkpoints ----------------------------------------------------
    def state_dict(self) -> dict:
        return {"actor": self.actor.state_dict(), "actor_target": self.actor_target.state_dict(),
                "critic": self.critic.state_dict(), "critic_target": self.critic_target.state_dict(),
                "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
                "updates": self.updates, "rng": self.rng.bit_generator.state,
                "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        for name in ("actor", "actor_target", "critic", "critic_target", "actor_opt", "critic_opt"):
            getattr(self, name).load_state_dict(state[name])
        self.updates = state["updates"]
        self.rng.bit_generator.state = state["rng"]
        self.generator.set_state(state["generator"])


class TD3(DDPG):
    """Algorithm 2: DDPG with twin critics, target policy smoothing and delayed actor updates."""

    num_critics = 2
    config: TD3Config

    def target_action(self, next_obs: torch.Tensor) -> torch.Tensor:
        """a'_j = Π_A(μ(s'_j; θ_tar) + ε_j), ε_j ~ Π_[-c, c](N(0, σ'² I))."""
        mu = self.actor_target(next_obs)
        noise = torch.randn(mu.shape, generator=self.generator, device=mu.device) * self.config.target_noise
        return (mu + noise.clamp(-self.config.noise_clip, self.config.noise_clip)).clamp(-1.0, 1.0)

    def target_q(self, next_obs: torch.Tensor, next_action: torch.Tensor) -> torch.Tensor:
        """min over l = 1, 2 of Q(s'_j, a'_j; φ_tar,l): the smaller of the two target critics (Eq. 5)."""
        return self.critic_target(next_obs, next_action).min(dim=0).values

    def actor_update_due(self) -> bool:
        return self.updates % self.config.policy_delay == 0  # t mod n = 0


# ---- the hand-derived route against the losses as written ---------------------
HAND_DERIVED_TOLERANCE = 1e-3  # relative; float32 rounding of the two routes differs by about 1e-6


def check_hand_derived(agent: DDPG, batch_size: int = 64) -> None:
    """Refuse, in one line, an agent whose hand-derived gradients (handgrad.py) are not those of its
    ``critic_loss`` and ``actor_loss`` by autograd, on one batch drawn from its own generator for the purpose
    (rewards spread over [-5, 5], so a changed loss shape shows). Nothing of the agent changes: its parameters,
    its generators' states and its gradient buffers are as before."""
    gen = torch.Generator().manual_seed(20261224)
    spec, M = agent.spec, batch_size

    def draw(*shape: int, scale: float = 1.0) -> torch.Tensor:
        return ((torch.rand(*shape, generator=gen) * 2 - 1) * scale).to(agent.device)

    batch = Batch(draw(M, spec.obs_dim, scale=2.0), draw(M, spec.act_dim), draw(M, scale=5.0),
                  draw(M, spec.obs_dim, scale=2.0), (draw(M) > 0.6).float())
    smoothing = agent.generator.get_state()  # TD3's target noise: the same draw for both routes, then put back
    worst = []
    for name, loss_of, manual_grads, net in (
            ("critic_loss", agent.critic_loss, lambda: handgrad.critic_grads(agent.critic, batch,
                                                                             agent.td_target(batch)), agent.critic),
            ("actor_loss", agent.actor_loss, lambda: handgrad.actor_grads(agent.actor, agent.critic, batch),
             agent.actor)):
        params = list(net.parameters())
        onednn = agent.actor.onednn, agent.critic.onednn
        agent.actor.onednn = agent.critic.onednn = False  # autograd knows torch's products, not oneDNN's
        try:
            reference = torch.autograd.grad(loss_of(batch)[0], params, allow_unused=True)
        finally:
            agent.actor.onednn, agent.critic.onednn = onednn
        agent.generator.set_state(smoothing)
        manual_grads()
        agent.generator.set_state(smoothing)
        ref = torch.cat([(torch.zeros_like(p) if g is None else g).flatten() for p, g in zip(params, reference)])
        got = torch.cat([p.grad.flatten() for p in params])
        for p in params:
            p.grad.zero_()  # in place: the flat gradient buffers stay the ones Adam holds
        worst.append((float((got - ref).norm() / ref.norm().clamp_min(1e-12)), name))
    difference, name = max(worst)
    if not difference <= HAND_DERIVED_TOLERANCE:
        raise UsageError(
            f"the hand-derived update (handgrad.py) no longer computes the gradient of {type(agent).__name__}."
            f"{name} in agents.py (relative difference {difference:.1e} on a test batch): to train the losses as "
            f"written, use --update-path autograd (DDPGConfig(update_path='autograd')); for the fast route, "
            f"derive the edit's backward in handgrad.py")


def make_agent(spec: EnvSpec, config: DDPGConfig, seed: int = 0, device: str | torch.device = "cpu") -> DDPG:
    """TD3 for a ``TD3Config``, DDPG for a plain ``DDPGConfig``."""
    return (TD3 if isinstance(config, TD3Config) else DDPG)(spec, config, seed, device)
