"""Issue 15 (speed), the modal track's passes: the affine form of a step, the fused Jacobian
and the compiled contact geometry give the numbers of the direct computation.

Reference: ``MovingLoadTrack(affine=False)``, which computes every call afresh as before.
With ``affine=True`` the first call of a step is that computation (the same bits); a repeated
call (other end forces) takes its outputs from the first one's outputs and the step's
Jacobian, exact to round-off only (tolerance 1e-12 of each history's peak; measured below
2e-15), and its state's modal arrays from the same kernel (the same bits). On the CI tracks
(143 modes rigid, 30 bays stiff), so every test is fast.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest
from railcosim_fmus.track_ground.compliance import StepCompliance
from railcosim_fmus.track_ground.dynamics import SAME_POSITION_ULPS, MovingLoadTrack
from railcosim_fmus.track_ground.fmu_core import TrackFmuCore

from railcosim.irregularity import default_profile_path

SPEED = 200.0 / 3.6
H = 1e-4
X0 = (6.0, 3.1)


def _probes(params) -> dict:
    return {"sleeper": [14], "ballast_bottom": [14], "rail": [params.sleeper_position(15), 9.75]}


def _numba(compiled: bool) -> None:
    if compiled:
        pytest.importorskip("numba")


def _relative(got: np.ndarray, want: np.ndarray) -> float:
    return float(np.max(np.abs(got - want)) / np.max(np.abs(want)))


@pytest.mark.parametrize("compiled", [False, True])
@pytest.mark.parametrize("contacts", [2, 6])
def test_repeated_passes_equal_the_direct_step(ci_track, compiled, contacts):
    """Three passes per step over six steps, as a master iterates (other forces each pass):
    affine outputs vs the direct ones within 1e-12 of each history's peak (measured: below
    2e-15); the states bit for bit (numpy) or to round-off (compiled: the kernel's order of
    summation differs from the reference's, 1e-12). 6 contacts: the Jacobian made by BLAS
    when first needed instead of in the kernel."""
    _numba(compiled)
    _, params, _, model = ci_track("stiff")
    affine = MovingLoadTrack(model, probes=_probes(params), compiled=compiled, affine=True)
    direct = MovingLoadTrack(model, probes=_probes(params), compiled=False)
    x = 3.0 + 2.2 * np.arange(contacts)[::-1]
    a = affine.static_state(x, np.full(contacts, 89.5e3), speed=SPEED)
    d = direct.static_state(x, np.full(contacts, 89.5e3), speed=SPEED)
    history: dict[str, list] = {name: [] for name in ("rail_z", "rail_vz", "q", "sleeper_a",
                                                     "rail_v")}
    for k in range(1, 7):
        x = x + SPEED * H
        for p in range(3):
            force = 89.5e3 + 3e3 * np.sin(k + np.arange(contacts)) + 700.0 * p
            a_new, out_a = affine.step(a, x, force, H)
            d_new, out_d = direct.step(d, x, force, H)
            for name, got, want in (
                    ("rail_z", out_a.rail_z, out_d.rail_z),
                    ("rail_vz", out_a.rail_vz, out_d.rail_vz), ("q", a_new.q, d_new.q),
                    ("sleeper_a", out_a.probes["sleeper"]["a"], out_d.probes["sleeper"]["a"]),
                    ("rail_v", out_a.probes["rail"]["v"], out_d.probes["rail"]["v"])):
                history[name].append((got, want))
            if p == 0 and not compiled:  # the first pass is the direct computation itself
                assert np.array_equal(out_a.rail_z, out_d.rail_z)
                assert np.array_equal(out_a.rail_vz, out_d.rail_vz)
            if not compiled:
                for name in ("q", "modal_load", "modal_load_rate", "force_rate", "speed"):
                    assert np.array_equal(getattr(a_new, name), getattr(d_new, name)), name
        a, d = a_new, d_new
    assert affine.plan_hits == 6 * 2
    for name, pairs in history.items():
        got = np.array([g for g, _ in pairs])
        want = np.array([w for _, w in pairs])
        assert _relative(got, want) <= 1e-12, name


@pytest.mark.parametrize("compiled", [False, True])
def test_the_steps_jacobian_equals_step_compliance_and_finite_differences(ci_track, compiled):
    """The Jacobian kept with a step (fused in the compiled kernel, BLAS in numpy) against
    StepCompliance (the formula of compliance.py) to 1e-12 and against central differences
    of the direct step (forces +-100 N; the step is affine, so to the differences' round-off:
    1e-7 relative)."""
    _numba(compiled)
    _, params, _, model = ci_track("stiff")
    affine = MovingLoadTrack(model, compiled=compiled, affine=True)
    direct = MovingLoadTrack(model, compiled=False)
    x = np.array([6.0, 3.1])
    state = direct.static_state(x, np.full(2, 89.5e3), speed=SPEED)
    state, _ = direct.step(state, x + SPEED * H, np.array([9.1e4, 8.9e4]), H)
    x = x + 2 * SPEED * H
    force = np.array([9.2e4, 8.8e4])
    new, out = affine.step(state, x, force, H)
    assert out.jacobian is not None
    d_z, d_vz = out.jacobian()
    want_z, want_vz = StepCompliance(direct).matrices(new.x, new.speed, H, H)
    assert _relative(d_z, want_z) <= 1e-12 and _relative(d_vz, want_vz) <= 1e-12
    for j in range(2):
        delta = np.zeros(2)
        delta[j] = 100.0
        _, up = direct.step(state, x, force + delta, H)
        _, down = direct.step(state, x, force - delta, H)
        assert _relative(d_z[:, j], (up.rail_z - down.rail_z) / 200.0) <= 1e-7
        assert _relative(d_vz[:, j], (up.rail_vz - down.rail_vz) / 200.0) <= 1e-7


def test_positions_a_rounding_apart_are_the_kept_steps(ci_track):
    """End positions within SAME_POSITION_ULPS ulps of a kept step's (a master's predictor)
    give that step (its positions, speed and Jacobian), within 1e-12 of a direct step to the
    positions sent; 1e-12 m apart is a new step."""
    _, _, _, model = ci_track("rigid")
    affine = MovingLoadTrack(model, compiled=False, affine=True)
    direct = MovingLoadTrack(model, compiled=False)
    x = np.array([6.0, 3.1])
    state = direct.static_state(x, np.full(2, 89.5e3), speed=SPEED)
    x1 = x + SPEED * H
    first, _ = affine.step(state, x1, np.array([9e4, 8.9e4]), H)
    near = x1 + SAME_POSITION_ULPS * np.spacing(x1) * np.array([1.0, -1.0])
    again, out = affine.step(state, near, np.array([9.1e4, 8.8e4]), H)
    assert affine.plan_hits == 1 and np.array_equal(again.x, first.x)
    assert np.array_equal(again.speed, first.speed)
    want_state, want = direct.step(state, near, np.array([9.1e4, 8.8e4]), H)
    assert _relative(out.rail_z, want.rail_z) <= 1e-12
    assert _relative(out.rail_vz, want.rail_vz) <= 1e-12
    assert _relative(again.q, want_state.q) <= 1e-12
    affine.step(state, x1 + np.array([1e-12, 0.0]), np.array([9e4, 8.9e4]), H)
    assert affine.plan_hits == 1  # not within the rounding: computed afresh


def test_compiled_geometry_equals_the_numpy_one(ci_track):
    """The contact geometry from the numba kernel against the numpy path: element and dofs
    equal, shape functions and the rest to 1e-14 of each array's peak (measured: equal bits
    for the shape functions, the sums in another order elsewhere)."""
    pytest.importorskip("numba")
    _, params, _, model = ci_track("stiff")
    compiled = MovingLoadTrack(model, probes=_probes(params), compiled=True)
    reference = MovingLoadTrack(model, probes=_probes(params), compiled=False)
    rng = np.random.default_rng(3)
    nodes = model.rail_x
    for x in [nodes[[0, -1]], nodes[[5, 6, 7]] + 1e-15, *rng.uniform(0, nodes[-1], (20, 3))]:
        got, want = compiled._geometry(x), reference._geometry(x)
        assert np.array_equal(got.loc.element, want.loc.element)
        assert np.array_equal(got.loc.dofs, want.loc.dofs)
        for name in ("rows", "rows_dx", "flex", "flex_da", "flex_db", "probe_resid",
                     "probe_resid_dx"):
            a, b = getattr(got, name), getattr(want, name)
            assert a.dtype == b.dtype and a.shape == b.shape, name
            assert np.max(np.abs(a - b)) <= 1e-14 * np.max(np.abs(b)), name
        for name in ("n", "dn"):
            assert np.max(np.abs(getattr(got.loc, name) - getattr(want.loc, name))) <= 1e-14
        assert not got.rows.flags.writeable and not got.flex.flags.writeable
    with pytest.raises(ValueError, match=r"contact\[2\]\.x"):
        compiled.geometry(np.array([3.0, nodes[-1] + 1e-6]))


@pytest.mark.parametrize("numba", ["0", "1"])
def test_fmu_core_iterated_like_a_master_equals_the_previous_path(ci_track, monkeypatch, numba):
    """The track FMU core iterated as the project's master does (snapshot, three passes per
    step: predicted positions 2e-15 m off, then exact ones, other forces; restore between)
    with the affine passes (RAILCOSIM_REUSE=1) against the previous path (=0): every output
    within 1e-12 of its history's peak, the step Jacobian read after the first pass equal to
    the previous path's StepCompliance to 1e-12; after restoring a snapshot the Jacobian is
    that of the snapshot's last step."""
    if numba == "1":
        pytest.importorskip("numba")
    from railcosim_fmus.common import jit

    values, _, _, _ = ci_track("stiff")
    runs = {}
    for reuse in ("1", "0"):
        monkeypatch.setenv("RAILCOSIM_REUSE", reuse)
        monkeypatch.setenv("RAILCOSIM_NUMBA", numba)
        monkeypatch.setattr(jit, "_LOADED", {})
        core = TrackFmuCore(2, default_profile=default_profile_path())
        settings = {**values, "irregularity": "default"}
        for name in settings:
            core.set_parameter(name, settings[name])
        for i, x in enumerate(X0):
            core.set_input("x", i, x)
        assert core.exit_initialisation() is None
        outputs, jacobians, t = [], [], 0.0
        for k in range(1, 8):
            saved = core.snapshot()
            for p in range(3):
                if p:
                    core.restore(saved)
                for i, x in enumerate(X0):
                    core.set_input("x", i, x + SPEED * H * k + (2e-15 if p == 0 else 0.0))
                    core.set_input("force", i, 89.5e3 + 2e3 * np.sin(k + i) + 300.0 * p)
                assert core.do_step(t, H) is None
                if p == 0:
                    jacobians.append(np.vstack(core.step_compliance()))
                out = core.current_outputs()
                outputs.append([*out.rail_z, *out.rail_vz, *out.irregularity])
            outputs[-1] += [v for name in sorted(out.probes) for v in out.probes[name]]
            t += H
        core.restore(saved)
        jacobians.append(np.vstack(core.step_compliance()))
        runs[reuse] = (outputs, jacobians)
    (new, new_jac), (old, old_jac) = runs["1"], runs["0"]
    for got, want in zip(new, old, strict=True):
        assert len(got) == len(want)
    got, want = np.array([g[:6] for g in new]), np.array([w[:6] for w in old])
    for column in range(6):
        assert _relative(got[:, column], want[:, column]) <= 1e-12, column
    # probes (z, vz, az of five points, once per step): the displacements to 1e-12; the
    # velocities and accelerations to 1e-9 (measured 5e-11): the step taken is the one to
    # the predicted positions, 2e-15 m off, and the load's rate and curvature (slopes over
    # h = 1e-4 s) pass a position change on as 2e-15 / (v h) = 4e-12 of the rate
    probes_new = np.array([g[6:] for g in new if len(g) > 6])
    probes_old = np.array([w[6:] for w in old if len(w) > 6])
    scale = np.max(np.abs(probes_old), axis=0)
    tolerance = np.where(np.arange(scale.size) % 3 == 0, 1e-12, 1e-9) * scale
    assert np.all(np.abs(probes_new - probes_old) <= tolerance)
    for got_j, want_j in zip(new_jac, old_jac, strict=True):
        assert _relative(got_j[:2], want_j[:2]) <= 1e-12
        assert _relative(got_j[2:], want_j[2:]) <= 1e-12


