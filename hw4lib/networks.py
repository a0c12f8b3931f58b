"""Actor μ(s; θ) and critics Q(s, a; φ) (handout Algorithms 1 and 2).

The actor ends in tanh, so it acts in the unit box [-1, 1]^d; scaling to the
env's bounds happens once, in ``envs.ActionScaler``.

``Critic`` holds K independent critics (K = 1 for DDPG, K = 2 for TD3's φ1, φ2)
as stacked weight tensors and evaluates them with one batched matrix product
per layer. Each critic has its own weights and its own initialisation, exactly
as K separate MLPs would; batching only saves kernel launches.

Speed on a laptop CPU (see benchmarks/bench_train.py): every layer is one
``baddbmm`` (bias fused into the product) and ReLUs run in place, so an update
is mostly matrix products and few extra passes over memory.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import torch
from torch import nn


def mlp(sizes: Sequence[int], output_activation: nn.Module | None = None) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(fan_in, fan_out))
        if i < len(sizes) - 2:
            # in place is safe: Linear's backward needs its input, not its output
            layers.append(nn.ReLU(inplace=True))
    if output_activation is not None:
        layers.append(output_activation)
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """μ(s; θ): state -> action in [-1, 1]^act_dim."""

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: Sequence[int]):
        super().__init__()
        self.net = mlp([obs_dim, *hidden_sizes, act_dim])

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        # tanh in float32 (a no-op cast without autocast): in bfloat16 a tanh past about ±3 rounds to
        # exactly ±1, its gradient 1 - μ² to 0, and the actor stops learning for good
        return torch.tanh(self.net(obs).float())


class Critic(nn.Module):
    """K critics Q(s, a; φ_k) in one module. ``forward`` returns shape (K, B)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: Sequence[int], num_critics: int):
        super().__init__()
        self.num_critics = num_critics
        sizes = [obs_dim + act_dim, *hidden_sizes, 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            bound = 1.0 / math.sqrt(fan_in)  # nn.Linear's default init, per critic
            self.weights.append(nn.Parameter(torch.empty(num_critics, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(num_critics, 1, fan_out).uniform_(-bound, bound)))

    def forward(self, obs: torch.Tensor, action: torch.Tensor, critics: slice = slice(None)) -> torch.Tensor:
        """Q values of the selected critics, shape (K', B); ``critics=slice(0, 1)`` is φ1 alone."""
        x = torch.cat([obs, action], dim=-1)
        weights, biases = list(self.weights), list(self.biases)
        if critics != slice(None):  # slice only when asked: a slice's backward copies the gradient into zeros
            weights, biases = [w[critics] for w in weights], [b[critics] for b in biases]
        h = x.expand(weights[0].shape[0], *x.shape)  # every critic sees the same (B, in) input; a view, no copy
        for w, b in zip(weights[:-1], biases[:-1]):
            h = torch.baddbmm(b, h, w).relu_()  # (K, B, in) @ (K, in, out) + (K, 1, out); in place is safe:
            # baddbmm's backward needs its inputs, not its output
        # the output layer always in float32: bfloat16 keeps 8 significant bits, so a Q value near 300
        # would be rounded to a multiple of 2, coarser than the TD errors it is trained on
        with torch.autocast(h.device.type, enabled=False):
            return torch.baddbmm(biases[-1], h.float(), weights[-1]).squeeze(-1)


@torch.no_grad()
def soft_update(target: Iterable[torch.Tensor], online: Iterable[torch.Tensor], tau: float) -> None:
    """In place: target ← τ·online + (1 - τ)·target, for every pair of tensors."""
    target, online = list(target), list(online)
    torch._foreach_lerp_(target, online, tau)


def frozen_copy(module: nn.Module) -> nn.Module:
    """A target network: same weights, never trained by an optimizer."""
    import copy

    return copy.deepcopy(module).requires_grad_(False)
