"""Direct time integration of the unreduced track (railcosim_fmus.track_ground.direct),
checked against independent computations: statics by a sparse solve K u = N^T F, the
trapezoidal rule's steady state by the FE receptance at the bilinear (Tustin) warped
frequency, moving loads by a Newmark loop written here (and by the reference's run over a
hanging sleeper), the step compliance by finite differences of the steps, and the modal
model of the CI track (fixture ci_track)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.linalg as sla
from railcosim_fmus.track_ground import MeshParameters, ParameterError, TrackParameters, assemble
from railcosim_fmus.track_ground.direct import DirectSettings, DirectState, DirectTrack
from railcosim_fmus.track_ground.receptance import rail_load_vector, unreduced_receptance
from railcosim_fmus.track_ground.sections import HangingSleeper, parse_track_sections

from railcosim.reference.unreduced import RailLoads, moving_load_over_hanging_sleeper

BAYS = 16
SLEEPER = 8  # 1-based probe sleeper in the middle of the 16 bays
GAP = 0.3e-3


def _params(ground: str, sections: list | None = None) -> TrackParameters:
    from dataclasses import replace

    p = TrackParameters.paper(ground, mesh=MeshParameters(bays=BAYS))
    return replace(p, sections=parse_track_sections(sections)) if sections else p


@pytest.fixture(scope="module")
def stiff():
    """16 bays (10.4 m) on the paper's stiff ground (1,218 dofs)."""
    p = _params("stiff")
    return p, assemble(p)


@pytest.fixture(scope="module")
def hanging():
    """16 bays on a rigid base, sleeper 8 hanging 0.3 mm above its ballast, with the default
    (finite) contact stiffness."""
    kc = HangingSleeper(sleeper=SLEEPER, gap=GAP).contact_stiffness
    p = _params("rigid", [{"kind": "hanging_sleeper", "sleeper": SLEEPER, "gap": GAP,
                           "contact_stiffness": kc}])
    return p, assemble(p), kc


def test_dissipation_outside_its_range_is_refused_by_name():
    for bad in (-0.1, 1.5, float("nan"), "0.5", True):
        with pytest.raises(ParameterError, match=r"direct\.dissipation = .*\[0, 1\]"):
            DirectSettings(dissipation=bad)
    assert DirectSettings(dissipation=0).dissipation == 0


def test_scheme_is_one_of_the_named_integrators():
    from railcosim_fmus.common.schema import schema_fields

    for bad in ("euler", "Radau", "", 2, None):
        with pytest.raises(ParameterError,
                           match=r"direct\.scheme = .*: must be one of trapezoidal, radau"):
            DirectSettings(scheme=bad)
    (field,) = [f for f in schema_fields(DirectSettings, "direct") if f.name == "direct.scheme"]
    assert field.type == "String" and field.choices == ("trapezoidal", "radau")
    assert DirectSettings(0.8, "radau").scheme == "radau"


def test_static_state_equals_a_sparse_solve(stiff):
    p, system = stiff
    x = np.array([p.sleeper_position(SLEEPER) + 0.1, p.sleeper_position(SLEEPER) - 2.8])
    force = np.array([89.5e3, 91.0e3])
    soil_x, soil_op = system.soil_surface()
    track = DirectTrack(system, probes={"sleeper": [SLEEPER - 1], "ballast_bottom": [SLEEPER - 1],
                                        "soil_surface": [12], "rail": [5.0, 2.1]})
    np.testing.assert_array_equal(track.soil_surface_x, soil_x)
    out = track.outputs(track.static_state(x, force))
    load = sum(f * rail_load_vector(system, xi) for xi, f in zip(x, force, strict=True))
    u = sla.spsolve(system.K.tocsc(), load)
    # two LU solves of the same system: round-off, 1e-12
    np.testing.assert_allclose(out.rail_z, [rail_load_vector(system, xi) @ u for xi in x],
                               rtol=1e-12)
    expected = {"sleeper": system.sleepers()[SLEEPER - 1] @ u,
                "ballast_bottom": system.ballast_bottom()[SLEEPER - 1] @ u,
                "soil_surface": soil_op[12] @ u,
                "rail": [rail_load_vector(system, xi) @ u for xi in (5.0, 2.1)]}
    for name, value in expected.items():
        np.testing.assert_allclose(out.probes[name]["z"], value, rtol=1e-12, err_msg=name)
        assert np.all(out.probes[name]["v"] == 0) and np.all(out.probes[name]["a"] == 0)
    assert np.all(out.rail_vz == 0.0)


