"""The numerical checks of Problem 1 (handout Section 1), run by notebook 01 and by the tests.

Each ``check_*`` function runs one claim of the handout (or of ``proofs/problem1.md``) on random
tabular MDPs from :mod:`hw4lib.tabular` and returns what the notebook prints and plots; its
``holds`` says whether the claim held in every trial, to the round-off tolerance ``TOL``:

* part (a): an exact step of Eq. (1) gains at least D(theta_{k+1}, theta_k) / eta
  (:func:`check_eq1_exact_steps`);
* part (c): Eq. (3) improves V at every state, with the bounds of the proof
  (:func:`improvement_margins`, :func:`check_eq3_monotone`);
* part (b): Eq. (2) maximised jointly equals Eq. (3) when d > 0 (:func:`check_eq2_equals_eq3`),
  and a state with d(s0) = 0 where it does not (:func:`check_zero_weight_state`);
* the handout's remark after (b)-(c): the mismatch between d and d_rho^{pi_k} changes the rate,
  not the sign (:func:`check_distribution_mismatch`);
* the performance difference lemma the proof of (c) rests on (:func:`check_performance_difference`).

The random generator is passed in; the notebook seeds one per check, so its numbers are fixed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .tabular import (
    MDP,
    Distance,
    UnreachableStateExample,
    distance,
    eq2_objective,
    iterate_updates,
    occupancy,
    per_state_update,
    performance_difference,
    policy_evaluation,
    policy_iteration,
    q_values,
    random_mdp,
    random_policy,
    sampled_update,
    solve_eq1_grid,
    solve_eq2,
    unreachable_state_example,
)

TOL = 1e-12
"""Round-off tolerance of every inequality the checks assert."""
EQ2_SOLVER_TOL = 1e-9
"""How close :func:`hw4lib.tabular.solve_eq2`'s iterative answer must come to the closed form of Eq. (3)."""
PDL_TOL = 1e-10
"""The lemma is an identity; its two sides come from different linear solves, hence a looser tolerance."""
KINDS: tuple[Distance, ...] = ("kl", "euclidean")


# ---- part (a): Eq. (1) ---------------------------------------------------------------------


@dataclass(frozen=True)
class Eq1Steps:
    """Exact steps theta_k -> theta_{k+1} of Eq. (1), one entry per step."""

    kind: np.ndarray
    """The distance D of each step ("kl" or "euclidean")."""
    gain: np.ndarray
    """V^{pi_theta_{k+1}}(rho) - V^{pi_theta_k}(rho)."""
    bound: np.ndarray
    """D(theta_{k+1}, theta_k) / eta, the gain part (a) guarantees."""

    @property
    def margin(self) -> float:
        """The smallest gain - D/eta; part (a) says it is >= 0."""
        return float(np.min(self.gain - self.bound))

    @property
    def median_ratio(self) -> float:
        """The median of gain / (D/eta) over the steps that moved (D > 0)."""
        moved = self.bound > 0
        return float(np.median(self.gain[moved] / self.bound[moved]))

    @property
    def holds(self) -> bool:
        return self.margin >= -TOL and self.bound.min() >= 0.0


def check_eq1_exact_steps(rng: np.random.Generator, n_mdps: int = 100, n_steps: int = 5, n_grid: int = 101,
                          etas: tuple[float, ...] = (0.3, 1.0, 3.0)) -> Eq1Steps:
    """Part (a): ``n_steps`` steps of Eq. (1), solved exactly on a grid (:func:`solve_eq1_grid`), from a random
    theta_0 on each of ``n_mdps`` random two-state, two-action MDPs (gamma = 0.9, random rho), for both
    distances, with eta drawn from ``etas``."""
    kinds, gains, bounds = [], [], []
    for _ in range(n_mdps):
        mdp = random_mdp(2, 2, 0.9, rng)
        rho = rng.dirichlet(np.ones(2))
        for kind in KINDS:
            eta = float(rng.choice(etas))
            theta = random_policy(2, 2, rng)
            for _ in range(n_steps):
                new = solve_eq1_grid(mdp, theta, rho, eta, kind, n_grid=n_grid)
                kinds.append(kind)
                gains.append((policy_evaluation(mdp, new) - policy_evaluation(mdp, theta)) @ rho)
                bounds.append(distance(new, theta, kind).sum() / eta)
                theta = new
    return Eq1Steps(kind=np.array(kinds), gain=np.array(gains), bound=np.array(bounds))


# ---- part (c): Eq. (3) improves at every state -----------------------------------------------


