"""Issue 15 (speed), the modal track FMU's first steps: every compiled kernel the run uses is
loaded (from numba's cache, or compiled) during the FMU's initialisation, so that no step pays
numba's one-off work, and the numbers do not change.

Checked on the CI track (30 bays, stiff): the numba dispatchers of the track kernels, imported
afresh for the core under test, have after ``exit_initialisation`` every signature a run then
calls (a new signature is what makes numba type, load or compile inside a step).
"""

from __future__ import annotations

import numpy as np
import pytest
from railcosim_fmus.track_ground.fmu_core import TrackFmuCore

from railcosim.irregularity import default_profile_path

SPEED = 200.0 / 3.6
H = 1e-4
X0 = (6.0, 3.1)


def _signatures(module) -> dict[str, list]:
    return {name: list(getattr(module, name).signatures) for name in dir(module)
            if hasattr(getattr(module, name), "signatures")}


def _initialised_core(ci_track) -> TrackFmuCore:
    """A 2-contact track core on the CI track (stiff, default irregularity), initialised with
    the wheels at X0."""
    values, _, _, _ = ci_track("stiff")
    core = TrackFmuCore(2, default_profile=default_profile_path())
    for name, value in {**values, "irregularity": "default"}.items():
        core.set_parameter(name, value)
    for i, x in enumerate(X0):
        core.set_input("x", i, x)
    assert core.exit_initialisation() is None
    return core


def _iterate_like_a_master(core: TrackFmuCore, steps: int) -> None:
    """Per step: snapshot; pass 0 at the predicted positions (2e-15 m off) with the Jacobian
    read, passes 1 and 2 restored, at the exact positions, other forces; the probes read."""
    for k in range(1, steps + 1):
        saved = core.snapshot()
        exact = [x + SPEED * H * k for x in X0]
        for p, offset in enumerate((2e-15, 0.0, 0.0)):
            if p > 0:
                core.restore(saved)
            for i, x in enumerate(exact):
                core.set_input("x", i, x + offset)
                core.set_input("force", i, 90e3 + 1.5e3 * np.cos(k - i) + 250.0 * p)
            assert core.do_step((k - 1) * H, H) is None
            if p == 0:
                core.step_compliance()
            core.current_outputs().rail_z.tolist()
        assert core.current_outputs().probes


def test_no_kernel_is_loaded_or_compiled_after_initialisation(ci_track, monkeypatch):
    """The core iterated like the project's master (snapshot; three passes a step, the first
    one at positions 2e-15 m off, the others restored and at the exact ones with other forces;
    the step Jacobian and the probes read) over six steps: the track kernels' dispatchers
    have the same signatures after the steps as after initialisation, and none was compiled
    or loaded from the cache in between (numba's dispatcher statistics)."""
    pytest.importorskip("numba")
    from railcosim_fmus.common import jit

    monkeypatch.setenv("RAILCOSIM_REUSE", "1")
    monkeypatch.setenv("RAILCOSIM_NUMBA", "1")
    monkeypatch.setattr(jit, "_LOADED", {})  # fresh dispatchers: no signature from other tests
    core = _initialised_core(ci_track)
    assert core.setup().track.compiled
    module = jit._LOADED["track"]
    assert module is not None
    before = _signatures(module)
    assert before["modal_step"] and before["contact_geometry"]
    stats = {name: (getattr(module, name).stats.cache_hits.copy(),
                    getattr(module, name).stats.cache_misses.copy()) for name in before}
    _iterate_like_a_master(core, steps=6)
    assert core.setup().track.plan_hits > 0  # the repeated passes' kernel call was made
    assert _signatures(module) == before
    for name, (hits, misses) in stats.items():
        assert getattr(module, name).stats.cache_hits == hits, name
        assert getattr(module, name).stats.cache_misses == misses, name