@pytest.mark.parametrize("frequency", [60.0, 900.0])
def test_trapezoidal_steady_state_is_the_receptance_at_the_warped_frequency(stiff, frequency):
    """Newmark's average acceleration rule maps s to (2/h) (z - 1) / (z + 1), z = exp(i w h):
    the discrete steady state of a load F cos(w t_n) at a fixed point is Re(U z^n) with
    (K + s C + s^2 M) U = N^T F, s = i (2/h) tan(w h / 2). Started exactly on it (u, u', u''
    = Re(U), Re(s U), Re(s^2 U)), the steps stay on it; its rail value is the FE receptance
    at the warped frequency. 1e-8 of the amplitude: round-off of 40 steps."""
    p, system = stiff
    h = 2e-4
    x = p.sleeper_position(SLEEPER) + 0.13
    omega = 2 * np.pi * frequency
    warped = 2 / h * np.tan(omega * h / 2)
    H = unreduced_receptance(system, np.array([warped / (2 * np.pi)]), x, x)[0]
    amplitude = 20e3
    load = amplitude * rail_load_vector(system, x)
    s = 1j * warped
    K, C, M = (A.tocsc() for A in (system.K, system.C, system.M))
    U = sla.spsolve((K + s * C + s * s * M).tocsc(), load.astype(complex))
    track = DirectTrack(system, settings=DirectSettings(dissipation=1.0, scheme="trapezoidal"))
    state = DirectState(u=U.real.copy(), v=(s * U).real, a=(s * s * U).real, x=np.array([x]),
                        force=np.array([amplitude]), speed=np.zeros(1)).freeze()
    z, vz = [], []
    for n in range(1, 41):
        state, out = track.step(state, np.array([x]), np.array([amplitude * np.cos(omega * n * h)]),
                                h)
        z.append(out.rail_z[0])
        vz.append(out.rail_vz[0])
    phase = np.exp(1j * omega * h * np.arange(1, 41))
    scale = abs(H) * amplitude
    np.testing.assert_allclose(z, (H * amplitude * phase).real, rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(vz, (s * H * amplitude * phase).real, rtol=0,
                               atol=1e-8 * scale * warped)
    # the warping is what makes it exact: at 900 Hz the receptance at the true frequency
    # differs by more than a per cent
    if frequency > 500:
        true = unreduced_receptance(system, np.array([frequency]), x, x)[0]
        assert abs(true / H - 1) > 1e-2


@pytest.mark.parametrize("rho", [0.8, 0.0])
def test_generalised_alpha_steady_state_equals_its_closed_form(stiff, rho):
    """The generalised-alpha recursion (Chung & Hulbert 1993; written
    here from the paper, not from direct.py) under F cos(w t_n) at a fixed point has the
    steady state (U, V, A) z^n, z = exp(i w h), with

        (z - 1) V = h ((1 - gamma) + gamma z) A,  (z - 1) U = h V + h^2 ((1/2 - beta) + beta z) A,
        ((1 - a_m) z + a_m) M A + ((1 - a_f) z + a_f) (C V + K U) = ((1 - a_f) z + a_f) N^T F.

    Started on it, the steps stay on it (1e-8 of the amplitude, round-off). And it is second
    order: at 60 Hz its rail value's error against the FE receptance falls 4-fold per halving
    of h (measured 1.08e-3, 2.71e-4 at h = 2e-4, 1e-4 s for rho = 0.8; 5.6e-3, 1.4e-3 for
    rho = 0; 1.03e-3, 2.6e-4 for the trapezoidal rho = 1)."""
    p, system = stiff
    frequency, amplitude = 60.0, 20e3
    x = p.sleeper_position(SLEEPER) + 0.13
    omega = 2 * np.pi * frequency
    a_m, a_f = (2 * rho - 1) / (rho + 1), rho / (rho + 1)
    gamma, beta = 0.5 - a_m + a_f, 0.25 * (1 - a_m + a_f) ** 2
    K, C, M = (A.tocsc() for A in (system.K, system.C, system.M))
    N = rail_load_vector(system, x)

    def steady_state(h):
        z = np.exp(1j * omega * h)
        v_per_a = h * ((1 - gamma) + gamma * z) / (z - 1)
        u_per_a = (h * v_per_a + h * h * ((0.5 - beta) + beta * z)) / (z - 1)
        weight_f, weight_m = (1 - a_f) * z + a_f, (1 - a_m) * z + a_m
        A = sla.spsolve((weight_m * M + weight_f * (v_per_a * C + u_per_a * K)).tocsc(),
                        weight_f * amplitude * N.astype(complex))
        return u_per_a * A, v_per_a * A, A, z

    h = 2e-4
    U, V, A, z = steady_state(h)
    track = DirectTrack(system, settings=DirectSettings(dissipation=rho, scheme="trapezoidal"))
    state = DirectState(u=U.real.copy(), v=V.real.copy(), a=A.real.copy(), x=np.array([x]),
                        force=np.array([amplitude]), speed=np.zeros(1)).freeze()
    got = []
    for n in range(1, 41):
        state, out = track.step(state, np.array([x]), np.array([amplitude * np.cos(omega * n * h)]),
                                h)
        got.append(out.rail_z[0])
    expected = ((N @ U) * z ** np.arange(1, 41)).real
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-8 * abs(N @ U))
    H = amplitude * unreduced_receptance(system, np.array([frequency]), x, x)[0]
    error = abs((N @ U) / H - 1)
    error_half = abs((N @ steady_state(h / 2)[0]) / H - 1)
    assert 3.6 < error / error_half < 4.4
    assert error < (2e-3 if rho > 0.5 else 1e-2)


# The 2-stage Radau IIA method (Hairer & Wanner 1996, Sect. IV.5), written here from its
# collocation form (stage values, real arithmetic), not from direct.py's eigen-decomposition
# of A^-1 with one complex stage.
RADAU_A = np.array([[5 / 12, -1 / 12], [3 / 4, 1 / 4]])
RADAU_C = np.array([1 / 3, 1.0])


def _receptance_at(system, N, s):
    """N (K + s C + s^2 M)^-1 N^T at a complex s (the FE receptance at s = i w)."""
    K, C, M = (A.tocsc() for A in (system.K, system.C, system.M))
    return N @ sla.spsolve((K + s * C + s * s * M).tocsc(), N.astype(complex))


