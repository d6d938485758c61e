"""The accelerators and the predictor as pure numerics (no slaves, no FMI).

On an affine map G(x) = A x + b the exact properties are known: a secant method (Aitken in
one dimension) is exact after two residuals, IQN-ILS builds the exact inverse Jacobian of the
residual from n independent secant pairs (so it converges in at most n + 1 updates), and
with reuse a second step with the same Jacobian converges in one update.
"""

from __future__ import annotations

import numpy as np
import pytest
from railcosim_orchestrator.acceleration import IQNILS, Aitken, ConstantRelaxation, extrapolate


def solve(accelerator, operator, offset, x0, max_evaluations=50, tolerance=1e-11):
    """Iterate x -> G(x) = operator x + offset with the accelerator; evaluations used."""
    accelerator.start_step()
    x = np.array(x0, dtype=float)
    for evaluation in range(1, max_evaluations + 1):
        image = operator @ x + offset
        if np.linalg.norm(image - x) <= tolerance * max(1.0, np.linalg.norm(image)):
            accelerator.accept_step()
            return evaluation, image
        x = accelerator.update(x, image)
    raise AssertionError("no convergence")


def divergent_operator(n: int, seed: int = 3) -> np.ndarray:
    """A random non-symmetric operator with spectral radius 1.5 (plain iteration diverges)."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, n))
    return 1.5 * a / np.max(np.abs(np.linalg.eigvals(a)))


def test_iqn_ils_converges_in_n_plus_one_updates_on_an_affine_map():
    n = 4
    operator = divergent_operator(n)
    offset = np.arange(1.0, n + 1.0)
    evaluations, x = solve(IQNILS(0.5, reuse_steps=0), operator, offset, np.zeros(n))
    exact = np.linalg.solve(np.eye(n) - operator, offset)
    # n + 1 updates after the first evaluation, plus the evaluation that confirms: n + 2
    assert evaluations <= n + 2
    assert np.allclose(x, exact, rtol=1e-9)
    with pytest.raises(AssertionError, match="no convergence"):
        solve(ConstantRelaxation(1.0), operator, offset, np.zeros(n))


def test_iqn_ils_reuse_makes_the_next_step_converge_in_one_update():
    n = 3
    operator = divergent_operator(n, seed=7)
    reusing = IQNILS(0.5, reuse_steps=2)
    solve(reusing, operator, np.ones(n), np.zeros(n))
    # same Jacobian, new right-hand side (the next time step of a linear problem)
    evaluations, x = solve(reusing, operator, np.array([2.0, -1.0, 0.5]), np.ones(n))
    assert evaluations == 2  # one update with the reused inverse Jacobian is exact
    assert np.allclose(x, np.linalg.solve(np.eye(n) - operator, [2.0, -1.0, 0.5]), rtol=1e-9)
    fresh = IQNILS(0.5, reuse_steps=0)
    assert solve(fresh, operator, np.array([2.0, -1.0, 0.5]), np.ones(n))[0] > 2


def test_aitken_is_the_secant_method_in_one_dimension():
    # G(x) = -3 x + 4 diverges under plain iteration; fixed point x = 1
    operator, offset = np.array([[-3.0]]), np.array([4.0])
    aitken = Aitken(0.5)
    evaluations, x = solve(aitken, operator, offset, [0.0])
    assert evaluations == 3  # relaxation with 0.5, then the exact secant step, then confirm
    assert x[0] == pytest.approx(1.0, rel=1e-12)
    # the factor found, 1 / (1 - (-3)) = 0.25, starts the next step: exact at once
    assert aitken.relaxation == pytest.approx(0.25, rel=1e-12)
    assert solve(aitken, operator, np.array([8.0]), [0.0])[0] == 2


def test_iqn_filter_drops_dependent_columns():
    iqn = IQNILS(0.5, reuse_steps=0)
    # columns newest first; the second is twice the first (no new information) and is dropped
    v = np.array([[1.0, 2.0, 0.0], [2.0, 4.0, 0.0], [0.0, 1.0, 1.0]]).T
    w = 10.0 * v
    kept_v, kept_w = iqn._filter(v, w)
    assert np.array_equal(kept_v, v[:, [0, 2]]) and np.array_equal(kept_w, w[:, [0, 2]])


def test_extrapolation_is_exact_for_polynomials_of_its_order():
    times = [0.0, 0.1, 0.25]  # uneven steps, as after a step size change
    quadratic = [np.array([1 + 2 * t - 3 * t**2]) for t in times]
    assert extrapolate(times, quadratic, 0.4, 2)[0] == pytest.approx(1 + 0.8 - 0.48, rel=1e-13)
    linear = [np.array([5 - t]) for t in times]
    assert extrapolate(times, linear, 0.7, 1)[0] == pytest.approx(4.3, rel=1e-13)
    assert extrapolate(times, linear, 0.7, 0)[0] == linear[-1][0]
    # with one known point the order drops to 0 (start of a run)
    assert extrapolate([0.0], [np.array([3.0])], 0.1, 2)[0] == 3.0
