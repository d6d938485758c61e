"""The compiled monolithic run (railcosim/reference/kernels_numba.py, issue 15) against the
numpy path it replaces (MonolithicSolver.run_numpy, the code kept as fallback and check).

The compiled run rearranges the modal algebra (the Radau stage operator as a rational function
of z = h lambda, flexibilities as symmetric real dot products) and reassociates the mode sums,
so the two agree to round-off, not bit for bit: measured on the 30-bay stiff CI case (702
modes, 0.02 s, default irregularity) at most 1.6e-12 of each history's peak (rail_vz,
probe accelerations), 7e-14 on the forces; the tests assert 1e-10. Without numba (or with
RAILCOSIM_NUMBA=0) the numpy path runs unchanged (bit for bit the previous code).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from railcosim_fmus.common.errors import ParameterError, SolverError
from railcosim_fmus.vehicle.contact import LinearisedHertzLaw
from railcosim_fmus.vehicle.model import build_model
from railcosim_fmus.vehicle.parameters import x2000_parameters
from railcosim_fmus.vehicle.train import compose_train

from railcosim.irregularity import default_profile_path
from railcosim.reference import ProbePoints, RailSurface, ReferenceCase, solve_monolithic
from railcosim.reference.monolithic import (
    RADAU_A,
    MonolithicSettings,
    MonolithicSolver,
    SnapshotRows,
    _radau_polynomials,
    compiled_kernels,
)
from railcosim.reference.outputs import PROBE_GROUPS, OutputTable, write_results

pytest.importorskip("numba")

TOLERANCE = 1e-10
"""Compiled vs numpy, relative to each history's peak (measured 1.6e-12, see above)."""

SERIES = ("force", "compression", "rail_deflection", "irregularity", "rail_vz", "positions",
          "velocities", "accelerations", "x")


def _case(params, **changes) -> ReferenceCase:
    settings = dict(vehicle=x2000_parameters(2), track=params, stop_time=0.01,
                    output_interval=2e-4, first_wheel_position=5.9023,
                    surface=RailSurface.from_csv(default_profile_path()),
                    probes=ProbePoints(15, 9.75, 9.5))
    return ReferenceCase(**{**settings, **changes})


@pytest.fixture(scope="module")
def kernels():
    module = compiled_kernels()
    if module is None:
        pytest.skip("numba is installed but RAILCOSIM_NUMBA=0 or it failed to load")
    return module


def _worst_difference(arrays: dict, snapshots: list) -> dict[str, float]:
    """Largest difference of each compiled history from the numpy one / its peak."""
    worst = {}
    for key in SERIES:
        reference = np.array([getattr(s, key) for s in snapshots])
        worst[key] = float(np.max(np.abs(arrays[key] - reference)) /
                           max(float(np.max(np.abs(reference))), 1e-300))
    for g, group in enumerate(PROBE_GROUPS):
        reference = np.array([s.probes[group] for s in snapshots])
        for c in range(3):
            peak = float(np.max(np.abs(reference[:, c])))
            if peak > 0:
                worst[f"{group}[{c}]"] = float(np.max(np.abs(
                    arrays["probes"][:, g, c] - reference[:, c]))) / peak
    return worst


@pytest.mark.slow  # compiles the kernel on a cold numba cache (tens of seconds)
def test_compiled_run_equals_numpy_run(kernels, ci_track):
    """30-bay stiff CI track (702 modes), default irregularity, 0.01 s with outputs every
    0.2 ms (wheels cross rail nodes and knots: breakpoints): every output history of the
    compiled run within 1e-10 of its peak of the numpy path's, the same internal steps, the
    same output times, Newton iterations within 1 % (the last correction may fall on either
    side of the tolerance)."""
    _, params, _, model = ci_track("stiff")
    solver = MonolithicSolver(_case(params), model, MonolithicSettings(max_step=1e-4))
    arrays, stats, totals = solver.compiled_arrays(kernels)
    snapshots, numpy_stats, numpy_totals = solver.run_numpy()
    assert np.array_equal(arrays["time"], [s.time for s in snapshots])
    worst = _worst_difference(arrays, snapshots)
    assert max(worst.values()) <= TOLERANCE, worst
    assert totals["internal_steps"] == numpy_totals["internal_steps"]
    assert abs(totals["newton_iterations"] - numpy_totals["newton_iterations"]) <= \
        0.01 * numpy_totals["newton_iterations"]
    assert stats.shape == (len(numpy_stats), 2)
    assert np.all(stats[:, 1] <= 1.0)  # every step converged to the tolerance