def _radau_steady_state(system, N, omega, h, sampled=False):
    """The Radau step's discrete steady state under the load N^T cos(w t_n) (unit amplitude):
    (u, u', u'') = Re((U, V, A) z^n), z = exp(i w h). The stage values of the step from t_n
    (U_i z^n at t_n + c_i h) satisfy U_i = U + h (A V_s)_i, V_i = V + h (A W_s)_i,
    M W_i + C V_i + K U_i = phi_i N^T, and the end is the last stage (U_2 = z U, V_2 = z V).
    Hence V_s = D U_s, W_s = D V_s with D = A^-1 (I - 1 e_2^T / z) / h; with D = Q diag(lambda)
    Q^-1 the stages decouple into (K + lambda_k C + lambda_k^2 M) y_k = (Q^-1 phi)_k N^T,
    U_s = Q y. phi_1 = 2/3 + z/3: DirectTrack's first-stage force, linear between the step's
    end forces; ``sampled``: the load at t_n + h/3 itself (phi_1 = z^(1/3)). Returns U, V, A."""
    z = np.exp(1j * omega * h)
    D = np.linalg.inv(RADAU_A) @ (np.eye(2) - np.outer([1.0, 1.0], [0.0, 1.0]) / z) / h
    lam, Q = np.linalg.eig(D)
    phi = np.array([z ** (1 / 3) if sampled else 2 / 3 + z / 3, z])
    K, C, M = (A.tocsc() for A in (system.K, system.C, system.M))
    y = [sla.spsolve((K + s * C + s * s * M).tocsc(), w * N.astype(complex))
         for s, w in zip(lam, np.linalg.solve(Q, phi), strict=True)]
    U_s = Q @ np.array(y)
    V_s = D @ U_s
    return U_s[1] / z, V_s[1] / z, (D @ V_s)[1] / z


@pytest.mark.parametrize("frequency", [60.0, 900.0])
def test_radau_steady_state_equals_its_closed_form(stiff, frequency):
    """Started on the steady state of _radau_steady_state, the Radau steps stay on it (rail
    under the load, its rate, a sleeper's acceleration: 1e-8, round-off of 40 steps). Against
    the FE receptance at 60 Hz its error is second order (measured 4.5e-4, 1.2e-4 at h = 2e-4,
    1e-4 s; the trapezoidal rule 9.3e-4, 2.3e-4): the first stage's force is interpolated
    linearly between the step's ends, which is second order (its error, -(w h)^2 / 9 of the
    stage load, dominates at low frequencies); with the load sampled at t + h/3 the method's
    own third order shows (1.4e-5, 1.7e-6: 8-fold per halving)."""
    p, system = stiff
    h, amplitude = 2e-4, 20e3
    x = p.sleeper_position(SLEEPER) + 0.13
    omega = 2 * np.pi * frequency
    N = rail_load_vector(system, x)
    U, V, A = (amplitude * y for y in _radau_steady_state(system, N, omega, h))
    sleeper = system.sleepers()[SLEEPER - 1].toarray().ravel()
    track = DirectTrack(system, probes={"sleeper": [SLEEPER - 1]},
                        settings=DirectSettings(scheme="radau"))
    state = DirectState(u=U.real.copy(), v=V.real.copy(), a=A.real.copy(), x=np.array([x]),
                        force=np.array([amplitude]), speed=np.zeros(1)).freeze()
    got = []
    for n in range(1, 41):
        state, out = track.step(state, np.array([x]), np.array([amplitude * np.cos(omega * n * h)]),
                                h)
        got.append((out.rail_z[0], out.rail_vz[0], out.probes["sleeper"]["a"][0]))
    phase = np.exp(1j * omega * h * np.arange(1, 41))
    for got_k, value in zip(np.array(got).T, (N @ U, N @ V, sleeper @ A), strict=True):
        np.testing.assert_allclose(got_k, (value * phase).real, rtol=0, atol=1e-8 * abs(value))
    if frequency < 100:
        H = unreduced_receptance(system, np.array([frequency]), x, x)[0]
        for sampled, low, high, largest in ((False, 3.6, 4.4, 1.3e-4), (True, 7.2, 8.8, 2e-6)):
            error = [abs(N @ _radau_steady_state(system, N, omega, step, sampled)[0] / H - 1)
                     for step in (h, h / 2)]
            assert low < error[0] / error[1] < high, (sampled, error)
            assert error[1] < largest, (sampled, error)


def test_radau_is_far_more_accurate_than_the_trapezoidal_rule_near_pinned_pinned(stiff):
    """The point receptance at midspan near the rail's pinned-pinned resonance (peak at 907.5
    Hz on 16 bays), h = 1e-4 s: the largest relative error of the discrete steady state against
    the FE receptance over 890-925 Hz. The trapezoidal rule sees w at (2/h) tan(w h / 2) (2.7 %
    too high at 900 Hz), which moves the sharp peak: measured 8.9 (890 %); the Radau step sees
    it at lambda (+0.035 % in frequency, +0.24 % of critical damping at 900 Hz): 0.34. On
    850-1000 Hz with 2.5 Hz spacing the same (8.9, 0.34); at 5e-5 s 1.43 and 0.064."""
    p, system = stiff
    h = 1e-4
    x = p.sleeper_position(SLEEPER) + 0.325
    N = rail_load_vector(system, x)
    worst = {"trapezoidal": 0.0, "radau": 0.0}
    for frequency in np.arange(890.0, 925.1, 2.5):
        omega = 2 * np.pi * frequency
        exact = _receptance_at(system, N, 1j * omega)
        trapezoidal = _receptance_at(system, N, 2j / h * np.tan(omega * h / 2))
        radau = N @ _radau_steady_state(system, N, omega, h)[0]
        worst["trapezoidal"] = max(worst["trapezoidal"], abs(trapezoidal / exact - 1))
        worst["radau"] = max(worst["radau"], abs(radau / exact - 1))
    assert worst["radau"] < 0.45 and worst["trapezoidal"] > 4.0, worst
    assert worst["trapezoidal"] > 10 * worst["radau"], worst


