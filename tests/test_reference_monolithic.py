"""Monolithic modal reference (railcosim.reference.monolithic): independent integrator,
convergence order with and without breakpoints, statics, vectorised rail interpolation."""

from __future__ import annotations

import numpy as np
import pytest
from railcosim_fmus.vehicle.model import build_model
from railcosim_fmus.vehicle.parameters import x2000_parameters
from scipy.integrate import solve_ivp

from railcosim.irregularity import default_profile_path
from railcosim.reference import ProbePoints, RailSurface, ReferenceCase, solve_monolithic
from railcosim.reference.coupling import ModalRail
from railcosim.reference.metrics import series_error
from railcosim.reference.monolithic import MonolithicSettings, MonolithicSolver

# slow: monolithic Radau runs of the CI case
pytestmark = pytest.mark.slow

SPEED = 200.0 / 3.6


@pytest.fixture(scope="module")
def rigid(ci_track):
    """The 30-bay CI track on a rigid base (ci_track('rigid')): (TrackParameters, model)."""
    _, params, _, model = ci_track("rigid")
    return params, model


def _case(params, **changes) -> ReferenceCase:
    """0.02 s from x = 5.9023 m at 200 km/h, default irregularity, outputs every 1 ms."""
    settings = dict(vehicle=x2000_parameters(2), track=params, stop_time=0.02,
                    output_interval=1e-3, first_wheel_position=5.9023,
                    surface=RailSurface.from_csv(default_profile_path()),
                    probes=ProbePoints(15, 9.75, 9.5))
    return ReferenceCase(**{**settings, **changes})


def test_vectorised_rail_rows_equal_the_modal_model(rigid):
    """The batched interpolation (railcosim_fmus.track_ground.rail, used by the track stepping and
    the
    monolithic solver) is ModalModel.rail_point/rail_row/residual_between/probe_residual_to
    (same element search and shape functions): equal to round-off (1e-12 relative)."""
    _, model = rigid
    rail = ModalRail(model)
    x = np.array([0.0, 0.1625, 3.3, 9.425, 9.50001, model.rail_x[-1]])
    loc = rail.locate(x)
    for derivative in (0, 1, 2):
        batched = rail.rows(loc, derivative)
        single = np.array([model.rail_row(model.rail_point(xi), derivative) for xi in x])
        assert np.allclose(batched, single, rtol=0, atol=1e-12 * np.abs(single).max())
    points = [model.rail_point(xi) for xi in x]
    expected = np.array([[model.residual_between(a, b) for b in points] for a in points])
    scale = np.abs(model.rail_residual).max()
    assert np.allclose(rail.residual(loc, loc), expected, rtol=0, atol=1e-12 * scale)
    expected_dx = np.array([[model.residual_between(a, b, derivative_b=1) for b in points]
                            for a in points])
    assert np.allclose(rail.residual(loc, loc, 0, 1), expected_dx, rtol=0,
                       atol=1e-12 * np.abs(expected_dx).max())
    for name in model.probe_residual:
        for derivative in (0, 1):
            expected_probe = np.array([model.probe_residual_to(name, 3, p, derivative)
                                       for p in points])
            assert np.allclose(rail.probe_residual(name, 3, loc, derivative), expected_probe,
                               rtol=0, atol=1e-12 * np.abs(expected_probe).max())


def test_radau_collocation_equals_scipy_radau(ci_track, track_cache_root):
    """Independent check of the integrator: scipy's Radau (adaptive, rtol 1e-10, finite-
    difference Jacobian) on the same DAE written as an ODE (contact forces eliminated by a
    Newton solve in every right-hand side, with ModalModel's own rail_row/residual_between),
    restarted at every breakpoint. 10-bay rigid track, 600 Hz cut-off (40 modes) to keep
    scipy's dense Jacobians cheap. Contact forces agree within 1e-8 of the static wheel load
    (measured 5e-10; both integrators are far below that, the rest is scipy's tolerance)."""
    from railcosim_fmus.track_ground.fmu_core import load_modal_model, model_parameters

    params, modal = model_parameters({"subsoil": "rigid", "bays": 10, "modal_cutoff": 600.0})
    model = load_modal_model(params, modal, track_cache_root / "modal")
    case = _case(params, modal=modal, stop_time=0.003, first_wheel_position=4.5023,
                 probes=ProbePoints(5, 3.0, 3.0))
    run = solve_monolithic(case, MonolithicSettings(max_step=1e-5), model=model,
                           write_mat=False)

    vehicle = build_model(case.vehicle)
    p = case.vehicle
    m, d, wheels = model.n_modes, vehicle.dof_count, vehicle.wheel_index

    def forces(t, q, positions):
        x = case.wheel_positions(t)
        points = [model.rail_point(float(xi)) for xi in x]
        rows = np.array([model.rail_row(point) for point in points])
        flex = np.array([[model.residual_between(a, b) for b in points] for a in points])
        free = positions[wheels] - ((rows * model.weight) @ q).real - case.surface.z(x)
        force = np.full(2, p.static_wheel_load)
        for _ in range(50):
            delta = free - flex @ force
            residual = force - p.hertz_constant * np.maximum(delta, 0.0) ** 1.5
            tangent = 1.5 * p.hertz_constant * np.sqrt(np.maximum(delta, 0.0))
            step = np.linalg.solve(np.eye(2) + tangent[:, None] * flex, residual)
            force = force - step
            if np.max(np.abs(step)) < 1e-9:
                break
        return force, rows

    def rhs(t, z):
        q = z[:m] + 1j * z[m:2 * m]
        positions, velocities = z[2 * m:2 * m + d], z[2 * m + d:]
        force, rows = forces(t, q, positions)
        dq = model.eigenvalues * q + rows.T @ force
        generalised = vehicle.constant_force - vehicle.stiffness @ positions - \
            vehicle.damping @ velocities
        generalised[wheels] -= force
        return np.concatenate([dq.real, dq.imag, velocities, generalised / vehicle.mass])

    solver = MonolithicSolver(case, model)
    start = solver.initial_state()
    z = np.concatenate([start.q.real, start.q.imag, start.y])
    scale = np.concatenate([np.full(2 * m, np.abs(start.q).max()), np.full(d, 1e-2),
                            np.full(d, 1e-1)])
    times = run.time[1:]
    found = {}
    t0 = case.start_time
    for t1 in [*solver.breakpoints(), case.stop_time]:
        sol = solve_ivp(rhs, (t0, t1), z, method="Radau", rtol=1e-10, atol=1e-12 * scale,
                        dense_output=True)
        for t in times[(times > t0) & (times <= t1 + 1e-15)]:
            found[float(t)] = sol.sol(t)
        z, t0 = sol.y[:, -1], t1
    for k, t in enumerate(times, start=1):
        zt = found[float(t)]
        expected, _ = forces(t, zt[:m] + 1j * zt[m:2 * m], zt[2 * m:2 * m + d])
        got = np.array([run["vehicle.contact[1].force"][k], run["vehicle.contact[2].force"][k]])
        assert np.max(np.abs(got - expected)) <= 1e-8 * p.static_wheel_load