@pytest.mark.slow
def test_compiled_train_equals_numpy_run(kernels, ci_track):
    """Two bogies (4 wheels: the general loops, not the two-wheel ones) 6 m apart on the
    30-bay rigid CI track, 0.004 s: within 1e-10 of each history's peak."""
    _, params, _, model = ci_track("rigid")
    bogie = build_model(x2000_parameters(2))
    train = compose_train((bogie, bogie), (0.0, -6.0)).parameters
    case = _case(params, vehicle=train, vehicle_names=("car1", "car2"), stop_time=0.004,
                 first_wheel_position=10.5023, probes=ProbePoints(9, 6.5, 6.2))
    solver = MonolithicSolver(case, model, MonolithicSettings(max_step=1e-4))
    arrays, _, totals = solver.compiled_arrays(kernels)
    snapshots, _, numpy_totals = solver.run_numpy()
    worst = _worst_difference(arrays, snapshots)
    assert max(worst.values()) <= TOLERANCE, worst
    assert totals["internal_steps"] == numpy_totals["internal_steps"]


@pytest.mark.slow
def test_solve_monolithic_result_equals_the_recorders(kernels, ci_track):
    """solve_monolithic's Result built from the compiled arrays (no output folder) is the
    Recorder's (write_results of the same snapshots and step statistics) bit for bit: names,
    times, values, every step field; the snapshots are the arrays' rows."""
    _, params, _, model = ci_track("stiff")
    case = _case(params, stop_time=0.002)
    run = solve_monolithic(case, MonolithicSettings(max_step=1e-4, kernel="compiled"),
                           model=model, write_mat=False)
    assert isinstance(run.snapshots, SnapshotRows)
    solver = MonolithicSolver(case, model, MonolithicSettings(max_step=1e-4))
    arrays, raw, _ = solver.compiled_arrays(kernels)
    recorded = write_results(OutputTable(case), SnapshotRows(arrays), solver._step_stats(raw),
                             None, False)
    assert run.result.names == recorded.names
    assert np.array_equal(run.result.time, recorded.time)
    assert np.array_equal(run.result.values, recorded.values)
    assert run.result.steps.keys() == recorded.steps.keys()
    for name, values in recorded.steps.items():
        assert run.result.steps[name].dtype == values.dtype, name
        assert np.array_equal(run.result.steps[name], values, equal_nan=True), name
    last = run.snapshots[-1]
    assert last.time == run.time[-1] and len(run.snapshots) == run.time.size
    assert np.array_equal(run["vehicle.contact[2].force"],
                          [s.force[1] for s in run.snapshots])


def test_numba_off_runs_the_numpy_path(monkeypatch, ci_track):
    """RAILCOSIM_NUMBA=0: no kernels, solve_monolithic runs MonolithicSolver.run_numpy (its
    results bit for bit; 30-bay stiff CI track, 1 ms)."""
    monkeypatch.setenv("RAILCOSIM_NUMBA", "0")
    assert compiled_kernels() is None
    _, params, _, model = ci_track("stiff")
    case = _case(params, stop_time=0.001)
    run = solve_monolithic(case, MonolithicSettings(max_step=1e-4, kernel="auto"),
                           model=model, write_mat=False)
    snapshots, _, _ = MonolithicSolver(case, model, MonolithicSettings(max_step=1e-4)
                                       ).run_numpy()
    assert isinstance(run.snapshots, list)
    assert np.array_equal(np.array([s.force for s in run.snapshots]),
                          np.array([s.force for s in snapshots]))
    assert np.array_equal(np.array([s.probes["sleeper"] for s in run.snapshots]),
                          np.array([s.probes["sleeper"] for s in snapshots]))