def _radau_moving_load(system, x0, speed, forces, h, steps, read):
    """Radau IIA steps of a moving load from the statics, as one real block system per step
    for the stage accelerations W_i: with V_i = u' + h (A W)_i and U_i = u + h c_i u' +
    h^2 (A^2 W)_i, M W_i + C V_i + K U_i = N(x(t + c_i h))^T F_i, F_i linear between the
    step's end forces. Returns the values of the rows ``read`` (u) and of the end stage's
    accelerations W_2 after each step."""
    import scipy.sparse as sp

    K, C, M = (A.tocsc() for A in (system.K, system.C, system.M))
    A2 = RADAU_A @ RADAU_A
    block = sp.bmat([[(i == j) * M + h * RADAU_A[i, j] * C + h * h * A2[i, j] * K
                      for j in range(2)] for i in range(2)]).tocsc()
    lu = sla.splu(block)
    loads = RailLoads(system)
    u = sla.splu(K).solve(loads.vectors(np.array([x0]))[0] * forces(0))
    v = np.zeros_like(u)
    out = []
    for i in range(1, steps + 1):
        rhs = []
        for c in RADAU_C:
            load = loads.vectors(np.array([x0 + speed * h * (i - 1 + c)]))[0]
            force = (1 - c) * forces(i - 1) + c * forces(i)
            rhs.append(load * force - C @ v - K @ (u + h * c * v))
        W = lu.solve(np.concatenate(rhs)).reshape(2, -1)
        u, v = u + h * v + h * h * (A2[1] @ W), v + h * (RADAU_A[1] @ W)
        out.append(np.concatenate([read @ u, read @ W[1]]))
    return np.array(out), u, v


def test_radau_moving_load_equals_an_independent_radau_loop(stiff):
    p, system = stiff
    x0, speed, h, steps = 2.0, 200 / 3.6, 1e-4, 200  # 1.1 m: 7 rail elements

    def forces(i):
        return 85e3 + 5e3 * np.sin(0.05 * i)

    track = DirectTrack(system, probes={"sleeper": [SLEEPER - 1], "rail": [5.0]},
                        settings=DirectSettings(scheme="radau"))
    state = track.static_state(np.array([x0]), np.array([forces(0)]), speed=speed)
    got = []
    for i in range(1, steps + 1):
        state, out = track.step(state, np.array([x0 + speed * h * i]), np.array([forces(i)]), h)
        got.append([out.probes[g][k][0] for k in ("z", "a") for g in ("sleeper", "rail")])
    loads = RailLoads(system)
    read = np.vstack([system.sleepers()[SLEEPER - 1].toarray(), loads.vectors(np.array([5.0]))])
    expected, u, v = _radau_moving_load(system, x0, speed, forces, h, steps, read)
    got = np.array(got)
    # the same method in other arithmetic (one complex stage vs the real stage system)
    error = np.abs(got - expected).max(axis=0) / np.abs(expected).max(axis=0)
    assert np.all(error < 1e-10), error
    np.testing.assert_allclose(state.u, u, rtol=0, atol=1e-10 * np.abs(u).max())
    x_end = np.array([x0 + speed * h * steps])
    N, dN = loads.vectors(x_end)[0], loads.vectors(x_end, 1)[0]
    assert out.rail_vz[0] == pytest.approx(N @ v + speed * (dN @ u), rel=1e-9)
    assert track.factorisations == 1


def _moving_load_run(track, x0, speed, force, h, duration):
    """(rail under the load, first sleeper probe) after each step of a constant moving load
    from the statics."""
    state = track.static_state(np.array([x0]), np.array([force]), speed=speed)
    values = []
    for i in range(1, round(duration / h) + 1):
        state, out = track.step(state, np.array([x0 + speed * h * i]), np.array([force]), h)
        values.append((out.rail_z[0], out.probes["sleeper"]["z"][0]))
    return np.array(values)


def test_radau_converges_faster_than_the_trapezoidal_rule_on_a_moving_load(stiff):
    """A constant 80 kN at 200 km/h for 0.012 s over sleeper 8 of the 16-bay stiff track,
    against the trapezoidal rule at 5e-6 s (its own error there ~1e-7 of the peak on the
    sleeper). Max error / peak of the sleeper displacement, measured: Radau 8.9e-6, 1.4e-6,
    2.7e-7 at h = 2e-4, 1e-4, 5e-5 s (5.2-6.4-fold per halving: order 2.4-2.7, between 2 --
    the Timoshenko load vector's slope jumps as the load crosses a rail node -- and the
    method's 3), trapezoidal 9.0e-5, 2.4e-5, 6.1e-6 (order 2); rail under the load Radau 9.9e-5,
    trapezoidal 3.3e-4 at 1e-4 s."""
    p, system = stiff
    speed, force, duration = 200 / 3.6, 8e4, 0.012
    x0 = p.sleeper_position(SLEEPER) - speed * duration / 2

    def run(scheme, h):
        track = DirectTrack(system, {"sleeper": [SLEEPER - 1]}, DirectSettings(scheme=scheme))
        return _moving_load_run(track, x0, speed, force, h, duration)

    h_ref = 5e-6
    reference = run("trapezoidal", h_ref)

    def error(scheme, h):
        every = round(h / h_ref)
        same = reference[every - 1::every]
        return np.abs(run(scheme, h) - same).max(axis=0) / np.abs(reference).max(axis=0)

    radau = np.array([error("radau", h) for h in (2e-4, 1e-4, 5e-5)])
    trapezoidal = error("trapezoidal", 1e-4)
    ratios = radau[:-1, 1] / radau[1:, 1]
    assert np.all(ratios > 4.5), radau
    assert radau[1, 1] < 0.1 * trapezoidal[1] and radau[1, 0] < 0.5 * trapezoidal[0], \
        (radau, trapezoidal)