class ImprovementMargins(NamedTuple):
    """The worst margins of the three inequalities the proof of 1(c) gives; each is >= 0 when they hold."""

    state: float
    """min over k and s of V^{pi_{k+1}}(s) - V^{pi_k}(s): monotone at every state."""
    state_bound: float
    """min of V^{pi_{k+1}}(s) - V^{pi_k}(s) - D_s / eta, with D_s = D(pi_{k+1}(.|s), pi_k(.|s))."""
    rho_bound: float
    """min of V^{pi_{k+1}}(rho) - V^{pi_k}(rho) - sum_s d_rho^{pi_{k+1}}(s) D_s / (eta (1 - gamma))."""

    @property
    def holds(self) -> bool:
        return min(self) >= -TOL


def improvement_margins(mdp: MDP, policies: list[np.ndarray], rho: np.ndarray, eta: float,
                        kind: Distance) -> ImprovementMargins:
    """The margins of 1(c)'s bounds over the consecutive pairs of ``policies`` (pi_0, ..., pi_K of Eq. (3))."""
    V = np.array([policy_evaluation(mdp, p) for p in policies])
    worst = np.full(3, np.inf)
    for k in range(len(policies) - 1):
        D = distance(policies[k + 1], policies[k], kind)
        dV = V[k + 1] - V[k]
        # weighted by the occupancy of the *new* policy, as the performance difference lemma has it
        bound_rho = occupancy(mdp, policies[k + 1], rho) @ D / (eta * (1 - mdp.gamma))
        worst = np.minimum(worst, [dV.min(), (dV - D / eta).min(), dV @ rho - bound_rho])
    return ImprovementMargins(*(float(w) for w in worst))


@dataclass(frozen=True)
class Eq3Monotone:
    """Iterations of Eq. (3) on random MDPs, per setting (distance, eta)."""

    margins: dict[tuple[str, float], ImprovementMargins]
    """The worst margins over the MDPs and iterations of each setting."""
    suboptimality: dict[tuple[str, float], list[np.ndarray]]
    """V*(rho) - V^{pi_k}(rho) for k = 0..K, for the first MDPs of each setting."""

    @property
    def worst(self) -> ImprovementMargins:
        """The worst margins over all settings."""
        return ImprovementMargins(*np.array(list(self.margins.values())).min(axis=0))

    @property
    def holds(self) -> bool:
        return self.worst.holds


def check_eq3_monotone(rng: np.random.Generator, etas: tuple[float, ...] = (0.1, 1.0, 10.0), n_mdps: int = 200,
                       n_iters: int = 30, n_states: int = 6, n_actions: int = 3, gamma: float = 0.9,
                       n_curves: int = 10) -> Eq3Monotone:
    """Part (c) and the bounds of its proof: ``n_iters`` iterations of Eq. (3) with the exact Q^{pi_k} from a
    random pi_0, on ``n_mdps`` random MDPs (a random rho each) per distance and eta; the suboptimality curves
    of the first ``n_curves`` MDPs of each setting, against V* from policy iteration."""
    margins, curves = {}, {}
    for kind in KINDS:
        for eta in etas:
            runs = []
            curves[(kind, eta)] = []
            for i in range(n_mdps):
                mdp = random_mdp(n_states, n_actions, gamma, rng)
                rho = rng.dirichlet(np.ones(n_states))
                pis = iterate_updates(mdp, random_policy(n_states, n_actions, rng), eta, kind, n_iters)
                runs.append(improvement_margins(mdp, pis, rho, eta, kind))
                if i < n_curves:
                    V = np.array([policy_evaluation(mdp, p) for p in pis])
                    curves[(kind, eta)].append((policy_iteration(mdp)[1] - V) @ rho)
            margins[(kind, eta)] = ImprovementMargins(*np.array(runs).min(axis=0))
    return Eq3Monotone(margins=margins, suboptimality=curves)


# ---- part (b): Eq. (2) against Eq. (3) -------------------------------------------------------


@dataclass(frozen=True)
class Eq2VersusEq3:
    """The joint maximiser of Eq. (2) against the per-state one of Eq. (3), one entry per random MDP."""

    min_d: np.ndarray
    """min_s d(s) of the weights of each trial."""
    difference: dict[str, np.ndarray]
    """Per distance: max |argmax Eq. (2) - argmax Eq. (3)| over the states and actions of each trial."""

    @property
    def largest(self) -> float:
        return float(max(diff.max() for diff in self.difference.values()))

    @property
    def holds(self) -> bool:
        return self.largest < EQ2_SOLVER_TOL


