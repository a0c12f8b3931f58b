"""Tests for hw4lib.tabular (handout Section 1): exact evaluation, the updates of
Eqs. (1)-(3), and the monotonic improvement they guarantee."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hw4lib import problem1 as p1
from hw4lib import tabular as tb

KINDS = ("kl", "euclidean")


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


# --- evaluation -------------------------------------------------------------------------


def test_policy_evaluation_is_the_bellman_fixed_point() -> None:
    rng = _rng(0)
    for _ in range(20):
        mdp = tb.random_mdp(7, 3, 0.95, rng)
        pi = tb.random_policy(7, 3, rng)
        V = tb.policy_evaluation(mdp, pi)
        r_pi = (pi * mdp.R).sum(axis=1)
        P_pi = np.einsum("sa,sat->st", pi, mdp.P)
        np.testing.assert_allclose(V, r_pi + mdp.gamma * P_pi @ V, atol=1e-12)
        # Iterating the Bellman operator from zero converges to the same point.
        W = np.zeros(7)
        for _ in range(1200):
            W = r_pi + mdp.gamma * P_pi @ W
        np.testing.assert_allclose(V, W, atol=1e-9)


def test_policy_evaluation_matches_monte_carlo_rollouts() -> None:
    rng = _rng(1)
    S, A, gamma, n, horizon = 4, 2, 0.6, 40_000, 60  # gamma**60 < 1e-13
    mdp = tb.random_mdp(S, A, gamma, rng)
    pi = tb.random_policy(S, A, rng)
    V = tb.policy_evaluation(mdp, pi)
    for s0 in range(S):
        state = np.full(n, s0)
        ret = np.zeros(n)
        for t in range(horizon):
            action = (rng.random(n)[:, None] > np.cumsum(pi[state], axis=1)).sum(axis=1)
            action = np.minimum(action, A - 1)
            ret += gamma**t * mdp.R[state, action]
            cdf = np.cumsum(mdp.P[state, action], axis=1)
            state = np.minimum((rng.random(n)[:, None] > cdf).sum(axis=1), S - 1)
        stderr = ret.std() / np.sqrt(n)
        assert abs(ret.mean() - V[s0]) < 5 * stderr, (s0, ret.mean(), V[s0], stderr)


def test_q_advantage_and_occupancy_identities() -> None:
    rng = _rng(2)
    mdp = tb.random_mdp(6, 4, 0.9, rng)
    pi = tb.random_policy(6, 4, rng)
    V, Q, A = tb.policy_evaluation(mdp, pi), tb.q_values(mdp, pi), tb.advantage(mdp, pi)
    np.testing.assert_allclose((pi * Q).sum(axis=1), V, atol=1e-12)
    np.testing.assert_allclose((pi * A).sum(axis=1), 0.0, atol=1e-12)
    rho = rng.dirichlet(np.ones(6))
    d = tb.occupancy(mdp, pi, rho)
    assert d.min() >= (1 - mdp.gamma) * rho.min() - 1e-15
    np.testing.assert_allclose(d.sum(), 1.0, atol=1e-12)
    # Against the defining series (1 - gamma) sum_t gamma^t rho^T P_pi^t.
    P_pi = np.einsum("sa,sat->st", pi, mdp.P)
    series, mu = np.zeros(6), rho.copy()
    for t in range(600):
        series += (1 - mdp.gamma) * mdp.gamma**t * mu
        mu = mu @ P_pi
    np.testing.assert_allclose(d, series, atol=1e-12)
    # V(rho) = <d, r_pi> / (1 - gamma).
    np.testing.assert_allclose(rho @ V, d @ (pi * mdp.R).sum(axis=1) / (1 - mdp.gamma), atol=1e-12)


def test_performance_difference_lemma() -> None:
    # 200 random pairs on random MDPs (2-8 states, gamma up to 0.99): both sides agree to 1e-10
    result = p1.check_performance_difference(_rng(3), n_pairs=200)
    assert result.holds, result.error


def test_policy_iteration_satisfies_bellman_optimality() -> None:
    rng = _rng(4)
    mdp = tb.random_mdp(8, 3, 0.9, rng)
    pi_star, V_star = tb.policy_iteration(mdp)
    Q_star = mdp.R + mdp.gamma * mdp.P @ V_star
    np.testing.assert_allclose(V_star, Q_star.max(axis=1), atol=1e-10)
    for _ in range(50):  # no policy beats it anywhere
        assert (tb.policy_evaluation(mdp, tb.random_policy(8, 3, rng)) <= V_star + 1e-12).all()


def test_mdp_validation() -> None:
    rng = _rng(5)
    mdp = tb.random_mdp(3, 2, 0.5, rng)
    with pytest.raises(ValueError, match="gamma"):
        tb.MDP(P=mdp.P, R=mdp.R, gamma=1.0)
    with pytest.raises(ValueError, match="shape"):
        tb.MDP(P=mdp.P[:, :1], R=mdp.R, gamma=0.5)
    with pytest.raises(ValueError, match="policy"):
        tb.policy_evaluation(mdp, np.ones((3, 2)))


# --- the simplex projection and the updates of Eq. (3) ----------------------------------


def test_project_simplex_against_brute_force() -> None:
    rng = _rng(6)
    # All points of the simplex in R^3 on a grid of step 1/300 (45,451 points).
    n = 300
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    keep = i + j <= n
    grid = np.stack([i[keep], j[keep], n - i[keep] - j[keep]], axis=1) / n
    v = rng.normal(scale=2.0, size=(40, 3))
    x = tb.project_simplex(v)
    assert (x >= 0).all()
    np.testing.assert_allclose(x.sum(axis=1), 1.0, atol=1e-12)
    for row, proj in zip(v, x):
        best_on_grid = np.sqrt(((grid - row) ** 2).sum(axis=1)).min()
        dist = np.sqrt(((proj - row) ** 2).sum())
        # Never farther than the best grid point, and within the grid's resolution of it.
        assert dist <= best_on_grid + 1e-12
        assert best_on_grid - dist < 2.0 / n


def test_project_simplex_no_random_feasible_point_is_closer() -> None:
    rng = _rng(7)
    v = rng.normal(scale=3.0, size=(30, 6))
    x = tb.project_simplex(v)
    for row, proj in zip(v, x):
        # Interior points, sparse points on faces, and vertices.
        cand = np.concatenate([
            rng.dirichlet(np.ones(6), size=3000),
            rng.dirichlet(0.05 * np.ones(6), size=3000),
            np.eye(6),
            proj + 1e-3 * (rng.dirichlet(np.ones(6), size=500) - proj),  # near the answer
        ])
        assert ((cand - row) ** 2).sum(axis=1).min() >= ((proj - row) ** 2).sum() - 1e-12
    # A point of the simplex is its own projection; shifting by a constant does not matter.
    p = rng.dirichlet(np.ones(6), size=5)
    np.testing.assert_allclose(tb.project_simplex(p), p, atol=1e-12)
    np.testing.assert_allclose(tb.project_simplex(p + 7.0), p, atol=1e-12)


@pytest.mark.parametrize("kind", KINDS)
def test_per_state_update_maximises_eq3(kind: str) -> None:
    rng = _rng(8)
    for eta in (0.1, 1.0, 10.0):
        pi_k = tb.random_policy(4, 5, rng)
        Q = rng.normal(size=(4, 5))
        new = tb.per_state_update(pi_k, Q, eta, kind)
        np.testing.assert_allclose(new.sum(axis=1), 1.0, atol=1e-12)

        def f(p: np.ndarray, s: int) -> np.ndarray:
            return (p - pi_k[s]) @ Q[s] - tb.distance(p, pi_k[s], kind) / eta

        for s in range(4):
            cand = np.concatenate([rng.dirichlet(np.ones(5), size=3000), rng.dirichlet(0.1 * np.ones(5), size=3000)])
            cand = np.concatenate([cand, new[s] + 1e-4 * (cand[:500] - new[s])])
            assert f(cand, s).max() <= f(new[s], s) + 1e-12
            assert f(new[s], s) >= -1e-15  # pi_k is feasible and scores 0


def test_kl_update_is_stable_for_huge_steps() -> None:
    pi_k = np.array([[0.5, 0.5, 0.0], [1e-300, 1.0 - 1e-300, 0.0]])
    Q = np.array([[1e4, 0.0, 5e4], [1e5, 0.0, 0.0]])
    new = tb.kl_update(pi_k, Q, eta=100.0)
    assert np.isfinite(new).all()
    np.testing.assert_allclose(new, [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])  # support of pi_k is kept


# --- Eq. (1), Eq. (2) and monotonic improvement -------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
def test_monotonic_improvement_over_200_mdps(kind: str) -> None:
    rng = _rng(9)
    for i, eta in itertools.product(range(200), (0.3, 5.0)):
        mdp = tb.random_mdp(5, 3, 0.9, rng)
        rho = rng.dirichlet(np.ones(5))
        pis = tb.iterate_updates(mdp, tb.random_policy(5, 3, rng), eta, kind, 8)
        # monotone at every state, with the per-state and occupancy-weighted bounds of the proof of 1(c)
        margins = p1.improvement_margins(mdp, pis, rho, eta, kind)
        assert margins.holds, (i, eta, margins)


@pytest.mark.parametrize("kind", KINDS)
def test_eq1_grid_maximiser_satisfies_part_a(kind: str) -> None:
    rng = _rng(10)
    for _ in range(30):
        mdp = tb.random_mdp(2, 2, 0.8, rng)
        rho = rng.dirichlet(np.ones(2))
        theta = tb.random_policy(2, 2, rng)
        new = tb.solve_eq1_grid(mdp, theta, rho, 1.0, kind, n_grid=51)
        gap = (tb.policy_evaluation(mdp, new) - tb.policy_evaluation(mdp, theta)) @ rho
        assert gap >= tb.distance(new, theta, kind).sum() - 1e-12


def test_eq1_grid_stays_where_d_is_finite() -> None:
    rng = _rng(14)
    mdp = tb.random_mdp(2, 2, 0.8, rng)
    rho = np.array([0.5, 0.5])
    theta = tb.random_policy(2, 2, rng)
    for _ in range(5):  # iterates of Eq. (1) stay inside the grid, so KL stays finite at every step
        new = tb.solve_eq1_grid(mdp, theta, rho, 100.0, "kl", n_grid=9)
        assert 0.0 < new.min() and np.isfinite(tb.distance(new, theta, "kl")).all()
        theta = new
    # A large step reached an end of the grid, so the open interval mattered.
    assert new[:, 0].min() == pytest.approx(0.1) or new[:, 0].max() == pytest.approx(0.9)
    with pytest.raises(ValueError, match="infinite"):
        tb.solve_eq1_grid(mdp, np.array([[1.0, 0.0], [0.5, 0.5]]), rho, 1.0, "kl")


@pytest.mark.parametrize("kind", KINDS)
def test_eq2_solved_directly_equals_eq3(kind: str) -> None:
    rng = _rng(11)
    for _ in range(10):
        pi_k = tb.random_policy(5, 3, rng)
        Q = rng.normal(size=(5, 3)) * 3
        d = rng.dirichlet(2 * np.ones(5))
        eta = float(rng.choice([0.1, 1.0, 10.0]))
        joint = tb.solve_eq2(pi_k, Q, d, eta, kind)
        np.testing.assert_allclose(joint, tb.per_state_update(pi_k, Q, eta, kind), atol=1e-9)


@pytest.mark.parametrize("kind", KINDS)
def test_eq2_leaves_zero_weight_rows_free(kind: str) -> None:
    rng = _rng(12)
    mdp = tb.random_mdp(4, 3, 0.9, rng)
    pi_k = tb.random_policy(4, 3, rng)
    Q = tb.q_values(mdp, pi_k)
    d = np.array([0.0, 0.5, 0.3, 0.2])
    worst = pi_k.copy()
    worst[0] = np.eye(3)[Q[0].argmin()]
    safe = tb.solve_eq2(pi_k, Q, d, 1.0, kind)
    bad = tb.solve_eq2(pi_k, Q, d, 1.0, kind, free_rows=worst)
    np.testing.assert_array_equal(safe[0], pi_k[0])
    np.testing.assert_array_equal(bad[0], worst[0])
    np.testing.assert_allclose(safe[1:], bad[1:], atol=1e-12)
    assert tb.eq2_objective(safe, pi_k, Q, d, 1.0, kind) == pytest.approx(tb.eq2_objective(bad, pi_k, Q, d, 1.0, kind))
    assert (tb.policy_evaluation(mdp, safe) >= tb.policy_evaluation(mdp, pi_k) - 1e-12).all()
    # The worst action is worse than the current average at s0, so the bad fill is a real choice.
    assert Q[0].min() < tb.policy_evaluation(mdp, pi_k)[0]
    with pytest.raises(ValueError):
        tb.solve_eq2(pi_k, Q, np.zeros(4), 1.0, kind)


@pytest.mark.parametrize("kind", KINDS)
def test_unreachable_state_breaks_eq2_but_not_eq3(kind: str) -> None:
    ex = tb.unreachable_state_example(kind, eta=1.0)
    s0, others = ex.s0, np.arange(2) != ex.s0
    # s0 is never visited by pi_hat from rho: d(s0) is exactly zero, not merely small.
    assert ex.rho[s0] == 0.0 and (tb.transition_matrix(ex.mdp, ex.behaviour)[:, s0] == 0.0).all()
    assert ex.d[s0] == 0.0 and (ex.d[others] > 0).all()
    Q = tb.q_values(ex.mdp, ex.pi_k)
    V_k, V_2, V_3 = (tb.policy_evaluation(ex.mdp, p) for p in (ex.pi_k, ex.eq2, ex.eq3))
    np.testing.assert_allclose(V_k, [0.6, 0.2], atol=1e-12)
    # eq2 maximises Eq. (2): it matches Eq. (3) where d > 0 and has the same objective as eq3,
    # which maximises Eq. (2) by 1(b) step 1; at s0 it moved away from pi_k, to the worst action.
    np.testing.assert_allclose(ex.eq2[others], ex.eq3[others], atol=1e-9)
    assert tb.eq2_objective(ex.eq2, ex.pi_k, Q, ex.d, 1.0, kind) == pytest.approx(
        tb.eq2_objective(ex.eq3, ex.pi_k, Q, ex.d, 1.0, kind), abs=1e-12)
    np.testing.assert_array_equal(ex.eq2[s0], np.eye(2)[Q[s0].argmin()])
    assert np.abs(ex.eq2[s0] - ex.pi_k[s0]).max() == 0.5
    # ... and it lowers V at s0 (rho' = point mass at s0) and at the training rho as well.
    assert V_2[s0] < V_k[s0] - 0.5 and V_2 @ ex.rho < V_k @ ex.rho - 0.1
    # The maximiser of Eq. (3) (unique for both distances) improves at every state, strictly at s0.
    assert (V_3 >= V_k - 1e-12).all() and V_3[s0] > V_k[s0] + 0.2

    # The same MDP with one small transition probability into s0: d > 0 everywhere, and the
    # maximiser of Eq. (2), with the same adversarial fill offered, is Eq. (3)'s and improves.
    reach = tb.unreachable_state_example(kind, eta=1.0, epsilon=0.01)
    assert (reach.d > 1e-3).all()
    np.testing.assert_allclose(reach.eq2, reach.eq3, atol=1e-9)
    V_k, V_2 = tb.policy_evaluation(reach.mdp, reach.pi_k), tb.policy_evaluation(reach.mdp, reach.eq2)
    assert (V_2 >= V_k - 1e-12).all() and V_2[s0] > V_k[s0] + 0.2


@pytest.mark.parametrize("kind", KINDS)
def test_sampled_updates_are_monotone(kind: str) -> None:
    rng = _rng(13)
    for _ in range(20):
        mdp = tb.random_mdp(6, 3, 0.9, rng)
        pi = tb.random_policy(6, 3, rng)
        d = rng.dirichlet(0.3 * np.ones(6))
        V = tb.policy_evaluation(mdp, pi)
        for _ in range(30):
            states = rng.choice(6, size=2, p=d)
            new = tb.sampled_update(pi, tb.q_values(mdp, pi), states, 1.0, kind)
            untouched = np.setdiff1d(np.arange(6), states)
            np.testing.assert_array_equal(new[untouched], pi[untouched])
            V_new = tb.policy_evaluation(mdp, new)
            assert (V_new >= V - 1e-12).all()
            pi, V = new, V_new
