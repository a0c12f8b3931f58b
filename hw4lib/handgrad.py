"""The update's gradients derived by hand: the same Eqs. 4-6 as ``agents.py``, without autograd.

``DDPG.update`` takes one of two paths to the gradients of its two losses (``DDPGConfig.update_path``):

* ``autograd``: ``critic_loss`` and ``actor_loss`` written as the handout writes them, then ``backward()``.
  The readable reference.
* ``manual`` (this module): the networks' forward passes keep every layer's input, and the backward
  passes are written out below, layer by layer, into one flat gradient tensor per network; Adam and the
  soft target updates then run as one kernel each over those flat tensors.

Both compute the same gradients up to float32 rounding (tests/test_handgrad.py holds them together over
1,000 updates); the manual one spends less time outside the matrix products. For a layer
z = h Wᵀ + b (W stored (out, in), as ``nn.Linear`` does) followed by a ReLU, a = max(z, 0):

    dL/dz = dL/da where a > 0, else 0    dL/dW = dL/dzᵀ h    dL/db = Σ_rows dL/dz    dL/dh = dL/dz W

The products go through torch's BLAS (``matmul='blas'``: MKL on x86) or oneDNN (``'onednn'``, which also
fuses the bias and the ReLU into the forward product); on AMD's Zen 5 MKL runs AVX2 kernels and oneDNN's
AVX-512 ones are twice as fast (docs/speed.md). A network's ``onednn`` attribute says which.

The critics keep their (K, in, out) parameters (the same state_dict as ``networks.Critic``), but
``flatten_`` stores each critic's matrix transposed underneath, so that W[k]ᵀ, the (out, in) matrix the
products want, is contiguous and its gradient is written in place.
"""

from __future__ import annotations

import functools

import torch
import torch.nn.functional as F
from torch import nn

from .buffer import Batch
from .networks import Actor, Critic


def flatten_(module: nn.Module) -> nn.Parameter:
    """One flat tensor holding all of ``module``'s parameters, which become views of it (values kept), with a
    flat ``.grad`` of the same layout (trained networks only): Adam and the soft updates then see one tensor
    instead of one per layer. A critic's (K, in, out) matrices are stored as (K, out, in) underneath."""
    params = list(module.parameters())
    trained = params[0].requires_grad  # a target network's are frozen: no gradient buffer
    flat = nn.Parameter(params[0].new_zeros(sum(p.numel() for p in params)), requires_grad=trained)
    grad = torch.zeros_like(flat) if trained else None
    offset = 0
    for p in params:
        n, shape = p.numel(), p.shape

        def view(t: torch.Tensor) -> torch.Tensor:
            if isinstance(module, Critic) and shape[1] > 1:  # (K, in, out) over (K, out, in) memory
                return t[offset:offset + n].view(shape[0], shape[2], shape[1]).transpose(1, 2)
            return t[offset:offset + n].view(shape)

        values = p.detach().clone()
        p.data = view(flat.data)
        p.data.copy_(values)
        if trained:
            p.grad = view(grad)
        offset += n
    flat.grad = grad
    return flat


def _relu_backward(grad: torch.Tensor, output: torch.Tensor) -> torch.Tensor:
    """dL/dz from dL/da for a = relu(z): a > 0 exactly where z > 0."""
    return torch.ops.aten.threshold_backward(grad, output, 0.0)


# ---- the products ---------------------------------------------------------------------------------------
@functools.cache
def _onednn_linear():
    """oneDNN's x Wᵀ (+ b), then "none" or "relu"; strided inputs taken. Looked up on first use: a torch built
    without oneDNN imports this module all the same (the agent refuses the route there)."""
    return torch.ops.mkldnn._linear_pointwise


def _linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, relu: bool, onednn: bool) -> torch.Tensor:
    """x Wᵀ + b for W (out, in), as ``nn.Linear`` computes it, then a ReLU when asked. A single state (acting)
    takes torch's kernels on either route: a matrix-vector product, and oneDNN wants a batch."""
    if onednn and x.dim() == 2:
        return _onednn_linear()(x, weight, bias, "relu" if relu else "none", [], "")
    y = F.linear(x, weight, bias)
    return y.relu_() if relu else y


def _mm(a: torch.Tensor, b: torch.Tensor, onednn: bool, out: torch.Tensor | None = None) -> torch.Tensor:
    """a b, into ``out`` when given."""
    if not onednn:
        return torch.mm(a, b) if out is None else torch.mm(a, b, out=out)
    product = _onednn_linear()(a, b.t(), None, "none", [], "")
    return product if out is None else out.copy_(product)


# ---- the networks, forward ------------------------------------------------------------------------------

class ManualActor(Actor):
    """μ(s; θ) as ``Actor`` (the same parameters and state_dict); with ``activations``, every layer's input
    is appended to it for ``actor_backward``."""

    onednn = False  # the products' route (module docstring); set by the agent

    def forward(self, obs: torch.Tensor, activations: list[torch.Tensor] | None = None) -> torch.Tensor:
        linears = [m for m in self.net if isinstance(m, nn.Linear)]
        x = obs
        for i, layer in enumerate(linears):
            if activations is not None:
                activations.append(x)
            x = _linear(x, layer.weight, layer.bias, i < len(linears) - 1, self.onednn)
        return torch.tanh(x)


