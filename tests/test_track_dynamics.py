"""Moving-load time stepping of the modal track (railcosim_fmus.track_ground.dynamics, Eqs. 13-21),
checked against the unreduced finite-element model: statics by a direct sparse solve
(K u = N^T F) and harmonic steady states by the unreduced receptance."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.linalg as sla
from railcosim_fmus.track_ground.dynamics import MovingLoadTrack
from railcosim_fmus.track_ground.receptance import (
    modal_receptance,
    rail_load_vector,
    unreduced_receptance,
)

SLEEPER = 15  # probe sleeper of the CI track (fixture ci_track), in the middle of 30 bays


def direct_static(system, positions, forces) -> np.ndarray:
    """Free-dof static displacement of the unreduced model under rail forces."""
    load = sum(f * rail_load_vector(system, x) for x, f in zip(positions, forces, strict=True))
    return sla.spsolve(system.K.tocsc(), load)


@pytest.mark.parametrize("subsoil", ["stiff", "rigid"])
def test_static_state_equals_the_direct_sparse_solve(ci_track, subsoil):
    values, params, system, model = ci_track(subsoil)
    # two wheels 2.9 m apart, one of them inside a rail element (not on a node)
    x = np.array([params.sleeper_position(SLEEPER) + 0.1, params.sleeper_position(SLEEPER) - 2.8])
    force = np.array([89.5e3, 91.0e3])
    soil_x, soil_op = system.soil_surface()
    probes = {"sleeper": [SLEEPER - 1], "ballast_bottom": [SLEEPER - 1], "rail": [9.75, 3.0]}
    if soil_x.size:
        probes["soil_surface"] = [30]
    track = MovingLoadTrack(model, probes=probes)
    out = track.outputs(track.static_state(x, force))
    u = direct_static(system, x, force)
    expected = {
        "rail_z": [rail_load_vector(system, xi) @ u for xi in x],
        "sleeper": system.sleepers()[SLEEPER - 1] @ u,
        "ballast_bottom": system.ballast_bottom()[SLEEPER - 1] @ u,
        "rail": [rail_load_vector(system, xi) @ u for xi in (9.75, 3.0)],
    }
    # The static correction (residual flexibility K^-1 - Phi Omega^-2 Phi^T) makes the modal
    # statics exact; 1e-8 leaves room for the round-off of the eigen-solve and the LU.
    np.testing.assert_allclose(out.rail_z, expected["rail_z"], rtol=1e-8)
    for name in ("sleeper", "ballast_bottom", "rail"):
        np.testing.assert_allclose(out.probes[name]["z"], expected[name], rtol=1e-8,
                                   atol=1e-16, err_msg=name)
    if soil_x.size:
        np.testing.assert_allclose(out.probes["soil_surface"]["z"], soil_op[30] @ u, rtol=1e-8)
        assert out.probes["ballast_bottom"]["z"][0] > 0.0  # the soil takes part in it
    else:
        assert out.probes["ballast_bottom"]["z"][0] == 0.0  # rigid base
    # at rest nothing moves: velocities lambda q + g = 0 up to round-off (1e-12 m/s is ten
    # orders below the deflection rates of a passing wheel, ~1e-2 m/s)
    assert np.all(np.abs(out.rail_vz) < 1e-12)
    assert np.all(np.abs(out.probes["sleeper"]["v"]) < 1e-12)


def test_one_step_equals_ten_steps_for_a_linear_force_ramp(ci_track):
    # For loads linear in time within a step the modal update is exact, so splitting a step
    # into ten changes nothing but round-off (the step size limits only how well a linear
    # function follows the true load history).
    _, params, _, model = ci_track("stiff")
    track = MovingLoadTrack(model)
    x = np.array([params.sleeper_position(SLEEPER) + 0.2])
    start = track.static_state(x, np.array([50e3]))
    one, out_one = track.step(start, x, np.array([150e3]), 1e-3)
    state = start
    for k in range(1, 11):
        state, out_ten = track.step(state, x, np.array([50e3 + 10e3 * k]), 1e-4)
    scale = np.max(np.abs(one.q))
    assert np.max(np.abs(state.q - one.q)) <= 1e-11 * scale
    assert out_ten.rail_z[0] == pytest.approx(out_one.rail_z[0], rel=1e-11)
    # and the step did something: the deflection moved by a large part of the static change
    static_end = track.outputs(track.static_state(x, np.array([150e3]))).rail_z[0]
    assert track.outputs(start).rail_z[0] < out_one.rail_z[0] < 1.2 * static_end


def fitted_phasor(t: np.ndarray, y: np.ndarray, omega: float) -> complex:
    """Y with y(t) = Re(Y exp(i omega t)), by least squares over whole periods."""
    basis = np.column_stack([np.cos(omega * t), -np.sin(omega * t)])
    (re, im), *_ = np.linalg.lstsq(basis, y, rcond=None)
    return complex(re, im)


@pytest.mark.parametrize(("frequency", "step", "duration", "window_periods"),
                         [(50.0, 2e-4, 0.5, 2), (200.0, 1e-4, 0.15, 10),
                          (800.0, 2.5e-5, 0.1, 20)])
@pytest.mark.slow
def test_harmonic_steady_state_equals_the_unreduced_receptance(ci_track, frequency, step,
                                                               duration, window_periods):
    """A fixed force F sin(omega t) gives rail_z = |H| F sin(omega t + arg H) once the start
    transient has died out, H the unreduced receptance, within 1 % in amplitude and 0.01 rad
    (1 % of a radian) in phase.

    Model: the CI stiff track with the default modal settings (fixture ci_track). The modal
    receptance itself errs by 0.04 % at 50 Hz, 0.35 % at 200 Hz (the soil above its 100 Hz
    cut-off, carried by the shifted soil vectors) and 0.34 % at 800 Hz (the rail modes' 2 kHz
    cut-off) at this point, which this test checks first, so that what remains is the time
    integration.
    Error budget of the stepping: the force is linear between step ends, whose fundamental is
    the sinusoid's times sinc^2(omega h / 2) ~ 1 - (omega h)^2 / 12: 0.03 %, 0.13 %, 0.13 % for
    the three cases; the transient from the start (3-period ramp), measured < 0.2 % at the end
    of each run.
    """
    _, params, system, model = ci_track("stiff")
    x = params.sleeper_position(SLEEPER) + 0.1
    reference = unreduced_receptance(system, np.array([frequency]), x, x)[0]
    modal = modal_receptance(model, np.array([frequency]), x, x)[0]
    # the modal model's own error, part of the 1 % budget: measured 0.04 % at 50 Hz, 0.35 % at
    # 200 Hz, 0.34 % at 800 Hz
    assert abs(modal / reference - 1) < 5e-3

    omega = 2 * np.pi * frequency
    amplitude = 10e3
    track = MovingLoadTrack(model, probes={"rail": [x]})
    state = track.static_state(np.array([x]), np.array([0.0]))
    steps = round(duration / step)
    ramp_steps = round(3 / (frequency * step))
    z = np.empty(steps)
    v = np.empty(steps)
    for k in range(1, steps + 1):
        ramp = 0.5 * (1 - np.cos(np.pi * min(k / ramp_steps, 1.0)))
        force = amplitude * ramp * np.sin(omega * k * step)
        state, out = track.step(state, np.array([x]), np.array([force]), step)
        z[k - 1] = out.rail_z[0]
        v[k - 1] = out.probes["rail"]["v"][0]
    window = round(window_periods / (frequency * step))
    t = np.arange(steps - window + 1, steps + 1) * step
    # F sin(omega t) = Re(-i F exp(i omega t))
    measured = fitted_phasor(t, z[-window:], omega) / (-1j * amplitude)
    assert abs(abs(measured) / abs(reference) - 1) < 0.01
    assert abs(np.angle(measured / reference)) < 0.01
    # the probe velocity (modal part plus the static correction's dF/dt term) is i omega z
    velocity = fitted_phasor(t, v[-window:], omega) / (-1j * amplitude)
    assert abs(velocity / (1j * omega * measured) - 1) < 0.01


@pytest.mark.parametrize("lam", [-3 + 2000j, -0.5 + 10j, -5e4 + 0j, -1e6 + 3e5j, 1e-3j])
def test_step_coefficients_integrate_a_quadratic_load_exactly(lam):
    """q(h) = E q0 + c0 g(0) + c1 g(h) + c2 c for g(s) = a + b s + c s^2: the three load terms
    against the variation-of-constants integral int_0^h exp(lambda (h - s)) g(s) ds by adaptive
    quadrature (scipy quad, its own accuracy about 1e-12 relative), for slow, lightly damped,
    stiff real and stiff complex modes at h = 1e-4 s (|lambda h| from 1e-7 to 100: both the
    series and the closed form of the coefficients). Tolerance 1e-10: the closed form of the
    linear coefficients loses up to eps / |z|^2 ~ 1e-10 just above their series threshold
    |z| = 1e-3 (measured 7e-12 at lambda = -0.5 + 10i; the others 1e-15 or better)."""
    from railcosim_fmus.track_ground.modal import (
        exponential_step_coefficients,
        quadratic_step_coefficient,
    )
    from scipy.integrate import quad

    h, a, b, c = 1e-4, 2.0, -3e3, 5e7
    E, c0, c1 = exponential_step_coefficients(np.array([lam]), h)
    c2 = quadratic_step_coefficient(np.array([lam]), h)
    modal = (c0 * a + c1 * (a + b * h + c * h * h) + c2 * c)[0]
    kernel = lambda s, part: getattr(np.exp(lam * (h - s)) * (a + b * s + c * s * s), part)  # noqa: E731
    exact = complex(quad(kernel, 0, h, args=("real",), epsabs=0, epsrel=1e-13, limit=200)[0],
                    quad(kernel, 0, h, args=("imag",), epsabs=0, epsrel=1e-13, limit=200)[0])
    assert abs(modal - exact) <= 1e-10 * abs(exact)