def check_eq2_equals_eq3(rng: np.random.Generator, n_mdps: int = 30,
                         etas: tuple[float, ...] = (0.1, 1.0, 10.0)) -> Eq2VersusEq3:
    """Part (b): on random MDPs (5 states, 3 actions, gamma = 0.9), a random pi_k, its exact Q^{pi_k}, a
    full-support d ~ Dirichlet(3) and eta drawn from ``etas``, Eq. (2) solved by ascent (:func:`solve_eq2`,
    which never uses Eq. (3)) against the closed form of Eq. (3), for both distances."""
    min_d, difference = [], {kind: [] for kind in KINDS}
    for _ in range(n_mdps):
        mdp = random_mdp(5, 3, 0.9, rng)
        pi_k = random_policy(5, 3, rng)
        Q = q_values(mdp, pi_k)
        d = rng.dirichlet(3 * np.ones(5))
        eta = float(rng.choice(etas))
        min_d.append(d.min())
        for kind in KINDS:
            joint = solve_eq2(pi_k, Q, d, eta, kind)
            difference[kind].append(np.abs(joint - per_state_update(pi_k, Q, eta, kind)).max())
    return Eq2VersusEq3(min_d=np.array(min_d), difference={k: np.array(v) for k, v in difference.items()})


@dataclass(frozen=True)
class ZeroWeightState:
    """:func:`hw4lib.tabular.unreachable_state_example` and the values of its two updates."""

    example: UnreachableStateExample
    epsilon: float
    """P(s0 | s1, a0): 0 makes s0 unreachable under pi_hat, so d(s0) = 0."""
    V_k: np.ndarray
    """V^{pi_k}."""
    V_eq2: np.ndarray
    """V of the maximiser of Eq. (2) whose free row is on the worst action."""
    V_eq3: np.ndarray
    """V of the maximiser of Eq. (3)."""
    objective_gap: float
    """Eq. (2)'s objective at the Eq. (2) maximiser minus at the Eq. (3) one: 0 when both maximise Eq. (2)."""

    @property
    def holds(self) -> bool:
        """Both maximise Eq. (2) and Eq. (3) improves everywhere; with s0 unreachable, the Eq. (2) maximiser
        lowers V at s0 and at rho; with s0 reachable it is Eq. (3)'s and improves (1(b) and 1(c))."""
        ex, s0 = self.example, self.example.s0
        common = abs(self.objective_gap) < TOL and bool((self.V_eq3 >= self.V_k - TOL).all())
        if self.epsilon == 0.0:  # the counterexample: exactly zero weight, and V drops at s0 and at rho
            return bool(common and ex.d[s0] == 0.0 and self.V_eq2[s0] < self.V_k[s0] - 0.5
                        and self.V_eq2 @ ex.rho < self.V_k @ ex.rho - 0.1)
        return bool(common and ex.d.min() > 0 and np.abs(ex.eq2 - ex.eq3).max() < EQ2_SOLVER_TOL
                    and (self.V_eq2 >= self.V_k - TOL).all())


def check_zero_weight_state(kind: Distance, epsilon: float, eta: float = 1.0) -> ZeroWeightState:
    """Part (b), step 3: a state with d_rho^{pi_hat}(s0) = 0 leaves its row of Eq. (2) free, and a maximiser of
    Eq. (2) can lower V; Eq. (3) cannot (part (c)). ``epsilon`` > 0 makes s0 reachable."""
    ex = unreachable_state_example(kind, eta=eta, epsilon=epsilon)
    Q = q_values(ex.mdp, ex.pi_k)
    V_k, V_eq2, V_eq3 = (policy_evaluation(ex.mdp, p) for p in (ex.pi_k, ex.eq2, ex.eq3))
    gap = eq2_objective(ex.eq2, ex.pi_k, Q, ex.d, eta, kind) - eq2_objective(ex.eq3, ex.pi_k, Q, ex.d, eta, kind)
    return ZeroWeightState(example=ex, epsilon=epsilon, V_k=V_k, V_eq2=V_eq2, V_eq3=V_eq3, objective_gap=gap)


# ---- distribution mismatch: the rate, not the sign -------------------------------------------


def behaviour_distributions(n_states: int, rng: np.random.Generator) -> dict[str, np.ndarray | None]:
    """The behaviour distributions d of :func:`check_distribution_mismatch`; None is the on-policy
    d_rho^{pi_k}, which changes with k."""
    concentrated = np.full(n_states, 0.1 / (n_states - 1))
    concentrated[0] = 0.9
    return {"uniform": np.ones(n_states) / n_states, "on-policy": None,
            "skewed Dirichlet(0.3)": rng.dirichlet(0.3 * np.ones(n_states)), "90% on one state": concentrated}