def _newmark_moving_load(system, x0, speed, force, h, steps, read):
    """The average-acceleration Newmark loop of railcosim.reference.unreduced written out:
    K_eff u+ = N(x+)^T F + M (4/h^2 u + 4/h u' + u'') + C (2/h u + u'), from the statics.
    ``read``: (P_out, n) rows; returns their values after each step."""
    K, C, M = (A.tocsc() for A in (system.K, system.C, system.M))
    lu = sla.splu((K + (2 / h) * C + (4 / h**2) * M).tocsc())
    loads = RailLoads(system)
    u = sla.splu(K).solve(loads.vectors(np.array([x0]))[0] * force)
    v = np.zeros_like(u)
    a = np.zeros_like(u)
    out = []
    for i in range(1, steps + 1):
        f = loads.vectors(np.array([x0 + speed * h * i]))[0] * force
        u_new = lu.solve(f + M @ ((4 / h**2) * u + (4 / h) * v + a) + C @ ((2 / h) * u + v))
        a = (4 / h**2) * (u_new - u) - (4 / h) * v - a
        v = (2 / h) * (u_new - u) - v
        u = u_new
        out.append(read @ u)
    return np.array(out)


def test_moving_load_equals_an_independent_newmark_loop(stiff):
    p, system = stiff
    x0, speed, force, h, steps = 2.0, 200 / 3.6, 85e3, 1e-4, 300  # 1.67 m of travel
    probes = {"sleeper": [SLEEPER - 1], "rail": [5.0]}
    track = DirectTrack(system, probes=probes,
                        settings=DirectSettings(dissipation=1.0, scheme="trapezoidal"))
    state = track.static_state(np.array([x0]), np.array([force]), speed=speed)
    got = []
    for i in range(1, steps + 1):
        state, out = track.step(state, np.array([x0 + speed * h * i]), np.array([force]), h)
        got.append([out.probes["sleeper"]["z"][0], out.probes["rail"]["z"][0]])
    loads = RailLoads(system)
    read = np.vstack([system.sleepers()[SLEEPER - 1].toarray(), loads.vectors(np.array([5.0]))])
    expected = _newmark_moving_load(system, x0, speed, force, h, steps, read)
    got = np.array(got)
    # the same arithmetic in another order: round-off, 1e-10 of the largest value
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-10 * np.abs(expected).max())
    # and under the load: N(x) u, N(x) u' + v N'(x) u
    x_end = np.array([x0 + speed * h * steps])
    N, dN = loads.vectors(x_end)[0], loads.vectors(x_end, 1)[0]
    assert out.rail_z[0] == pytest.approx(N @ state.u, rel=1e-13)
    assert out.rail_vz[0] == pytest.approx(N @ state.v + speed * (dN @ state.u), rel=1e-12)
    assert track.factorisations == 1


def test_hanging_sleeper_equals_the_reference_newmark_run(hanging):
    """The reference's Newmark run over a hanging sleeper (one support, solved at every step
    end on r K_eff^-1 r^T): the same numbers to round-off."""
    p, system, kc = hanging
    xk = p.sleeper_position(SLEEPER)
    speed, force, h, x0, steps = 200 / 3.6, 8e4, 2e-4, 3.9, 170
    track = DirectTrack(system, probes={"rail": [xk]}, settings=DirectSettings(1.0, "trapezoidal"))
    state = track.static_state(np.array([x0]), np.array([force]))
    z, F, closure = [], [], []
    for i in range(1, steps + 1):
        state, out = track.step(state, np.array([x0 + speed * h * i]), np.array([force]), h)
        z.append(out.probes["rail"]["z"][0])
        F.append(state.support_force[0])
        closure.append(out.probes["support"]["z"][0])
    ref_z, ref_F = moving_load_over_hanging_sleeper(system, x0, speed, force, h, steps, xk,
                                                    GAP, 1.0 / kc)
    np.testing.assert_allclose(z, ref_z, rtol=0, atol=1e-10 * np.abs(ref_z).max())
    np.testing.assert_allclose(F, ref_F, rtol=0, atol=1e-9 * ref_F.max())
    F, closure = np.array(F), np.array(closure)
    assert F[0] == 0.0 and F.max() > 2e4  # open at the start, closed under the wheel
    # complementarity: open supports are within the gap, closed ones at gap + F / k_c
    closed = F > 0
    assert np.all(closure[~closed] <= GAP * (1 + 1e-9))
    np.testing.assert_allclose(closure[closed], GAP + F[closed] / kc, rtol=1e-9)


def test_radau_over_a_hanging_sleeper_keeps_complementarity_and_beats_the_trapezoidal_rule(
        hanging):
    """The Radau step with the supports' LCP on its closure compliance (support force linear
    over the step, complementarity at the step end), 80 kN at 200 km/h over the hanging
    sleeper, 0.034 s: against the reference's trapezoidal run at h = 2.5e-5 s, the rail over
    the sleeper and the support force at h = 2e-4 s. Measured (max error / peak): Radau
    5.3e-4, 3.0e-2; trapezoidal (the reference's run at 2e-4 s) 1.05e-3, 5.9e-2. Against a
    2.5e-6 s reference the same (5.1e-4, 3.1e-2; 1.1e-3, 6.0e-2); halving h gives 2.1e-4,
    8.0e-3 (Radau) and 5.0e-4, 1.6e-2 (trapezoidal): the contact's kinks keep both near
    second order."""
    p, system, kc = hanging
    xk = p.sleeper_position(SLEEPER)
    speed, force, x0, duration, h, h_ref = 200 / 3.6, 8e4, 3.9, 0.034, 2e-4, 2.5e-5
    track = DirectTrack(system, probes={"rail": [xk]}, settings=DirectSettings(scheme="radau"))
    state = track.static_state(np.array([x0]), np.array([force]))
    z, F, closure = [], [], []
    for i in range(1, round(duration / h) + 1):
        state, out = track.step(state, np.array([x0 + speed * h * i]), np.array([force]), h)
        z.append(out.probes["rail"]["z"][0])
        F.append(state.support_force[0])
        closure.append(out.probes["support"]["z"][0])
    z, F, closure = np.array(z), np.array(F), np.array(closure)
    closed = F > 0
    assert F[0] == 0.0 and F.max() > 2e4
    assert np.all(closure[~closed] <= GAP * (1 + 1e-9))
    np.testing.assert_allclose(closure[closed], GAP + F[closed] / kc, rtol=1e-9)
    fine_z, fine_F = moving_load_over_hanging_sleeper(system, x0, speed, force, h_ref,
                                                      round(duration / h_ref), xk, GAP, 1.0 / kc)
    every = round(h / h_ref)
    fine_z, fine_F = fine_z[every - 1::every], fine_F[every - 1::every]
    trap_z, trap_F = moving_load_over_hanging_sleeper(system, x0, speed, force, h, z.size, xk,
                                                      GAP, 1.0 / kc)
    errors = {name: (np.abs(got - fine).max() / np.abs(fine).max(),
                     np.abs(trap - fine).max() / np.abs(fine).max())
              for name, got, trap, fine in (("rail", z, trap_z, fine_z),
                                            ("support", F, trap_F, fine_F))}
    for radau, trapezoidal in errors.values():
        assert radau < 0.6 * trapezoidal, errors


