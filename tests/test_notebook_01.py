"""Notebook 01 and its checks: the checks (hw4lib.problem1) called directly, fast and without a kernel, on
fewer and smaller MDPs than the notebook runs; the notebook itself executed headless, where every check asserts."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hw4lib import problem1 as p1
from hw4lib import tabular as tb

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "01_monotonic_improvement.ipynb"


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def test_notebook_01_executes_with_figures_and_proofs(notebook_01) -> None:
    _, nb, _ = notebook_01  # executed once per session in conftest; a failing check raises there
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    n_png = sum("image/png" in o.get("data", {}) for o in outputs)
    assert n_png == 6, f"expected the 6 figures of the numerical checks, got {n_png}"
    markdown = "".join(o["data"]["text/markdown"] for o in outputs if "text/markdown" in o.get("data", {}))
    for part in ("1(a)", "1(b)", "1(c)"):
        assert f"Problem {part}" in markdown, f"the proofs output lacks Problem {part}"


def test_notebook_01_cells_are_calls_that_fit_on_a_screen() -> None:
    cells = [c for c in json.loads(NOTEBOOK.read_text())["cells"] if c["cell_type"] == "code"]
    sources = ["".join(c["source"]) for c in cells]
    too_long = {c["id"]: len(s.splitlines()) for c, s in zip(cells, sources) if len(s.splitlines()) > 20}
    assert not too_long, too_long
    # the checks are library calls: no loop over random MDPs written in the notebook
    code = "\n".join(sources)
    assert "random_mdp" not in code and "tb." not in code
    for name in ("check_eq1_exact_steps", "check_eq3_monotone", "check_eq2_equals_eq3", "check_zero_weight_state",
                 "check_distribution_mismatch", "check_performance_difference"):
        assert f"p1.{name}(" in code, name


# ---- part (a): Eq. (1) ---------------------------------------------------------------------


def test_eq1_exact_steps_gain_at_least_d_over_eta() -> None:
    steps = p1.check_eq1_exact_steps(_rng(1), n_mdps=4, n_steps=3, n_grid=21)
    assert steps.holds
    assert len(steps.gain) == len(steps.bound) == 4 * 2 * 3
    assert sorted(set(steps.kind)) == ["euclidean", "kl"]
    assert steps.margin == pytest.approx((steps.gain - steps.bound).min(), abs=0)
    assert (steps.bound >= 0).all() and steps.median_ratio >= 1.0 - 1e-12


def test_eq1_steps_below_the_bound_fail() -> None:
    bad = p1.Eq1Steps(kind=np.array(["kl", "kl"]), gain=np.array([1.0, 0.1]), bound=np.array([0.5, 0.2]))
    assert bad.margin == pytest.approx(-0.1) and not bad.holds


# ---- part (c): Eq. (3) -----------------------------------------------------------------------


def test_improvement_margins_of_eq3_iterates_are_non_negative() -> None:
    rng = _rng(2)
    mdp = tb.random_mdp(5, 3, 0.9, rng)
    rho = rng.dirichlet(np.ones(5))
    for kind in p1.KINDS:
        pis = tb.iterate_updates(mdp, tb.random_policy(5, 3, rng), 1.0, kind, 6)
        margins = p1.improvement_margins(mdp, pis, rho, 1.0, kind)
        assert margins.holds, margins
        # V_1 - V_0 is one of the steps, so the worst margin is no larger
        dV = tb.policy_evaluation(mdp, pis[1]) - tb.policy_evaluation(mdp, pis[0])
        assert margins.state <= dV.min() and margins.state_bound <= dV.min()


def test_improvement_margins_see_a_step_that_lowers_v() -> None:
    rng = _rng(3)
    mdp = tb.random_mdp(4, 2, 0.9, rng)
    rho = np.full(4, 0.25)
    pi_star, V_star = tb.policy_iteration(mdp)
    worse = tb.random_policy(4, 2, rng)
    margins = p1.improvement_margins(mdp, [pi_star, worse], rho, 1.0, "euclidean")
    dV = tb.policy_evaluation(mdp, worse) - V_star
    assert margins.state == pytest.approx(dV.min()) and margins.state < 0 and not margins.holds
    D = tb.distance(worse, pi_star, "euclidean")
    assert margins.state_bound == pytest.approx((dV - D).min())


def test_eq3_monotone_on_a_few_mdps() -> None:
    etas = (0.1, 10.0)
    result = p1.check_eq3_monotone(_rng(4), etas=etas, n_mdps=3, n_iters=5, n_states=4, n_actions=3, n_curves=2)
    assert result.holds
    assert set(result.margins) == {(kind, eta) for kind in p1.KINDS for eta in etas}
    assert result.worst == p1.ImprovementMargins(*np.array(list(result.margins.values())).min(axis=0))
    for curves in result.suboptimality.values():
        assert len(curves) == 2 and all(len(c) == 6 for c in curves)
        for c in curves:  # V* - V^{pi_k} is non-negative and shrinks with k
            assert c.min() >= -1e-12 and (np.diff(c) <= 1e-12).all()


# ---- part (b): Eq. (2) -----------------------------------------------------------------------


def test_eq2_equals_eq3_on_a_few_mdps() -> None:
    result = p1.check_eq2_equals_eq3(_rng(5), n_mdps=3)
    assert result.holds
    assert len(result.min_d) == 3 and (result.min_d > 0).all()
    assert set(result.difference) == set(p1.KINDS) and result.largest < p1.EQ2_SOLVER_TOL


@pytest.mark.parametrize("kind", p1.KINDS)
@pytest.mark.parametrize("epsilon", (0.0, 0.01))
def test_zero_weight_state(kind: str, epsilon: float) -> None:
    result = p1.check_zero_weight_state(kind, epsilon)
    assert result.holds
    s0 = result.example.s0
    assert abs(result.objective_gap) < p1.TOL
    if epsilon == 0.0:
        np.testing.assert_allclose(result.V_k, [0.6, 0.2], atol=1e-12)  # the numbers of proofs/problem1.md
        assert result.example.d[s0] == 0.0 and result.V_eq2[s0] < result.V_k[s0]
    else:
        assert result.example.d.min() > 0 and (result.V_eq2 >= result.V_k - 1e-12).all()
    if kind == "kl" and epsilon == 0.0:
        np.testing.assert_allclose(result.V_eq3, [0.889, 0.315], atol=5e-4)


def test_zero_weight_state_fails_when_eq2_does_not_lower_v() -> None:
    result = p1.check_zero_weight_state("kl", 0.0)
    # an Eq. (2) maximiser that happens to keep V is no counterexample
    assert not p1.ZeroWeightState(**{**result.__dict__, "V_eq2": result.V_k}).holds


# ---- distribution mismatch and the performance difference lemma ----------------------------


def test_behaviour_distributions() -> None:
    dists = p1.behaviour_distributions(5, _rng(6))
    assert list(dists) == ["uniform", "on-policy", "skewed Dirichlet(0.3)", "90% on one state"]
    assert dists["on-policy"] is None and dists["90% on one state"][0] == 0.9
    for d in (d for d in dists.values() if d is not None):
        assert d.sum() == pytest.approx(1.0) and (d >= 0).all()


def test_distribution_mismatch_changes_the_rate_not_the_sign() -> None:
    result = p1.check_distribution_mismatch(_rng(7), n_runs=2, n_states=4, n_iters=25)
    assert result.holds
    assert result.distributions == list(p1.behaviour_distributions(4, _rng(0)))
    for runs in result.suboptimality.values():
        assert runs.shape == (2, 25) and runs.min() >= -1e-12
        assert (np.diff(runs, axis=1) <= 1e-12).all()  # monotone: the suboptimality never grows


def test_sampled_run_starts_at_pi_0_and_rises() -> None:
    rng = _rng(8)
    mdp = tb.random_mdp(3, 2, 0.9, rng)
    pi_0, rho = tb.random_policy(3, 2, rng), np.full(3, 1 / 3)
    for d in (None, np.array([1.0, 0.0, 0.0])):
        values = p1.sampled_run(mdp, pi_0, d, rho, 1.0, "kl", 8, 2, rng)
        assert values.shape == (8,) and values[0] == pytest.approx(tb.policy_evaluation(mdp, pi_0) @ rho)
        assert (np.diff(values) >= -1e-12).all()


def test_performance_difference_check() -> None:
    result = p1.check_performance_difference(_rng(9), n_pairs=50)
    assert result.holds and result.lhs.shape == result.rhs.shape == (50,)
    assert result.error == np.abs(result.lhs - result.rhs).max()
    assert not p1.PerformanceDifference(lhs=result.lhs, rhs=result.rhs + 1e-6).holds