def test_the_kernels_forces_argument_does_not_change_the_numbers(ci_track):
    """The wrappers pass the end forces as a new writeable array (one signature for numba):
    their results equal bit for bit the kernel's own with the forces as given (read-only, as a
    repeated pass has them)."""
    pytest.importorskip("numba")
    from railcosim_fmus.track_ground import kernels
    from railcosim_fmus.track_ground.dynamics import MovingLoadTrack

    _, _, _, model = ci_track("stiff")
    track = MovingLoadTrack(model, compiled=True)
    m = model.n_modes
    rng = np.random.default_rng(3)

    def modes() -> np.ndarray:
        return rng.standard_normal(m) + 1j * rng.standard_normal(m)

    geo = track.geometry(np.array([6.0, 3.1]))
    force = np.array([89.5e3, 91.2e3])
    force.flags.writeable = False
    args = (modes(), modes(), modes(), modes(), modes(), modes(), modes(), geo.rows,
            geo.rows_dx, track.rail.weight, track.rail.eigenvalues)
    wk, wk_rate = modes(), modes()
    raw = kernels.load_kernels(kernels.Path(kernels.__file__).with_name("kernels_numba.py"),
                               "track")
    assert raw is not None
    want = raw.modal_step(*args, force, H, 0.8 * H, wk, wk_rate, 2)
    step = kernels.compiled_modal_step()
    state = kernels.compiled_modal_state()
    jacobian = kernels.compiled_modal_step_jacobian()
    assert step is not None and state is not None and jacobian is not None
    got = jacobian(*args, force, H, 0.8 * H, wk, wk_rate)
    for a, b in zip(got, [*want[:4], *want[4], *want[5]], strict=True):
        assert np.array_equal(a, b)
    for a, b in zip(step(*args, force, H, 0.8 * H), got[:7], strict=True):
        assert np.array_equal(a, b)
    for a, b in zip(state(*args, force, H, 0.8 * H), got[:4], strict=True):
        assert np.array_equal(a, b)


def test_a_steps_force_rates_and_speeds_on_floats_equal_the_array_expressions(ci_track):
    """``MovingLoadTrack.step`` computes the end force rate (slope + curvature h) and the
    contact speeds on Python floats: bit for bit the previous array expressions, after statics
    (hp = 0: zero curvature) and after a step of another size, over random forces."""
    from railcosim_fmus.track_ground.dynamics import MovingLoadTrack

    _, _, _, model = ci_track("stiff")
    track = MovingLoadTrack(model, compiled=False)
    rng = np.random.default_rng(11)
    for trial in range(20):
        x = np.array([6.0, 3.1]) + rng.uniform(0.0, 0.01, 2)
        state = track.static_state(x, rng.uniform(-1e5, 1e5, 2), speed=SPEED)
        h = float(rng.choice([1e-4, 7.3e-5, 2.5e-5]))
        for hp in (0.0, h):
            x_end = x + SPEED * h * rng.uniform(0.5, 1.5, 2)
            force = rng.uniform(-1e5, 1e5, 2) * (0.0 if trial == 0 else 1.0)  # -0.0 too
            slope = (force - state.force) / h
            if hp > 0:
                curvature = (slope - (state.force - state.previous_force) / hp) / (h + hp)
            else:
                curvature = np.zeros_like(force)
            new, _ = track.step(state, x_end, force, h)
            assert np.array_equal(new.force_rate, slope + curvature * h)
            assert np.array_equal(np.signbit(new.force_rate), np.signbit(slope + curvature * h))
            assert np.array_equal(new.speed, (x_end - state.x) / h)
            assert np.array_equal(new.force, force) and new.force is not force
            state, x = new, x_end


def test_jacobian_getters_read_the_steps_compliance_as_floats(ci_track):
    """The jacobian.* outputs (their getters read compliance_values, made once per step) are
    step_compliance()'s entries exactly: before the first step (zeros), after each step, and
    after a restore to a snapshot taken before a step (that step's values again)."""
    core = _initialised_core(ci_track)
    getters = {spec.name: get for spec, get, _ in core.variables()
               if spec.name.startswith("jacobian.")}
    assert len(getters) == 8

    def read() -> np.ndarray:
        return np.array([[[getters[f"jacobian.{out}_force[{i},{j}]"]() for j in (1, 2)]
                          for i in (1, 2)] for out in ("rail_z", "rail_vz")])

    def expected() -> np.ndarray:
        return np.array(core.step_compliance())

    assert np.array_equal(read(), np.zeros((2, 2, 2)))
    saved = None
    for k in range(1, 4):
        if k == 2:
            saved = core.snapshot()
        for i, x in enumerate(X0):
            core.set_input("x", i, x + SPEED * H * k)
            core.set_input("force", i, 90e3 + 1e3 * k)
        assert core.do_step((k - 1) * H, H) is None
        assert np.array_equal(read(), expected()) and np.all(read()[0] > 0)
        if k == 2:
            second = read()
    core.restore(saved)
    assert np.array_equal(read(), expected())
    for i, x in enumerate(X0):
        core.set_input("x", i, x + SPEED * H * 2)
        core.set_input("force", i, 90e3 + 2e3)
    assert core.do_step(H, H) is None
    assert np.array_equal(read(), second)