def test_hanging_sleeper_statics_equal_the_reference_lcp(hanging):
    from railcosim.reference.unreduced import static_rail_deflection

    p, system, _ = hanging
    track = DirectTrack(system, probes={"rail": [5.0]})
    rng = np.random.default_rng(14)
    for _ in range(10):
        x = rng.uniform(0.5, p.track_length - 0.5, 2)
        f = rng.uniform(-2e4, 1.5e5, 2)
        state = track.static_state(x, f)
        ref = static_rail_deflection(system, x, f, np.array([5.0]))
        assert state.support_force == pytest.approx(ref.support_force, rel=1e-9, abs=1e-6)
        assert track.outputs(state).probes["rail"]["z"][0] == pytest.approx(ref.rail[0],
                                                                            rel=1e-9)


def _run(track, x0, speed, forces, h, steps):
    state = track.static_state(x0, forces(0), speed=speed)
    for i in range(1, steps + 1):
        state, _ = track.step(state, x0 + speed * h * i, forces(i), h)
    return state


SCHEMES = {"trapezoidal": DirectSettings(1.0, "trapezoidal"),
           "alpha-0.8": DirectSettings(0.8, "trapezoidal"), "radau": DirectSettings(scheme="radau")}


@pytest.mark.parametrize("scheme", list(SCHEMES))
@pytest.mark.parametrize("case", ["stiff", "hanging"])
def test_compliance_equals_finite_differences_of_the_step(stiff, hanging, scheme, case):
    p, system = stiff if case == "stiff" else hanging[:2]
    track = DirectTrack(system, settings=SCHEMES[scheme])
    x0 = np.array([4.0, 6.5]) if case == "stiff" else np.array([p.sleeper_position(SLEEPER) - 0.4,
                                                               6.9])
    speed = np.array([50.0, 50.0])
    h = 1e-4

    def forces(i):
        return np.array([8e4 + 2e3 * np.sin(0.3 * i), 9e4])

    state = _run(track, x0, speed, forces, h, 20)
    x_end = state.x + speed * h
    base_force = np.array([8.3e4, 9.1e4])
    new, base = track.step(state, x_end, base_force, h)
    if case == "hanging":
        assert new.support_force[0] > 0  # the compliance with the support closed
    d_z, d_vz = track.compliance(new.x, new.speed, h, h)
    delta = 10.0  # N: the outputs are affine in F (within one active set)
    for j in range(2):
        bumped = base_force.copy()
        bumped[j] += delta
        _, out = track.step(state, x_end, bumped, h)
        np.testing.assert_allclose((out.rail_z - base.rail_z) / delta, d_z[:, j], rtol=1e-7,
                                   atol=1e-8 * np.abs(d_z).max())
        np.testing.assert_allclose((out.rail_vz - base.rail_vz) / delta, d_vz[:, j], rtol=1e-7,
                                   atol=1e-8 * np.abs(d_vz).max())
    # a wheel's own compliance is positive and larger than the other's
    assert d_z[0, 0] > abs(d_z[0, 1]) and d_z[1, 1] > abs(d_z[1, 0])