class ManualCritic(Critic):
    """The K critics as ``Critic`` (the same parameters and state_dict), evaluated one critic at a time
    with contiguous (out, in) matrices (see ``flatten_``); the one-column output layer as a matrix-vector
    product (a one-column batched product ran several times slower than the same FLOPs as ``mv``). With
    ``activations``, one list per critic of its layers' inputs is appended to it for ``critic_backward``."""

    onednn = False

    def forward(self, obs: torch.Tensor, action: torch.Tensor, critics: slice = slice(None),
                activations: list[list[torch.Tensor]] | None = None) -> torch.Tensor:
        x = torch.cat([obs, action], dim=-1)
        weights, biases = list(self.weights), list(self.biases)  # a ParameterList's slice is a new module
        q = []
        for k in range(self.num_critics)[critics]:
            h, kept = x, []
            for w, b in zip(weights[:-1], biases[:-1]):
                kept.append(h)
                h = _linear(h, w[k].t(), b[k, 0], True, self.onednn)
            kept.append(h)
            q.append(torch.addmv(biases[-1][k, 0], h, weights[-1][k, :, 0]))
            if activations is not None:
                activations.append(kept)
        return torch.stack(q)


# ---- the networks, backward -----------------------------------------------------------------------------
def critic_backward(critic: ManualCritic, activations: list[list[torch.Tensor]], dq: torch.Tensor, *,
                    weight_grads: bool = True, input_columns: slice | None = None) -> list[torch.Tensor]:
    """Back from dL/dQ, shape (K, B), through the first K critics: their parameter gradients written into
    their ``.grad`` (unless ``weight_grads`` is False); returns, per critic, dL/d(input[:, input_columns])
    when ``input_columns`` is given. ``activations``: from ``ManualCritic.forward(..., activations=...)``."""
    found = []
    weights, biases = list(critic.weights), list(critic.biases)  # looked up once: each index is a getattr
    for k, kept in enumerate(activations):
        w_out = weights[-1][k, :, 0]
        if weight_grads:
            torch.mv(kept[-1].t(), dq[k], out=weights[-1].grad[k, :, 0])
            torch.sum(dq[k], dim=0, keepdim=True, out=biases[-1].grad[k, 0])
        grad = torch.outer(dq[k], w_out)                     # dL/dh = dq ⊗ w
        for layer in range(len(kept) - 2, -1, -1):           # the hidden layers, last to first
            dz = _relu_backward(grad, kept[layer + 1])       # kept[layer + 1]: this layer's output
            weight = weights[layer][k].t()                   # (out, in), contiguous (see flatten_)
            if weight_grads:
                _mm(dz.t(), kept[layer], critic.onednn, out=weights[layer].grad[k].t())  # dL/dW = dzᵀ h
                torch.sum(dz, dim=0, keepdim=True, out=biases[layer].grad[k])
            if layer > 0:
                grad = _mm(dz, weight, critic.onednn)        # dL/dh = dz W
            elif input_columns is not None:  # the first layer's input is data, or (s, μ(s)): only μ's columns
                found.append(torch.mm(dz, weight[:, input_columns]))
    return found


def actor_backward(actor: ManualActor, activations: list[torch.Tensor], mu: torch.Tensor, dmu: torch.Tensor) -> None:
    """Back from dL/dμ, shape (B, act_dim), through tanh and the actor's layers into their ``.grad``."""
    linears = [m for m in actor.net if isinstance(m, nn.Linear)]
    dz = dmu * (1.0 - mu * mu)                               # tanh' = 1 - tanh²
    for i in range(len(linears) - 1, -1, -1):
        layer, h = linears[i], activations[i]
        _mm(dz.t(), h, actor.onednn, out=layer.weight.grad)
        torch.sum(dz, dim=0, out=layer.bias.grad)
        if i > 0:                                            # h: the ReLU output of the layer below
            dz = _relu_backward(_mm(dz, layer.weight, actor.onednn), h)


# ---- the two losses' gradients --------------------------------------------------------------------------
@torch.no_grad()
def critic_grads(critic: ManualCritic, batch: Batch, y: torch.Tensor) -> dict[str, torch.Tensor]:
    """Gradients of Σ_l (1/M) Σ_j (Q(s_j, a_j; φ_l) - y_j)² into the critics' ``.grad``; the loss and mean Q."""
    activations: list[list[torch.Tensor]] = []
    q = critic(batch.obs, batch.action, activations=activations)   # (K, M)
    error = q - y
    critic_backward(critic, activations, error * (2.0 / y.shape[0]))
    return {"critic_loss": error.pow(2).mean(dim=1).sum(), "q": q.mean()}


@torch.no_grad()
def actor_grads(actor: ManualActor, critic: ManualCritic, batch: Batch) -> dict[str, torch.Tensor]:
    """Gradient of -(1/M) Σ_j Q(s_j, μ(s_j; θ); φ1) into θ's ``.grad`` (Eq. 6); the critics' stay as they are."""
    actor_activations: list[torch.Tensor] = []
    mu = actor(batch.obs, activations=actor_activations)
    critic_activations: list[list[torch.Tensor]] = []
    q1 = critic(batch.obs, mu, critics=slice(0, 1), activations=critic_activations)[0]
    dq = q1.new_full((1, q1.shape[0]), -1.0 / q1.shape[0])
    obs_dim = batch.obs.shape[1]
    dmu = critic_backward(critic, critic_activations, dq, weight_grads=False, input_columns=slice(obs_dim, None))
    actor_backward(actor, actor_activations, mu, dmu[0])
    return {"actor_loss": -q1.mean()}