@pytest.fixture(scope="module")
def step_study(rigid):
    """Monolithic runs of 0.01 s (rigid CI track, default irregularity, outputs every 0.5 ms:
    each wheel passes 3 rail nodes and 11 irregularity knots) at max_step 1e-4 ... 1.25e-5
    and a 3.125e-6 reference, with and without breakpoints."""
    params, model = rigid
    case = _case(params, stop_time=0.01, output_interval=5e-4)
    steps = (1e-4, 5e-5, 2.5e-5, 1.25e-5)
    out = {}
    for breakpoints in (True, False):
        runs = {h: solve_monolithic(case, MonolithicSettings(max_step=h, breakpoints=
                                                             breakpoints), model=model,
                                    write_mat=False) for h in (*steps, 3.125e-6)}
        out[breakpoints] = (steps, runs)
    return out


@pytest.mark.parametrize("name", ["vehicle.contact[1].force", "track.probe.rail_at_sleeper.z",
                                  "track.probe.sleeper.az"])
def test_monolithic_converges_at_fifth_order_with_breakpoints(step_study, name):
    """Radau IIA has order 5; with steps ending where a wheel passes a rail node or an
    irregularity knot the solution is smooth within each step and the order is kept. Fitted
    slope of log(error) vs log(h) over h = 5e-5 ... 1.25e-5 (measured 4.5-5.0) >= 4.3; the
    error at max_step 2.5e-5 (the default) is below 1e-5 of the peak (measured 1e-7 to 8e-6)."""
    steps, runs = step_study[True]
    reference = runs[3.125e-6]
    errors = np.array([series_error(runs[h], reference, name) for h in steps])
    assert np.all(np.diff(errors) < 0)
    slope = np.polyfit(np.log(steps[1:]), np.log(errors[1:]), 1)[0]
    assert slope >= 4.3
    assert errors[2] < 1e-5


def test_without_breakpoints_the_order_drops_to_two(step_study):
    """The kinks (rail-node slope jumps of the Timoshenko interpolation) limit a method that
    steps across them to second order: fitted slope of the contact-force error 1.5-2.5
    (measured 2.0), and at 2.5e-5 the error is at least 20 times the breakpoint run's."""
    steps, runs = step_study[False]
    name = "vehicle.contact[1].force"
    errors = np.array([series_error(runs[h], runs[3.125e-6], name) for h in steps])
    slope = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert 1.5 <= slope <= 2.5
    steps_bp, runs_bp = step_study[True]
    with_breakpoints = series_error(runs_bp[2.5e-5], runs_bp[3.125e-6], name)
    assert errors[2] >= 20 * with_breakpoints


def test_at_rest_the_static_state_stays(rigid):
    """Speed 0, smooth rail: the initial static equilibrium is a solution; every output stays
    at its initial value (forces at the static wheel load within 1e-9 relative, round-off)."""
    params, model = rigid
    case = _case(params, speed=0.0, surface=RailSurface(), stop_time=0.005)
    run = solve_monolithic(case, model=model, write_mat=False)
    load = case.vehicle.static_wheel_load
    for i in (1, 2):
        assert np.max(np.abs(run[f"vehicle.contact[{i}].force"] - load)) <= 1e-9 * load
    z = run["track.probe.rail_at_sleeper.z"]
    assert np.max(np.abs(z - z[0])) <= 1e-9 * abs(z[0])


def test_mean_contact_force_is_the_static_wheel_load(reference_study):
    """Vertical equilibrium on average: on a smooth rail at 200 km/h the mean contact force
    over the window equals the static wheel load P0/2 g (89.5 kN) within 0.2 % (measured
    below 0.05 %; sleeper passing at 85 Hz and the decaying start transient remain)."""
    from reference_support import LEAD_IN

    run = reference_study.monolithic("none")
    keep = run.time >= LEAD_IN
    load = x2000_parameters(2).static_wheel_load
    for i in (1, 2):
        mean = np.mean(run[f"vehicle.contact[{i}].force"][keep])
        assert abs(mean - load) <= 2e-3 * load