@pytest.mark.parametrize("scheme", ["alpha-0.9", "radau"])
def test_states_are_frozen_and_repeated_passes_identical(stiff, scheme):
    p, system = stiff
    probes = {"sleeper": [SLEEPER - 1], "rail": [5.0]}
    settings = DirectSettings(0.9, "trapezoidal") if scheme == "alpha-0.9" else \
        DirectSettings(scheme="radau")
    track = DirectTrack(system, probes=probes, settings=settings)
    x0, speed, h = np.array([3.0, 5.5]), np.array([40.0, 40.0]), 1e-4
    state = _run(track, x0, speed, lambda i: np.array([8e4, 9e4]), h, 5)
    assert state.frozen
    with pytest.raises(ValueError):
        state.u[0] = 1.0
    x_end = state.x + speed * h
    solves = track.solves
    first, out1 = track.step(state, x_end, np.array([8.1e4, 9.2e4]), h)
    # the first pass: one solve of the free response (plus one batch of new unit columns
    # if a wheel entered a rail element)
    assert solves + 1 <= track.solves <= solves + 2
    solves = track.solves
    other, _ = track.step(state, x_end, np.array([7e4, 9.9e4]), h)
    again, out2 = track.step(state, x_end, np.array([8.1e4, 9.2e4]), h)
    # a repeated pass solves nothing: the free response and the columns are reused
    assert track.solves == solves
    for name in ("u", "v", "a", "x", "force", "speed"):
        assert np.array_equal(getattr(first, name), getattr(again, name)), name
    assert np.array_equal(out1.rail_z, out2.rail_z) and np.array_equal(out1.rail_vz,
                                                                       out2.rail_vz)
    assert not out1.probes_computed  # lazy: computed on first read
    assert np.array_equal(out1.probes["sleeper"]["a"], out2.probes["sleeper"]["a"])
    assert not np.array_equal(first.u, other.u)
    # copy: independent and writeable; stepping from a copy gives the same numbers
    copy = state.copy()
    assert not copy.frozen
    copy.u[0] += 0.0
    from_copy, out3 = track.step(copy.freeze(), x_end, np.array([8.1e4, 9.2e4]), h)
    np.testing.assert_array_equal(from_copy.u, first.u)
    copy2 = state.copy()
    copy2.u[:] = 0.0
    assert not np.array_equal(state.u, copy2.u)
    # reuse off: everything recomputed, the same numbers to round-off
    fresh = DirectTrack(system, probes=probes, settings=settings, reuse=False)
    _, out4 = fresh.step(state, x_end, np.array([8.1e4, 9.2e4]), h)
    assert out4.probes_computed
    np.testing.assert_allclose(out4.rail_z, out1.rail_z, rtol=1e-12)
    np.testing.assert_allclose(out4.probes["sleeper"]["a"], out1.probes["sleeper"]["a"],
                               rtol=1e-9)


def test_bad_inputs_are_refused_by_name(stiff):
    p, system = stiff
    track = DirectTrack(system)
    state = track.static_state(np.array([2.0]), np.array([8e4]))
    with pytest.raises(ValueError, match=r"contact\[1\]\.x = 99.0 m is outside"):
        track.step(state, np.array([99.0]), np.array([8e4]), 1e-4)
    with pytest.raises(ValueError, match="step size h = 0"):
        track.step(state, np.array([2.0]), np.array([8e4]), 0.0)
    with pytest.raises(ValueError, match="finite"):
        track.step(state, np.array([2.0]), np.array([np.nan]), 1e-4)
    with pytest.raises(ValueError, match="probe 'sleeper' index out of range"):
        DirectTrack(system, probes={"sleeper": [BAYS]})
    with pytest.raises(ValueError, match="probe group 'wheel'"):
        DirectTrack(system, probes={"wheel": [0]})


def test_moving_load_agrees_with_the_modal_model_and_converges_to_it(ci_track):
    """A constant 80 kN load at 200 km/h over 0.05 s (2.8 m, centred on sleeper 15) on the
    30-bay CI stiff track: the direct integration of the FE model against the modal model
    (MovingLoadTrack, default modal settings, stepped at 5e-5 s: its own step error is 3e-5
    of the peak against 1e-5 s), with the default scheme (radau). Measured (max difference
    over the run / peak): rail deflection under the load 4.4e-4, 3.2e-4, 2.5e-4 at h = 4e-4,
    2e-4, 1e-4 s, sleeper displacement 6.6e-5, 5.0e-5, 4.7e-5 (the modal model's own reduction
    error is the floor); the trapezoidal rule: rail 9.9e-4, 5.4e-4, 3.6e-4, sleeper 2.8e-4,
    7.7e-5, 5.2e-5. Asserted: within 6e-4 and 1.5e-4 at 1e-4 s, and falling as h falls."""
    from railcosim_fmus.track_ground.dynamics import MovingLoadTrack

    _, params, system, model = ci_track("stiff")
    probes = {"sleeper": [14], "rail": [9.75]}
    speed, force, duration = 200 / 3.6, 8e4, 0.05
    x0 = params.sleeper_position(15) - speed * duration / 2

    def run(track, h):
        return _moving_load_run(track, x0, speed, force, h, duration)

    h_modal = 5e-5
    modal = run(MovingLoadTrack(model, probes), h_modal)
    errors = []
    for h in (4e-4, 2e-4, 1e-4):
        direct = run(DirectTrack(system, probes), h)
        every = round(h / h_modal)
        same_times = modal[every - 1::every]
        errors.append(np.abs(direct - same_times).max(axis=0) / np.abs(modal).max(axis=0))
    rail, sleeper = np.array(errors).T
    assert rail[-1] < 6e-4 and sleeper[-1] < 1.5e-4, errors
    assert rail[0] > rail[1] > rail[2] and sleeper[0] > sleeper[1] > sleeper[2], errors


@pytest.mark.parametrize(("scheme", "room"), [("trapezoidal", 16), ("radau", 20)])
def test_evicted_unit_columns_are_solved_again_with_the_same_numbers(stiff, monkeypatch, scheme,
                                                                      room):
    """Two wheels run 1.1 m (7 rail elements each) with room for twice one step's columns only
    (trapezoidal: 2 x 8 rail dofs; radau: 2 x 10, a wheel's first-stage position x(t + h/3)
    may lie in the element before its end's): the kept columns stay within that bound and the
    run equals one that recomputes everything (reuse off) to round-off."""
    import railcosim_fmus.track_ground.direct as direct

    monkeypatch.setattr(direct, "_MIN_COLUMNS", 4)
    p, system = stiff
    x0, speed, h = np.array([3.0, 5.5]), np.array([55.0, 55.0]), 1e-4

    def forces(i):
        return np.array([8e4 + 5e3 * np.sin(0.05 * i), 9e4])

    settings = DirectSettings(scheme=scheme)
    kept = DirectTrack(system, probes={"sleeper": [SLEEPER - 1]}, settings=settings)
    fresh = DirectTrack(system, probes={"sleeper": [SLEEPER - 1]}, settings=settings,
                        reuse=False)
    a, b = _run(kept, x0, speed, forces, h, 200), _run(fresh, x0, speed, forces, h, 200)
    (operator,) = kept._operators.values()
    assert operator.capacity == room and len(operator.columns) <= room
    np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-12 * np.abs(b.u).max())
    np.testing.assert_allclose(a.a, b.a, rtol=0, atol=1e-9 * np.abs(b.a).max())


