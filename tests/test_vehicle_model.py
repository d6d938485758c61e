"""Tests of the pure vehicle model (railcosim_fmus.vehicle): Hertz constant, statics, dynamics,
contact."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from railcosim_fmus.vehicle.contact import combined_modulus, hertz_constant, hertz_contact
from railcosim_fmus.vehicle.model import (
    IntegratorSettings,
    RailMotion,
    VehicleState,
    build_model,
    evaluate,
    static_equilibrium,
    step,
)
from railcosim_fmus.vehicle.parameters import (
    TABLE1_AXLE_LOAD,
    VehicleParameters,
    x2000_parameters,
)
from scipy import integrate, linalg, optimize

E_RAIL = 2.1e11
NU = 0.3


# --------------------------------------------------------------------------- helpers
def run(model, state, rail_z, rail_vz, step_size, steps):
    """Step ``steps`` times with a rail moving linearly in time; return states and forces."""
    rail_z = np.asarray(rail_z, dtype=float)
    rail_vz = np.asarray(rail_vz, dtype=float)
    positions, forces = [], []
    for k in range(steps):
        rail = RailMotion.uniform(rail_z + rail_vz * (k * step_size), rail_vz, step_size)
        state, outputs = step(model, state, rail, step_size)
        positions.append(state.positions)
        forces.append(outputs.contact_force)
    return state, np.array(positions), np.array(forces)


def response_poles(signal: np.ndarray, dt: float, order: int) -> np.ndarray:
    """Continuous-time poles of a sum of ``order`` damped exponentials sampled at ``dt``.

    Matrix-pencil method: the Hankel matrix of a noise-free sum of exponentials has rank
    ``order``; the shift between its leading right singular vectors has the eigenvalues
    exp(pole * dt). No log decrement, no peak picking, exact for an exact signal.
    """
    rows = signal.size // 2
    hankel = np.lib.stride_tricks.sliding_window_view(signal, signal.size - rows + 1)
    _, _, vh = np.linalg.svd(hankel, full_matrices=False)
    basis = vh[:order].T
    shift = np.linalg.pinv(basis[:-1]) @ basis[1:]
    return np.log(np.linalg.eigvals(shift).astype(complex)) / dt


def bogie_eigenvalues(p: VehicleParameters) -> np.ndarray:
    """Eigenvalues of the linearised bogie (n = 2), assembled by hand from Eq. 1.

    Written out independently of railcosim_fmus.vehicle.model: frame bounce z, pitch theta
    (front down),
    wheels z1 (front, at +a) and z2 (rear, at -a), suspension compressions
    e1 = z + a theta - z1, e2 = z - a theta - z2, contact springs k_H to a rigid rail.
    """
    a = p.wheelbase / 2
    k_s, c_s = p.primary_stiffness, p.primary_damping
    k_h = 1.5 * p.hertz_constant ** (2 / 3) * p.static_wheel_load ** (1 / 3)
    pattern = np.array(
        [
            [2.0, 0.0, -1.0, -1.0],
            [0.0, 2 * a * a, -a, a],
            [-1.0, -a, 1.0, 0.0],
            [-1.0, a, 0.0, 1.0],
        ]
    )
    mass = np.diag([p.frame_mass, p.frame_pitch_inertia, p.unsprung_mass, p.unsprung_mass])
    stiffness = k_s * pattern + np.diag([0.0, 0.0, k_h, k_h])
    damping = c_s * pattern
    zero, eye = np.zeros((4, 4)), np.eye(4)
    inverse = np.linalg.inv(mass)
    system = np.block([[zero, eye], [-inverse @ stiffness, -inverse @ damping]])
    return np.linalg.eigvals(system)


def free_response(p: VehicleParameters, dof: int, amplitude: float, dt: float, steps: int):
    """Frame response (dof 0 bounce, 1 pitch) to an initial frame offset on a rigid rail."""
    model = build_model(p)
    rest = static_equilibrium(model, np.zeros(p.wheelset_count))
    start = np.array(rest.positions)
    start[dof] += amplitude
    state = VehicleState(start, np.zeros_like(start))
    _, positions, _ = run(model, state, np.zeros(2), np.zeros(2), dt, steps)
    return positions[:, dof] - rest.positions[dof]


# ----------------------------------------------------------------------------- Hertz
def test_hertz_constant_reduces_to_circular_contact():
    # Equal curvatures: C_H = 4/3 E* sqrt(R) (Hertz point contact); the elliptic branch just
    # off the circle must join it continuously (relative step 1e-6 -> change ~1e-7).
    radius = 0.46
    circular = 4 / 3 * combined_modulus(E_RAIL, NU) * math.sqrt(radius)
    # The rolling curvature 1/(2R) equals the transverse one when the tread is straight and
    # the crown radius equals the wheel radius.
    assert hertz_constant(radius, radius, E_RAIL, NU) == pytest.approx(circular, rel=1e-12)
    near = hertz_constant(radius, radius * (1 + 1e-6), E_RAIL, NU)
    assert near == pytest.approx(circular, rel=1e-6)


def test_hertz_ellipse_reproduces_the_gap_by_boussinesq_integration():
    # Independent check of the elliptical solution: the surface displacement produced by the
    # Hertz pressure p0 sqrt(1 - x^2/a^2 - y^2/b^2), integrated with Boussinesq's kernel
    # 1/(pi E* r), must equal delta - A x^2 - B y^2 everywhere inside the ellipse.
    load = 89516.25
    wheel_radius, crown_radius = 0.55, 0.30
    contact = hertz_contact(load, wheel_radius, crown_radius, E_RAIL, NU)
    a, b, p0 = contact.semi_axis_rolling, contact.semi_axis_transverse, contact.peak_pressure
    assert 2 / 3 * math.pi * a * b * p0 == pytest.approx(load, rel=1e-12)
    e_star = combined_modulus(E_RAIL, NU)
    curvature_x, curvature_y = 0.5 / wheel_radius, 0.5 / crown_radius

    def displacement(x0: float, y0: float) -> float:
        def inner(phi: float) -> float:
            c, s = math.cos(phi), math.sin(phi)
            qa = c * c / a**2 + s * s / b**2
            qb = x0 * c / a**2 + y0 * s / b**2
            qc = x0 * x0 / a**2 + y0 * y0 / b**2 - 1.0
            reach = (-qb + math.sqrt(qb * qb - qa * qc)) / qa
            # 1 - ((x0 + r c)/a)^2 - ((y0 + r s)/b)^2 = qa (reach - r)(r - other_root)
            other = qc / (qa * reach)
            value, _ = integrate.quad(
                lambda r: math.sqrt(max(qa * (reach - r) * (r - other), 0.0)),
                0.0,
                reach,
                epsabs=0.0,
                epsrel=1e-11,
            )
            return value

        total, _ = integrate.quad(inner, 0.0, 2 * math.pi, epsabs=0.0, epsrel=1e-10, limit=200)
        return p0 * total / (math.pi * e_star)

    for x0, y0 in [(0.0, 0.0), (0.5 * a, 0.0), (0.0, 0.6 * b), (-0.3 * a, 0.4 * b)]:
        expected = contact.approach - curvature_x * x0**2 - curvature_y * y0**2
        # quadrature tolerance 1e-10; 1e-8 leaves room for the sqrt edge singularity
        assert displacement(x0, y0) == pytest.approx(expected, rel=1e-8)


def test_x2000_hertz_constant_and_linearised_stiffness():
    # Regression on the documented values (README, parameters.py): C_H for a 1.1 m wheel on a
    # UIC60 crown, 4 significant digits as quoted; k_lin = 1.5 C_H^(2/3) P^(1/3).
    p = VehicleParameters()
    assert p.hertz_constant == pytest.approx(9.880e10, rel=5e-4)
    assert p.linearised_contact_stiffness == pytest.approx(
        1.5 * p.hertz_constant ** (2 / 3) * p.static_wheel_load ** (1 / 3), rel=1e-12
    )
    assert p.linearised_contact_stiffness == pytest.approx(1.434e9, rel=5e-4)


# ------------------------------------------------------------------------ parameters
def test_table1_split_gives_the_static_wheel_load_of_the_paper():
    for n in (1, 2):
        p = x2000_parameters(n)
        # P0/2 g = 89.5 kN quoted with 3 digits in the brief
        assert p.static_wheel_load == pytest.approx(89.5e3, abs=50.0)
        assert p.static_wheel_load == 0.5 * TABLE1_AXLE_LOAD * p.gravity
        total = p.carbody_force + p.own_weight
        assert total == pytest.approx(n * p.static_wheel_load, rel=1e-14)
    assert x2000_parameters(1).frame_mass == 2225.0
    assert x2000_parameters(2).frame_mass == 4450.0


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"primary_stiffness": -1.0}, "primary_stiffness = -1.0"),
        ({"unsprung_mass": 0.0}, "unsprung_mass = 0.0"),
        ({"hertz_constant": math.nan}, "hertz_constant = nan"),
        ({"wheelset_count": 0}, "wheelset_count = 0"),
        ({"axle_load": 1000.0}, "axle_load = 1000.0"),
        ({"wheelbase": "2.9"}, "wheelbase = '2.9'"),
    ],
)
def test_invalid_parameters_name_the_field_and_value(changes, field):
    with pytest.raises(ValueError, match=field.replace("(", r"\(")):
        replace(VehicleParameters(), **changes)


# --------------------------------------------------------------------- static states
@pytest.mark.parametrize(
    ("wheelset_count", "rail_z"),
    [(1, [0.0]), (1, [2.0e-3]), (2, [0.0, 0.0]), (2, [1.0e-3, 1.4e-3])],
)
def test_static_equilibrium_on_a_rigid_rail(wheelset_count, rail_z):
    p = x2000_parameters(wheelset_count)
    model = build_model(p)
    rail_z = np.array(rail_z)
    state = static_equilibrium(model, rail_z)
    outputs = evaluate(model, state, rail_z)
    # Acceptance 1e-6; Newton converges to round-off, so 1e-9 is asserted.
    np.testing.assert_allclose(outputs.contact_force, 0.5 * 18250 * 9.81, rtol=1e-9)
    np.testing.assert_allclose(
        outputs.compression, (p.static_wheel_load / p.hertz_constant) ** (2 / 3), rtol=1e-9
    )
    # At rest: every acceleration vanishes to round-off of forces of order 1e5 N.
    assert np.max(np.abs(outputs.accelerations)) < 1e-9 * p.gravity
    if wheelset_count == 2:
        # Equal suspension forces: the frame follows the rails, theta = (z_front - z_rear) / L.
        pitch = (rail_z[0] - rail_z[1]) / p.wheelbase
        assert state.positions[1] == pytest.approx(pitch, rel=1e-9, abs=1e-15)
    # It stays at rest: 0.1 s of integration moves nothing by more than 1e-12 m.
    final, _, _ = run(model, state, rail_z, np.zeros_like(rail_z), 1e-3, 100)
    np.testing.assert_allclose(final.positions, state.positions, rtol=0, atol=1e-12)


# ----------------------------------------------------------------- free vibration
BOUNCE, PITCH = 0, 1


def _closest(values: np.ndarray, target: complex) -> complex:
    return complex(values[np.argmin(np.abs(values - target))])


def test_undamped_bounce_and_pitch_frequencies_match_the_linear_model():
    # c_s = 0 and linearised contact: the response is a sum of undamped modes. The frame
    # signal of a bounce (pitch) release holds the bounce (pitch) mode and the in-phase
    # (anti-phase) wheel hop mode: 4 exponentials. Tolerance 0.1 % is the acceptance; RK4
    # at h |lambda| <= 0.1 gives errors near 1e-7.
    p = replace(VehicleParameters(), primary_damping=0.0, linearised_contact=True)
    analytic = bogie_eigenvalues(p)
    dt = 1e-3
    for dof, target in ((BOUNCE, 2 * math.pi * 4.0), (PITCH, 2 * math.pi * 48.0)):
        expected = _closest(analytic[analytic.imag > 0], 1j * target)
        samples = 600 if dof == BOUNCE else 300  # >= 14 periods of the frame mode
        signal = free_response(p, dof, 1e-3, dt, samples)
        measured = _closest(response_poles(signal, dt, 4), expected)
        assert abs(measured.imag - expected.imag) < 1e-3 * expected.imag
        assert abs(measured.real) < 1e-3 * expected.imag  # undamped: no decay


def test_damped_bounce_and_overdamped_pitch_match_the_linear_model():
    # Table 1 damping: bounce is underdamped (zeta ~ 0.26); with J_b/2 = 67.5 kg m^2 the pitch
    # mode is overdamped (two real roots, slow one near -50 1/s). Both are measured as poles of
    # the free response and compared to the hand-assembled linear model within 0.1 %.
    p = replace(VehicleParameters(), linearised_contact=True)
    analytic = bogie_eigenvalues(p)
    dt = 1e-3
    bounce_expected = _closest(analytic, complex(-6.7, 24.6))
    bounce = _closest(response_poles(free_response(p, BOUNCE, 1e-3, dt, 600), dt, 4),
                      bounce_expected)
    assert abs(bounce.imag - bounce_expected.imag) < 1e-3 * abs(bounce_expected.imag)
    assert abs(bounce - bounce_expected) < 1e-3 * abs(bounce_expected)
    real_roots = analytic[np.abs(analytic.imag) < 1e-9].real
    pitch_expected = real_roots[np.argmin(np.abs(real_roots))]
    assert pitch_expected < 0.0 and len(real_roots) == 2  # overdamped pitch
    pitch = _closest(response_poles(free_response(p, PITCH, 1e-3, dt, 300), dt, 4),
                     pitch_expected)
    assert abs(pitch - pitch_expected) < 1e-3 * abs(pitch_expected)


# ------------------------------------------------------------------- integration
def test_result_does_not_depend_on_the_communication_step():
    # One 50 ms step (hundreds of internal substeps) and 500 steps of 0.1 ms, with the same
    # linear rail motion, differ only by RK4 truncation: below 1e-6 of the force change.
    p = VehicleParameters()
    model = build_model(p)
    rest = static_equilibrium(model, np.zeros(2))
    rail_vz = np.array([2e-2, -1e-2])
    one, outputs_one = step(model, rest, RailMotion.uniform(np.zeros(2), rail_vz, 0.05), 0.05)
    many, _, forces = run(model, rest, np.zeros(2), rail_vz, 1e-4, 500)
    force_change = np.max(np.abs(forces - p.static_wheel_load))
    assert force_change > 1e3  # the test excites the contact noticeably
    np.testing.assert_allclose(outputs_one.contact_force, forces[-1], rtol=0,
                               atol=1e-6 * force_change)
    motion = np.max(np.abs(many.positions - rest.positions))
    np.testing.assert_allclose(one.positions, many.positions, rtol=0, atol=1e-6 * motion)


def test_rail_motion_within_a_step_is_cubic_hermite():
    # The rail course inside a step is the cubic Hermite curve through the end values, so a
    # rail moving as a cubic in time is represented exactly: one 20 ms step equals 200 steps
    # of 0.1 ms fed with the same cubic's values, to RK4 truncation (1e-6 of the force swing).
    p = VehicleParameters()
    model = build_model(p)
    rest = static_equilibrium(model, np.zeros(2))
    duration = 0.02
    cubic = np.array([[4.0, -1.0], [-0.2, 0.3], [1e-2, 0.0]])  # t^3, t^2, t coefficients

    def rail(t: float) -> tuple[np.ndarray, np.ndarray]:
        position = cubic[0] * t**3 + cubic[1] * t**2 + cubic[2] * t
        velocity = 3 * cubic[0] * t**2 + 2 * cubic[1] * t + cubic[2]
        return position, velocity

    one, outputs_one = step(model, rest, RailMotion(*rail(0.0), *rail(duration)), duration)
    state, steps = rest, 200
    forces = []
    for k in range(steps):
        motion = RailMotion(*rail(k * duration / steps), *rail((k + 1) * duration / steps))
        state, outputs = step(model, state, motion, duration / steps)
        forces.append(outputs.contact_force)
    swing = np.max(np.abs(np.array(forces) - p.static_wheel_load))
    assert swing > 1e3
    np.testing.assert_allclose(outputs_one.contact_force, forces[-1], rtol=0, atol=1e-6 * swing)


def test_internal_integration_converges_with_fourth_order():
    # Wheel hop transient (contact stays closed, smooth right-hand side): the error of one
    # 20 ms step falls as h^4 with the substep bound. The error is measured on the wheel
    # states as |dz| + |dv|/omega_hop, which does not depend on where in its period the hop
    # oscillation ends; fitted slope within 4 +- 0.3.
    p = VehicleParameters()
    rest = static_equilibrium(build_model(p), np.zeros(2))
    velocities = np.zeros(4)
    velocities[2] = 0.02
    start = VehicleState(rest.positions, velocities)
    hop = math.sqrt((p.linearised_contact_stiffness + p.primary_stiffness) / p.unsprung_mass)

    def wheel_states(ratio: float) -> np.ndarray:
        model = build_model(p, IntegratorSettings(substep_ratio=ratio))
        state, _ = step(model, start, RailMotion.at_rest(np.zeros(2)), 0.02)
        return np.concatenate([state.positions[2:], state.velocities[2:] / hop])

    reference = wheel_states(0.0125)
    ratios = np.array([0.4, 0.2, 0.1])
    errors = np.array([np.sum(np.abs(wheel_states(r) - reference)) for r in ratios])
    slope = np.polyfit(np.log(ratios), np.log(errors), 1)[0]
    assert 3.7 < slope < 4.3


# ------------------------------------------------------------------ loss of contact
@pytest.mark.slow
def test_rail_dropping_away_loses_contact_and_the_wheel_lands_again():
    # One wheel under its sprung mass; the rail drops at 0.5 m/s for 5 ms (2.5 mm), faster
    # than the wheel (max. downward acceleration P/m_u ~ 87 m/s^2) can follow. The Hertz
    # contact has no damping, so after landing the wheel bounces a few times (~0.1 s) before
    # the suspension damping lets it settle.
    p = x2000_parameters(1)
    model = build_model(p)
    rest = static_equilibrium(model, np.zeros(1))
    dt, drop_speed, drop_steps = 1e-4, 0.5, 50

    def rail_after(k: int) -> tuple[np.ndarray, np.ndarray]:
        """Rail position and velocity at the end of step k (the drop ends at step 50)."""
        position = drop_speed * dt * min(k + 1, drop_steps)
        return np.array([position]), np.array([drop_speed if k + 1 < drop_steps else 0.0])

    state = rest
    previous = (np.zeros(1), np.zeros(1))
    forces, gaps, times, states = [], [], [], []
    for k in range(8000):
        end = rail_after(k)
        state, outputs = step(model, state, RailMotion(*previous, *end), dt)
        previous = end
        forces.append(outputs.contact_force[0])
        gaps.append(outputs.compression[0])
        times.append((k + 1) * dt)
        states.append(state)
    forces, gaps, times = np.array(forces), np.array(gaps), np.array(times)

    assert np.all(forces >= 0.0)  # never tensile
    airborne = gaps < 0.0
    assert np.all(forces[airborne] == 0.0)
    lift_index = int(np.argmax(airborne))
    lift_off = times[lift_index]
    landing_index = np.argmax(~airborne & (times > lift_off))
    landing = times[landing_index]
    # Contact is lost within 0.3 ms (static compression 94 um at 0.5 m/s takes 0.19 ms).
    assert lift_off <= 3e-4

    # Independent landing time: during the flight the system is linear (no contact), so the
    # wheel position follows from the matrix exponential of the free 2-DOF system started at
    # the lift-off state; landing is where it meets the rail (2.5 mm down by then).
    k_s, c_s = p.primary_stiffness, p.primary_damping
    m_f, m_u, g = p.frame_mass, p.unsprung_mass, p.gravity
    system = np.zeros((5, 5))
    system[0, 2] = system[1, 3] = 1.0
    system[2, :4] = [-k_s / m_f, k_s / m_f, -c_s / m_f, c_s / m_f]
    system[3, :4] = [k_s / m_u, -k_s / m_u, c_s / m_u, -c_s / m_u]
    system[2, 4] = g + p.carbody_force / m_f
    system[3, 4] = g

    lift_state = states[lift_index]
    start = np.array([*lift_state.positions, *lift_state.velocities, 1.0])

    def gap(t: float) -> float:
        wheel = (linalg.expm(system * (t - lift_off)) @ start)[1]
        rail = drop_speed * min(t, drop_steps * dt)
        return wheel - rail

    predicted = optimize.brentq(gap, lift_off + 1e-3, 0.05)
    # the simulated landing is the first output sample in contact after the flight
    assert predicted <= landing < predicted + dt + 1e-9
    assert forces[landing_index:].max() > p.static_wheel_load  # landing impact
    # ... and it settles on the lowered rail: static load within 0.2 % after 0.8 s (bounce
    # mode decay exp(-6.8 t): ~4e-3 of the ~10 kN frame force swing remains)
    assert forces[-1] == pytest.approx(p.static_wheel_load, rel=2e-3)