def sampled_run(mdp: MDP, pi_0: np.ndarray, d: np.ndarray | None, rho: np.ndarray, eta: float, kind: Distance,
                n_iters: int, batch: int, rng: np.random.Generator) -> np.ndarray:
    """V^{pi_k}(rho) for k < ``n_iters`` of off-policy tabular actor-critic: each step applies Eq. (3) at
    ``batch`` states drawn from d (``None``: from d_rho^{pi_k}) and keeps pi_k elsewhere."""
    pi, values = pi_0, []
    for _ in range(n_iters):
        values.append(policy_evaluation(mdp, pi) @ rho)
        weights = occupancy(mdp, pi, rho) if d is None else d
        states = rng.choice(mdp.n_states, size=batch, p=weights)
        pi = sampled_update(pi, q_values(mdp, pi), states, eta, kind)
    return np.array(values)


@dataclass(frozen=True)
class DistributionMismatch:
    """Sampled runs of Eq. (3) under several behaviour distributions."""

    min_step: float
    """min over all runs and iterations of V^{pi_{k+1}}(rho) - V^{pi_k}(rho)."""
    suboptimality: dict[tuple[str, str], np.ndarray]
    """Per (distance, behaviour distribution): V*(rho) - V^{pi_k}(rho), shape (runs, iterations)."""

    @property
    def distributions(self) -> list[str]:
        """The names of the behaviour distributions, in the order they ran."""
        return list(dict.fromkeys(name for _, name in self.suboptimality))

    @property
    def holds(self) -> bool:
        return self.min_step >= -TOL


def check_distribution_mismatch(rng: np.random.Generator,
                                settings: tuple[tuple[Distance, float], ...] = (("kl", 1.0), ("euclidean", 0.3)),
                                n_runs: int = 10, n_states: int = 10, n_actions: int = 3, n_iters: int = 200,
                                batch: int = 2) -> DistributionMismatch:
    """The handout's remark after (b)-(c): with d_rho^{pi_hat} != d_rho^{pi_k}, the sampled update
    (:func:`sampled_run`, rho uniform, gamma = 0.9) is still monotone in V^{pi_k}(rho); only its speed
    depends on d. For each (distance, eta) of ``settings``, ``n_runs`` random MDPs, each run from one random
    pi_0 under every distribution of :func:`behaviour_distributions`."""
    rho = np.ones(n_states) / n_states
    min_step, subopt = np.inf, {}
    for kind, eta in settings:
        for _ in range(n_runs):
            mdp = random_mdp(n_states, n_actions, 0.9, rng)
            pi_0 = random_policy(n_states, n_actions, rng)
            V_star = policy_iteration(mdp)[1] @ rho
            for name, d in behaviour_distributions(n_states, rng).items():
                values = sampled_run(mdp, pi_0, d, rho, eta, kind, n_iters, batch, rng)
                min_step = min(min_step, np.diff(values).min())
                subopt.setdefault((kind, name), []).append(V_star - values)
    return DistributionMismatch(min_step=float(min_step), suboptimality={k: np.array(v) for k, v in subopt.items()})


# ---- the performance difference lemma --------------------------------------------------------


@dataclass(frozen=True)
class PerformanceDifference:
    """The two sides of the performance difference lemma, one entry per random pair of policies."""

    lhs: np.ndarray
    """V^{pi'}(rho) - V^{pi}(rho), from two linear solves."""
    rhs: np.ndarray
    """1/(1-gamma) sum_s d_rho^{pi'}(s) sum_a pi'(a|s) A^{pi}(s, a) (:func:`performance_difference`)."""

    @property
    def error(self) -> float:
        return float(np.abs(self.lhs - self.rhs).max())

    @property
    def holds(self) -> bool:
        return self.error < PDL_TOL


def check_performance_difference(rng: np.random.Generator, n_pairs: int = 1000) -> PerformanceDifference:
    """The lemma on ``n_pairs`` random pairs (pi, pi'), each on a random MDP with 2-8 states, 2-4 actions,
    gamma uniform in [0, 0.99) and a random rho."""
    lhs, rhs = [], []
    for _ in range(n_pairs):
        S, A = int(rng.integers(2, 9)), int(rng.integers(2, 5))
        mdp = random_mdp(S, A, float(rng.uniform(0.0, 0.99)), rng)
        pi_old, pi_new = random_policy(S, A, rng), random_policy(S, A, rng)
        rho = rng.dirichlet(np.ones(S))
        lhs.append((policy_evaluation(mdp, pi_new) - policy_evaluation(mdp, pi_old)) @ rho)
        rhs.append(performance_difference(mdp, pi_new, pi_old, rho))
    return PerformanceDifference(lhs=np.array(lhs), rhs=np.array(rhs))