def test_cases_the_compiled_run_does_not_cover_take_the_numpy_path(ci_track):
    """A linearised Hertz law is not compiled: compiled_inputs() is None (run() then takes
    run_numpy) and compiled_arrays refuses with a message naming the numpy path."""
    _, params, _, model = ci_track("rigid")
    parameters = x2000_parameters(2)
    vehicle = build_model(parameters)
    case = _case(params, stop_time=0.001)
    solver = MonolithicSolver(case, model)
    solver.law = LinearisedHertzLaw(parameters.hertz_constant, parameters.static_wheel_load)
    assert vehicle.dof_count == solver.vehicle.dof_count
    assert solver.compiled_inputs() is None
    with pytest.raises(Exception, match="run_numpy"):
        solver.compiled_arrays(object())  # type: ignore[arg-type]


@pytest.mark.slow
def test_compiled_newton_failure_is_reported(kernels, ci_track):
    """One Newton iteration allowed: the compiled run raises SolverError naming the
    iteration limit and the step's time, as the numpy path does."""
    _, params, _, model = ci_track("rigid")
    solver = MonolithicSolver(_case(params, stop_time=0.001), model,
                              MonolithicSettings(max_step=1e-4, max_newton_iterations=1))
    with pytest.raises(SolverError, match=r"did not converge in 1 iterations.*t = 0\.0 s"):
        solver.compiled_arrays(kernels)
    with pytest.raises(SolverError, match="did not converge in 1 iterations"):
        solver.run_numpy()


def test_rational_stage_operator_is_the_radau_one():
    """(I - z A)^-1 A = (A + z N1 + z^2 det(A) I) / D(z) and (I - z A)^-1 1 =
    (1 + z s1 + z^2 s2) / D(z) with the constants of _radau_polynomials, for z = h lambda over
    the left half plane (|z| from 1e-6 to 1e5, damped and oscillating): within 1e-13 of a
    direct solve (measured 3.3e-15)."""
    _, a, a1, c2, d3, n1, s1, s2 = _radau_polynomials()
    assert np.array_equal(a, RADAU_A)
    rng = np.random.default_rng(15)
    magnitudes = np.logspace(-6, 5, 60)
    angles = rng.uniform(0.5 * math.pi, 1.5 * math.pi, magnitudes.size)
    worst = 0.0
    for z in np.concatenate([-magnitudes, magnitudes * np.exp(1j * angles),
                             1j * magnitudes - 1e-3 * magnitudes]):
        system = np.eye(3) - z * RADAU_A
        d = 1 - a1 * z + c2 * z * z - d3 * z ** 3
        operator = (RADAU_A + z * n1 + z * z * d3 * np.eye(3)) / d
        free = (1 + z * s1 + z * z * s2) / d
        expected = np.linalg.solve(system, RADAU_A)
        expected_free = np.linalg.solve(system, np.ones(3))
        worst = max(worst, np.abs(operator - expected).max() / np.abs(expected).max(),
                    np.abs(free - expected_free).max() / np.abs(expected_free).max())
    assert worst <= 1e-13, worst


def test_kernel_setting_is_checked_and_compiled_without_numba_is_an_error(monkeypatch,
                                                                           ci_track):
    with pytest.raises(ParameterError, match=r"MonolithicSettings.kernel = 'fast'"):
        MonolithicSettings(kernel="fast")
    monkeypatch.setenv("RAILCOSIM_REFERENCE_KERNEL", "quick")
    with pytest.raises(ParameterError, match=r"RAILCOSIM_REFERENCE_KERNEL = 'quick'"):
        MonolithicSettings().kernel_choice()
    monkeypatch.setenv("RAILCOSIM_REFERENCE_KERNEL", "numpy")
    assert MonolithicSettings().kernel_choice() == "numpy"
    assert MonolithicSettings(kernel="auto").kernel_choice() == "auto"
    monkeypatch.setenv("RAILCOSIM_NUMBA", "0")
    _, params, _, model = ci_track("stiff")
    solver = MonolithicSolver(_case(params, stop_time=0.001), model,
                              MonolithicSettings(kernel="compiled"))
    with pytest.raises(ParameterError, match="numba is not installed, RAILCOSIM_NUMBA=0"):
        solver.run()
    assert MonolithicSolver(_case(params, stop_time=0.001), model,
                            MonolithicSettings(kernel="auto")).kernels() is None