def test_rail_surface_spline_on_floats_equals_scipys_bit_for_bit():
    """The rail surface's z(x) and dz/dx at a few points on Python floats (fmu_core
    _SplinePieces) against the profile's scipy splines: equal bits on 4,000 random points, at
    every sample (the pieces' ends) and at both ends of the profile."""
    from railcosim_fmus.track_ground.fmu_core import _SplinePieces
    from railcosim_fmus.track_ground.profile import SmoothProfile, read_profile_csv

    profile = SmoothProfile(read_profile_csv(default_profile_path()))
    pieces = _SplinePieces(profile)
    rng = np.random.default_rng(5)
    points = np.concatenate([rng.uniform(profile.start, profile.end, 4000),
                             profile.profile.distance, [profile.start, profile.end]])
    values, slopes = pieces.evaluate(points.tolist())
    assert np.array_equal(np.array(values), profile.irregularity(points))
    assert np.array_equal(np.array(slopes), profile.slope(points))


def test_a_repeated_pass_state_is_read_only_and_copies_as_a_plain_state(ci_track):
    """The state of a repeated pass (modal arrays computed when read) behaves as a frozen
    TrackState: read-only arrays, a write fails loudly, a copy is a writeable TrackState with
    the same numbers, and the next step from it equals the next step from a direct state."""
    from railcosim_fmus.track_ground.dynamics import TrackState

    _, _, _, model = ci_track("rigid")
    affine = MovingLoadTrack(model, compiled=False, affine=True)
    direct = MovingLoadTrack(model, compiled=False)
    x = np.array([6.0, 3.1])
    start = direct.static_state(x, np.full(2, 89.5e3))
    x1 = x + SPEED * H
    affine.step(start, x1, np.array([9e4, 8.9e4]), H)
    pending, _ = affine.step(start, x1, np.array([9.1e4, 8.8e4]), H)
    plain, _ = direct.step(start, x1, np.array([9.1e4, 8.8e4]), H)
    assert affine.plan_hits == 1 and pending.frozen
    with pytest.raises(ValueError, match="read-only"):
        pending.q[0] = 0.0
    copy = pending.copy()
    assert type(copy) is TrackState and copy.q.flags.writeable
    for field in fields(TrackState):  # every field bit for bit (numpy path)
        assert np.array_equal(getattr(copy, field.name), getattr(plain, field.name)), field.name
    force = np.array([9.2e4, 8.7e4])
    _, out_a = affine.step(pending, x1 + SPEED * H, force, H)
    _, out_d = direct.step(plain, x1 + SPEED * H, force, H)
    assert np.array_equal(out_a.rail_z, out_d.rail_z)
    assert np.array_equal(out_a.rail_vz, out_d.rail_vz)
