"""Tabular MDP tools for Problem 1 of the handout (Section 1, Monotonic Policy Improvement).

Everything is exact linear algebra on small finite MDPs, so the claims proved in
``proofs/problem1.md`` can be checked to round-off:

* Eq. (3), the per-state update ``argmax_p <p - pi_k(.|s), Q(s,.)> - D(p, pi_k(.|s)) / eta``,
  in closed form for D = KL (:func:`kl_update`) and D = 1/2 ||.||^2
  (:func:`euclidean_update`);
* Eq. (2), the same objective weighted by a behaviour distribution d and maximised
  jointly over the product of simplices (:func:`solve_eq2`);
* Eq. (1) by brute force over a grid of two-action policies (:func:`solve_eq1_grid`);
* a state that the behaviour policy never visits, where a maximiser of Eq. (2) lowers the
  value and Eq. (3) does not (:func:`unreachable_state_example`);
* the performance difference lemma (:func:`performance_difference`).

Conventions: ``P[s, a, s']`` transition probabilities, ``R[s, a]`` rewards, a policy
is an ``(S, A)`` array whose rows lie in the simplex, and
``d_rho^pi = (1 - gamma) rho^T (I - gamma P_pi)^{-1}`` is the *normalised*
discounted occupancy (it sums to one). Random generators are always passed in.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

Distance = Literal["kl", "euclidean"]


@dataclass(frozen=True)
class MDP:
    """A finite discounted MDP."""

    P: np.ndarray
    """Transition probabilities, shape (S, A, S); ``P[s, a]`` sums to one."""
    R: np.ndarray
    """Expected rewards, shape (S, A)."""
    gamma: float
    """Discount factor in [0, 1)."""

    def __post_init__(self) -> None:
        S, A = self.R.shape
        if self.P.shape != (S, A, S):
            raise ValueError(f"P must have shape {(S, A, S)} to match R {self.R.shape}, got {self.P.shape}")
        if not np.allclose(self.P.sum(axis=-1), 1.0) or (self.P < 0).any():
            raise ValueError("each P[s, a] must be a probability vector")
        if not 0.0 <= self.gamma < 1.0:
            raise ValueError(f"gamma must lie in [0, 1), got {self.gamma}")

    @property
    def n_states(self) -> int:
        return self.R.shape[0]

    @property
    def n_actions(self) -> int:
        return self.R.shape[1]


def random_mdp(n_states: int, n_actions: int, gamma: float, rng: np.random.Generator) -> MDP:
    """Dirichlet(1) transitions and uniform [0, 1) rewards."""
    P = rng.dirichlet(np.ones(n_states), size=(n_states, n_actions))
    R = rng.random((n_states, n_actions))
    return MDP(P=P, R=R, gamma=gamma)


def random_policy(n_states: int, n_actions: int, rng: np.random.Generator) -> np.ndarray:
    """A full-support random policy, shape (S, A)."""
    return rng.dirichlet(np.ones(n_actions), size=n_states)


def _check_policy(mdp: MDP, pi: np.ndarray) -> None:
    if pi.shape != mdp.R.shape:
        raise ValueError(f"policy must have shape {mdp.R.shape}, got {pi.shape}")
    if (pi < -1e-12).any() or not np.allclose(pi.sum(axis=1), 1.0):
        raise ValueError("each policy row must be a probability vector")


def transition_matrix(mdp: MDP, pi: np.ndarray) -> np.ndarray:
    """P_pi[s, s'] = sum_a pi(a|s) P(s'|s, a)."""
    return np.einsum("sa,sat->st", pi, mdp.P)


def policy_evaluation(mdp: MDP, pi: np.ndarray) -> np.ndarray:
    """V^pi = (I - gamma P_pi)^{-1} r_pi by an exact linear solve, shape (S,)."""
    _check_policy(mdp, pi)
    r_pi = (pi * mdp.R).sum(axis=1)
    return np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * transition_matrix(mdp, pi), r_pi)


def q_values(mdp: MDP, pi: np.ndarray) -> np.ndarray:
    """Q^pi(s, a) = R(s, a) + gamma sum_s' P(s'|s, a) V^pi(s'), shape (S, A)."""
    return mdp.R + mdp.gamma * mdp.P @ policy_evaluation(mdp, pi)


def advantage(mdp: MDP, pi: np.ndarray) -> np.ndarray:
    """A^pi(s, a) = Q^pi(s, a) - V^pi(s), shape (S, A)."""
    return q_values(mdp, pi) - policy_evaluation(mdp, pi)[:, None]


def occupancy(mdp: MDP, pi: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """d_rho^pi = (1 - gamma) rho^T (I - gamma P_pi)^{-1}, a distribution over states."""
    _check_policy(mdp, pi)
    M = np.eye(mdp.n_states) - mdp.gamma * transition_matrix(mdp, pi)
    return (1.0 - mdp.gamma) * np.linalg.solve(M.T, rho)


def performance_difference(mdp: MDP, pi_new: np.ndarray, pi_old: np.ndarray, rho: np.ndarray) -> float:
    """Right-hand side of the performance difference lemma,

    ``1/(1-gamma) * sum_s d_rho^{pi_new}(s) sum_a pi_new(a|s) A^{pi_old}(s, a)``,
    which equals ``V^{pi_new}(rho) - V^{pi_old}(rho)``.
    """
    gain = (pi_new * advantage(mdp, pi_old)).sum(axis=1)
    return float(occupancy(mdp, pi_new, rho) @ gain / (1.0 - mdp.gamma))


def kl(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Row-wise KL(p || q) with 0 log 0 = 0; +inf where p puts mass outside supp(q)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, p * (np.log(p) - np.log(q)), 0.0)
    return terms.sum(axis=-1)


def distance(p: np.ndarray, q: np.ndarray, kind: Distance) -> np.ndarray:
    """Row-wise D(p, q): KL(p || q) or 1/2 ||p - q||^2."""
    if kind == "kl":
        return kl(p, q)
    if kind == "euclidean":
        return 0.5 * ((p - q) ** 2).sum(axis=-1)
    raise ValueError(f"unknown distance {kind!r}; use 'kl' or 'euclidean'")


def project_simplex(v: np.ndarray) -> np.ndarray:
    """Euclidean projection of each row of v onto the probability simplex.

    The sort-based algorithm (Held, Wolfe and Crowder 1974; Duchi et al. 2008): the
    projection is max(v - tau, 0) with the threshold tau chosen so the row sums to one.
    """
    v = np.asarray(v, dtype=float)
    u = -np.sort(-v, axis=-1)
    css = np.cumsum(u, axis=-1) - 1.0
    j = np.arange(1, v.shape[-1] + 1)
    # The number of positive coordinates is the last j with u_j > (css_j) / j.
    n_pos = (u - css / j > 0).sum(axis=-1, keepdims=True)
    tau = np.take_along_axis(css, n_pos - 1, axis=-1) / n_pos
    return np.maximum(v - tau, 0.0)


def kl_update(pi_k: np.ndarray, Q: np.ndarray, eta: float) -> np.ndarray:
    """Eq. (3) with D = KL: pi(.|s) proportional to pi_k(.|s) exp(eta Q(s, .))."""
    with np.errstate(divide="ignore"):
        logits = np.log(pi_k) + eta * Q
    logits -= logits.max(axis=-1, keepdims=True)  # softmax shift: exp never overflows
    w = np.exp(logits)
    return w / w.sum(axis=-1, keepdims=True)


def euclidean_update(pi_k: np.ndarray, Q: np.ndarray, eta: float) -> np.ndarray:
    """Eq. (3) with D = 1/2 ||.||^2: the projection of pi_k(.|s) + eta Q(s, .) onto the simplex."""
    return project_simplex(pi_k + eta * Q)


def per_state_update(pi_k: np.ndarray, Q: np.ndarray, eta: float, kind: Distance) -> np.ndarray:
    """Eq. (3) for the chosen distance."""
    if kind == "kl":
        return kl_update(pi_k, Q, eta)
    if kind == "euclidean":
        return euclidean_update(pi_k, Q, eta)
    raise ValueError(f"unknown distance {kind!r}; use 'kl' or 'euclidean'")


def eq2_objective(pi: np.ndarray, pi_k: np.ndarray, Q: np.ndarray, d: np.ndarray, eta: float, kind: Distance) -> float:
    """The objective of Eq. (2): sum_s d(s) (<pi(.|s) - pi_k(.|s), Q(s,.)> - D(pi(.|s), pi_k(.|s)) / eta)."""
    terms = ((pi - pi_k) * Q).sum(axis=1) - distance(pi, pi_k, kind) / eta
    # A state with d(s) = 0 contributes nothing, whatever its (possibly infinite) term.
    return float(np.where(d > 0, d * terms, 0.0).sum())


def solve_eq2(
    pi_k: np.ndarray,
    Q: np.ndarray,
    d: np.ndarray,
    eta: float,
    kind: Distance,
    free_rows: np.ndarray | None = None,
    tol: float = 1e-13,
    max_iter: int = 200_000,
) -> np.ndarray:
    """Maximise Eq. (2) jointly over the product of simplices, without using Eq. (3).

    First-order ascent on the whole (S, A) variable with one global step size
    ``eta / max_s d(s)`` (1/L for the joint objective):

    * euclidean: projected gradient ascent, the gradient being
      ``d(s) (Q(s,.) - (pi(.|s) - pi_k(.|s)) / eta)``, then the Euclidean projection onto
      the product of simplices (which, being a projection onto a product set, acts row by row);
    * kl: mirror ascent with the entropy mirror map (exponentiated gradient), the
      gradient being ``d(s) (Q(s,.) - (log pi(.|s) - log pi_k(.|s) + 1) / eta)``.

    States with d(s) = 0 do not enter the objective, so Eq. (2) leaves their rows free;
    they are set to ``free_rows`` (default: ``pi_k``) and never move. Iterates stop when
    the largest change of a coordinate falls below ``tol``.
    """
    d = np.asarray(d, dtype=float)
    if (d < 0).any() or d.max() <= 0:
        raise ValueError("d must be non-negative and not identically zero")
    free = pi_k if free_rows is None else free_rows
    step = eta / d.max()
    w = d[:, None]
    # Start from the uniform policy where d > 0 (not pi_k: no head start from the answer's neighbourhood).
    pi = np.where(w > 0, 1.0 / pi_k.shape[1], free)
    with np.errstate(divide="ignore"):
        log_pi_k = np.log(pi_k)
    for _ in range(max_iter):
        if kind == "euclidean":
            grad = w * (Q - (pi - pi_k) / eta)
            new = project_simplex(pi + step * grad)
        elif kind == "kl":
            with np.errstate(divide="ignore", invalid="ignore"):
                grad = w * (Q - (np.log(pi) - log_pi_k + 1.0) / eta)
            with np.errstate(invalid="ignore"):
                logits = np.where(pi > 0, np.log(np.where(pi > 0, pi, 1.0)) + step * grad, -np.inf)
                logits -= logits.max(axis=1, keepdims=True)
                new = np.exp(logits)
                new /= new.sum(axis=1, keepdims=True)
        else:
            raise ValueError(f"unknown distance {kind!r}; use 'kl' or 'euclidean'")
        new = np.where(w > 0, new, free)
        if np.abs(new - pi).max() < tol:
            return new
        pi = new
    raise RuntimeError(f"solve_eq2 did not converge in {max_iter} iterations (min d = {d.min():.2e})")


def solve_eq1_grid(
    mdp: MDP, pi_k: np.ndarray, rho: np.ndarray, eta: float, kind: Distance, n_grid: int = 41
) -> np.ndarray:
    """Eq. (1) by brute force, for a two-action MDP in the direct parametrisation theta = pi.

    Feasible set: policies with pi(0|s) on a grid of ``n_grid`` points in the open interval
    (0, 1) (step 1 / (n_grid + 1)) plus the value pi_k(0|s), so theta_k itself is feasible.
    D(theta, theta_k) is the sum over states of the row distances. The grid leaves out 0 and
    1 so that, for a full-support pi_k, every feasible policy has full support and D is finite
    between any two of them, KL included, as the proof of 1(a) assumes (D real valued); a
    pi_k for which D is infinite somewhere on the grid is refused. Returns the exact
    maximiser over this finite set.
    """
    S = mdp.n_states
    if mdp.n_actions != 2:
        raise ValueError("solve_eq1_grid needs a two-action MDP")
    grid = np.linspace(0.0, 1.0, n_grid + 2)[1:-1]
    axes = [np.append(grid, pi_k[s, 0]) for s in range(S)]
    p0 = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, S)  # (N, S)
    pis = np.stack([p0, 1.0 - p0], axis=-1)  # (N, S, 2)
    P_pi = np.einsum("nsa,sat->nst", pis, mdp.P)
    r_pi = (pis * mdp.R).sum(axis=-1)
    V = np.linalg.solve(np.eye(S) - mdp.gamma * P_pi, r_pi[..., None])[..., 0]  # (N, S)
    D = distance(pis, pi_k[None], kind).sum(axis=-1)
    if not np.isfinite(D).all():
        raise ValueError(f"D(theta, theta_k) is infinite on the grid ({kind}): pi_k needs full support")
    objective = V @ rho - D / eta  # V^{pi_k}(rho) is a constant and does not move the argmax
    return pis[int(np.argmax(objective))]


def sampled_update(
    pi_k: np.ndarray, Q: np.ndarray, states: np.ndarray, eta: float, kind: Distance
) -> np.ndarray:
    """Off-policy tabular update: Eq. (3) at the sampled states only, pi_k elsewhere.

    This is Eq. (2) with the empirical distribution of ``states`` as d, and the rows
    with d(s) = 0 filled with pi_k (the choice that keeps monotonicity).
    """
    new = pi_k.copy()
    idx = np.unique(states)
    new[idx] = per_state_update(pi_k[idx], Q[idx], eta, kind)
    return new


@dataclass(frozen=True)
class UnreachableStateExample:
    """The MDP of :func:`unreachable_state_example` and the two updates from pi_k."""

    mdp: MDP
    rho: np.ndarray
    """Initial distribution: the point mass on state 1."""
    behaviour: np.ndarray
    """The behaviour policy pi_hat: action 0 at state 1 (uniform at state 0)."""
    pi_k: np.ndarray
    """The current policy: uniform."""
    s0: int
    """The state that pi_hat never visits from rho when epsilon = 0 (state 0)."""
    d: np.ndarray
    """d_rho^{pi_hat}, as :func:`occupancy` computes it."""
    eq2: np.ndarray
    """A maximiser of Eq. (2) with weights d: :func:`solve_eq2` with the free rows (d = 0) on argmin_a Q^{pi_k}."""
    eq3: np.ndarray
    """The maximiser of Eq. (3) (unique for both distances: the objective is strictly concave)."""


def unreachable_state_example(kind: Distance, eta: float = 1.0, epsilon: float = 0.0) -> UnreachableStateExample:
    """A state s0 with d_rho^{pi_hat}(s0) = 0 where a maximiser of Eq. (2) makes V drop.

    Two states s0 = 0 and s1 = 1, two actions, gamma = 1/2. From s0 both actions move
    to s1, with rewards R(s0, a0) = 1 and R(s0, a1) = 0. From s1, a1 moves to s0 and a0
    stays at s1 (with probability 1 - epsilon; it moves to s0 with probability epsilon);
    both earn 0. rho is the point mass on s1, pi_hat takes a0 at s1, pi_k is uniform, so
    V^{pi_k} = (0.6, 0.2) and Q^{pi_k} = [[1.1, 0.1], [0.1, 0.3]].

    With epsilon = 0, s0 has no incoming transition under pi_hat and rho(s0) = 0, so
    d_rho^{pi_hat}(s0) = 0 exactly, also in floating point: the row of s0 in
    (I - gamma P_pi_hat)^T is the unit vector e_0, which is the pivot of column 0
    (1 > gamma), so the LU solve in :func:`occupancy` gives 0.0 there. Eq. (2) then leaves
    the row of s0 free, and the maximiser ``eq2`` that puts it on a1 has V = (0, 0): lower
    at s0, and at s1 too, since it moves from s1 to s0. ``eq3`` improves at both states,
    as 1(c) says. With epsilon > 0, s0 is reachable, d > 0 everywhere, and ``eq2`` equals
    ``eq3`` (1(b)): the free-row choice no longer exists.
    """
    P = np.zeros((2, 2, 2))
    P[0, :, 1] = 1.0
    P[1, 0] = [epsilon, 1.0 - epsilon]
    P[1, 1] = [1.0, 0.0]
    mdp = MDP(P=P, R=np.array([[1.0, 0.0], [0.0, 0.0]]), gamma=0.5)
    rho, behaviour, pi_k, s0 = np.array([0.0, 1.0]), np.array([[0.5, 0.5], [1.0, 0.0]]), np.full((2, 2), 0.5), 0
    d = occupancy(mdp, behaviour, rho)
    Q = q_values(mdp, pi_k)
    worst = np.eye(2)[Q.argmin(axis=1)]
    return UnreachableStateExample(
        mdp=mdp, rho=rho, behaviour=behaviour, pi_k=pi_k, s0=s0, d=d,
        eq2=solve_eq2(pi_k, Q, d, eta, kind, free_rows=worst), eq3=per_state_update(pi_k, Q, eta, kind),
    )


def policy_iteration(mdp: MDP, max_iter: int = 1_000) -> tuple[np.ndarray, np.ndarray]:
    """An optimal deterministic policy and V*, by Howard's policy iteration."""
    pi = np.eye(mdp.n_actions)[np.zeros(mdp.n_states, dtype=int)]
    for _ in range(max_iter):
        Q = q_values(mdp, pi)
        # Keep the current action on ties so the loop cannot cycle between equal actions.
        current = pi.argmax(axis=1)
        best = np.where(Q.max(axis=1) > Q[np.arange(mdp.n_states), current] + 1e-12, Q.argmax(axis=1), current)
        if (best == current).all():
            return pi, policy_evaluation(mdp, pi)
        pi = np.eye(mdp.n_actions)[best]
    raise RuntimeError("policy iteration did not converge")


def iterate_updates(mdp: MDP, pi_0: np.ndarray, eta: float, kind: Distance, n_iters: int) -> list[np.ndarray]:
    """pi_0, pi_1, ..., pi_K of the exact update (3) with Q = Q^{pi_k}."""
    policies = [pi_0]
    for _ in range(n_iters):
        policies.append(per_state_update(policies[-1], q_values(mdp, policies[-1]), eta, kind))
    return policies