def test_coupled_to_a_bogie_by_its_compliance_equals_the_unreduced_reference(stiff):
    """The coupled step a master's Newton update makes, written with DirectTrack: the rail
    under the wheels with zero end forces (the free response) and the step compliance give
    the compression affine in the forces, the Hertz law is solved on it (the reference's
    vehicle Newmark and contact solver), and the step is taken with those forces. This must
    be the unreduced reference's monolithic step (railcosim.reference.unreduced.UnreducedSolver,
    the same Newmark on the same FE model): X2000 bogie at 200 km/h over the default
    irregularity, 150 steps of 1e-4 s on the 16-bay stiff track. Forces and rail deflections
    agree to 1e-9 relative (the contact Newton's tolerance is 1e-6 N on 90 kN; measured
    8e-8 N and 4e-16 m, 1e-12 relative)."""
    from railcosim_fmus.vehicle.contact import contact_compression, solve_contact_forces
    from railcosim_fmus.vehicle.parameters import x2000_parameters

    from railcosim.irregularity import default_profile_path
    from railcosim.reference import ProbePoints, RailSurface, ReferenceCase
    from railcosim.reference.unreduced import UnreducedSettings, UnreducedSolver

    p, system = stiff
    h = 1e-4
    case = ReferenceCase(vehicle=x2000_parameters(2), track=p, stop_time=0.015,
                         output_interval=1e-3, first_wheel_position=6.5,
                         surface=RailSurface.from_csv(default_profile_path()),
                         probes=ProbePoints(SLEEPER, 5.0, 5.0))
    solver = UnreducedSolver(case, system, UnreducedSettings(step=h))
    reference = solver.initial_state()
    track = DirectTrack(system, settings=DirectSettings(dissipation=1.0, scheme="trapezoidal"))
    state = track.static_state(case.wheel_positions(0.0), reference.force, speed=case.speed)
    q, qv, qa, force = reference.q, reference.qv, reference.qa, reference.force
    vm, law = solver.vehicle, case.vehicle.contact_law
    c0, c1 = 4.0 / h**2, 2.0 / h
    worst_force = worst_rail = 0.0
    forces = []
    for k in range(1, 151):
        reference, _, _ = solver.step(reference, h, k * h)
        x = case.wheel_positions(k * h)
        _, free = track.step(state, x, np.zeros_like(force), h)
        d_z, _ = track.compliance(x, (x - state.x) / h, h, state.previous_step)
        q_free = solver._vehicle_inverse @ (
            vm.constant_force + np.diag(vm.mass) @ (c0 * q + (4.0 / h) * qv + qa)
            + vm.damping @ (c1 * q + qv))
        q_per_force = -solver._vehicle_inverse[:, vm.wheel_index]
        compression = contact_compression(q_free[vm.wheel_index], free.rail_z, case.surface.z(x))
        force, _, _ = solve_contact_forces(law, compression, q_per_force[vm.wheel_index] - d_z,
                                           force, 1e-6, 30)
        state, out = track.step(state, x, force, h)
        q_new = q_free + q_per_force @ force
        qa_new = c0 * (q_new - q) - (4.0 / h) * qv - qa
        qv = qv + 0.5 * h * (qa + qa_new)
        q, qa = q_new, qa_new
        forces.append(force)
        worst_force = max(worst_force, float(np.max(np.abs(force - reference.force))))
        rail_reference = solver.snapshot(reference).rail_deflection
        worst_rail = max(worst_rail, float(np.max(np.abs(out.rail_z - rail_reference))))
    assert worst_force <= 1e-9 * np.max(np.abs(reference.force))
    assert worst_rail <= 1e-9 * np.max(np.abs(out.rail_z))
    # and the run is dynamic: the irregularity and the sleepers make the forces vary
    assert np.min(np.ptp(np.array(forces), axis=0)) > 5e3


@pytest.mark.parametrize("scheme", ["alpha-0.9", "radau"])
def test_halved_steps_reuse_their_factorisation_and_agree_with_reuse_off(stiff, scheme):
    """A master that halves a step and returns: one factorisation per step size, kept; the
    caches keyed on h give the numbers of a track that recomputes everything."""
    p, system = stiff
    settings = DirectSettings(0.9, "trapezoidal") if scheme == "alpha-0.9" else \
        DirectSettings(scheme="radau")
    kept = DirectTrack(system, probes={"sleeper": [SLEEPER - 1]}, settings=settings)
    fresh = DirectTrack(system, probes={"sleeper": [SLEEPER - 1]}, settings=settings,
                        reuse=False)
    sizes = [1e-4, 5e-5, 5e-5, 1e-4, 1e-4, 5e-5, 5e-5, 1e-4] * 3
    x, speed = np.array([4.0]), 55.0
    a = kept.static_state(x, np.array([8e4]), speed=speed)
    b = fresh.static_state(x, np.array([8e4]), speed=speed)
    for k, h in enumerate(sizes):
        x = x + speed * h
        force = np.array([8e4 + 4e3 * np.sin(0.7 * k)])
        a, out_a = kept.step(a, x, force, h)
        b, out_b = fresh.step(b, x, force, h)
        np.testing.assert_allclose(out_a.rail_z, out_b.rail_z, rtol=1e-12)
        np.testing.assert_allclose(out_a.probes["sleeper"]["a"], out_b.probes["sleeper"]["a"],
                                   rtol=1e-9)
    assert kept.factorisations == 2
