"""Issue 15 (speed): the reused position-dependent work, the lazy probes and the shared
read-only snapshots give exactly the numbers of the previous, recompute-everything path.

All on the 30-bay CI track on a rigid base (143 modes, reduced in about 0.2 s), so every test
is fast. "Exactly" is bit for bit: the reuse changes which calls compute a quantity, never the
arithmetic that computes it.
"""

from __future__ import annotations

import numpy as np
import pytest
from railcosim_fmus.track_ground.dynamics import MovingLoadTrack
from railcosim_fmus.track_ground.fmu_core import TrackFmuCore
from railcosim_fmus.vehicle.fmu_core import VehicleFmuCore

from railcosim.irregularity import default_profile_path

SPEED = 200.0 / 3.6
H = 1e-4


def _tracks(ci_track):
    values, params, _, model = ci_track("rigid")
    probes = {"sleeper": [14], "ballast_bottom": [14],
              "rail": [params.sleeper_position(15), 9.75]}
    return (MovingLoadTrack(model, probes=probes, reuse=True),
            MovingLoadTrack(model, probes=probes, reuse=False))


def _same(a, b) -> None:
    """Outputs a and b equal bit for bit, probes included."""
    assert np.array_equal(a.rail_z, b.rail_z) and np.array_equal(a.rail_vz, b.rail_vz)
    assert a.probes.keys() == b.probes.keys()
    for name in a.probes:
        for q in ("z", "v", "a"):
            assert np.array_equal(a.probes[name][q], b.probes[name][q]), (name, q)


def test_reused_geometry_equals_a_fresh_computation_and_a_changed_position_invalidates_it(
        ci_track):
    reuse, fresh = _tracks(ci_track)
    x0 = np.array([6.0, 3.1])
    start_r = reuse.static_state(x0, np.full(2, 89.5e3))
    start_f = fresh.static_state(x0, np.full(2, 89.5e3))
    x1 = x0 + SPEED * H
    # three passes over one step from the same state, as a master iterates: other forces,
    # the same positions; then a position changed by 1e-12 m (a fresh geometry)
    passes = (((90e3, 88e3), x1, 0), ((91e3, 87e3), x1, 1), ((90.5e3, 87.5e3), x1, 1),
              ((90.5e3, 87.5e3), x1 + np.array([1e-12, 0.0]), 0))
    for force, x, hit in passes:
        hits = reuse.geometry_hits
        state_r, out_r = reuse.step(start_r, x, np.array(force), H)
        state_f, out_f = fresh.step(start_f, x, np.array(force), H)
        _same(out_r, out_f)
        assert np.array_equal(state_r.q, state_f.q)
        assert reuse.geometry_hits == hits + hit  # first pass and moved position: computed
    # the changed position gave other numbers (it was not served from the cache)
    _, out_moved = reuse.step(start_r, x1 + np.array([1e-6, 0.0]), np.array((90.5e3, 87.5e3)),
                              H)
    _, out_same = reuse.step(start_r, x1, np.array((90.5e3, 87.5e3)), H)
    assert not np.array_equal(out_moved.rail_z, out_same.rail_z)
    assert fresh.geometry_hits == 0  # the previous path never reuses


def test_lazy_probes_equal_the_eager_ones_over_a_run(ci_track):
    reuse, fresh = _tracks(ci_track)
    x = np.array([6.0, 3.1])
    state_r = reuse.static_state(x, np.full(2, 89.5e3), speed=SPEED)
    state_f = fresh.static_state(x, np.full(2, 89.5e3), speed=SPEED)
    _same(reuse.outputs(state_r), fresh.outputs(state_f))
    for k in range(1, 6):
        x = x + SPEED * H
        force = np.array([89.5e3 + 3e3 * np.sin(k), 89.5e3 - 2e3 * k])
        state_r, out_r = reuse.step(state_r, x, force, H)
        state_f, out_f = fresh.step(state_f, x, force, H)
        assert not out_r.probes_computed and out_f.probes_computed
        _same(out_r, out_f)


def test_states_are_read_only_so_a_write_fails_loudly(ci_track):
    reuse, _ = _tracks(ci_track)
    state = reuse.static_state(np.array([6.0, 3.1]), np.full(2, 89.5e3))
    new, _ = reuse.step(state, np.array([6.01, 3.11]), np.full(2, 89.5e3), H)
    for s in (state, new):
        assert s.frozen
        with pytest.raises(ValueError, match="read-only"):
            s.q[0] = 0.0
    assert reuse.geometry(np.array([6.01, 3.11])).rows.flags.writeable is False


@pytest.fixture(scope="module")
def track_core(ci_track):
    """Track FMU core on the rigid CI track with the default irregularity, initialised."""

    def make(reuse: str, monkeypatch) -> TrackFmuCore:
        monkeypatch.setenv("RAILCOSIM_REUSE", reuse)
        values, _, _, _ = ci_track("rigid")
        core = TrackFmuCore(2, default_profile=default_profile_path())
        for name, value in {**values, "irregularity": "default"}.items():
            core.set_parameter(name, value)
        core.set_input("x", 0, 6.0)
        core.set_input("x", 1, 3.1)
        assert core.exit_initialisation() is None
        return core

    return make


def _outputs(core) -> list[float]:
    out = core.current_outputs()
    return [*out.rail_z, *out.rail_vz, *out.irregularity,
            *(v for name in sorted(out.probes) for v in out.probes[name])]


def _step(core, k: int, t: float, force=(90e3, 89e3)) -> float:
    core.set_input("x", 0, 6.0 + SPEED * H * k)
    core.set_input("x", 1, 3.1 + SPEED * H * k)
    core.set_input("force", 0, force[0])
    core.set_input("force", 1, force[1])
    assert core.do_step(t, H) is None
    return t + H


def test_track_snapshot_restored_twice_gives_identical_runs_and_is_not_aliased(
        track_core, monkeypatch):
    core = track_core("1", monkeypatch)
    t = _step(core, 1, 0.0)
    saved = core.snapshot()
    saved_outputs = _outputs(core)
    runs = []
    for _ in range(2):
        core.restore(saved)
        assert _outputs(core) == saved_outputs
        s = t
        for k in range(2, 5):
            s = _step(core, k, s, force=(90e3 + k, 89e3 - k))
        runs.append(_outputs(core))
    assert runs[0] == runs[1]
    # the later steps did not change the saved state, and the old path gives the same run
    assert np.array_equal(saved["runtime"].outputs.rail_z, saved_outputs[:2])
    old = track_core("0", monkeypatch)
    s = _step(old, 1, 0.0)
    for k in range(2, 5):
        s = _step(old, k, s, force=(90e3 + k, 89e3 - k))
    assert _outputs(old) == runs[0]


def test_vehicle_snapshot_restored_twice_is_identical_and_not_aliased(monkeypatch):
    results = {}
    for share in ("1", "0"):
        monkeypatch.setenv("RAILCOSIM_REUSE", share)
        core = VehicleFmuCore(2)
        assert core.exit_initialisation() is None
        saved = core.snapshot()
        saved_positions = np.array(saved["runtime"].state.positions)
        runs = []
        for _ in range(2):
            core.restore(saved)
            t = 0.0
            for k in range(1, 4):
                core._set_rail_z(0, 1e-6 * k)
                core._set_rail_vz(0, 1e-2)
                assert core.do_step(t, H) is None
                t += H
            runs.append((core._run.state.positions.tolist(), core._run.state.velocities.tolist()))
        assert runs[0] == runs[1]
        assert np.array_equal(saved["runtime"].state.positions, saved_positions)
        results[share] = runs[0]
    assert results["1"] == results["0"]


def test_compiled_track_kernel_agrees_with_numpy(ci_track):
    pytest.importorskip("numba")
    _, params, _, model = ci_track("rigid")
    probes = {"sleeper": [14], "rail": [params.sleeper_position(15)]}
    numpy_track = MovingLoadTrack(model, probes=probes, compiled=False)
    compiled = MovingLoadTrack(model, probes=probes, compiled=True)
    assert compiled.compiled and not numpy_track.compiled
    x = np.array([6.0, 3.1])
    a = numpy_track.static_state(x, np.full(2, 89.5e3), speed=SPEED)
    b = compiled.static_state(x, np.full(2, 89.5e3), speed=SPEED)
    histories: dict[str, list] = {"q": [], "rail_z": [], "rail_vz": [], "sleeper_a": []}
    for k in range(1, 8):
        x = x + SPEED * H
        force = np.array([89.5e3 + 4e3 * np.sin(k), 89.5e3 - 3e3 * np.cos(k)])
        a, out_a = numpy_track.step(a, x, force, H)
        b, out_b = compiled.step(b, x, force, H)
        for name, got, want in (("q", b.q, a.q), ("rail_z", out_b.rail_z, out_a.rail_z),
                                ("rail_vz", out_b.rail_vz, out_a.rail_vz),
                                ("sleeper_a", out_b.probes["sleeper"]["a"],
                                 out_a.probes["sleeper"]["a"])):
            histories[name].append((got, want))
    # the kernel sums over the modes in another order: round-off only (measured 5e-14 of
    # the largest value of each history)
    for name, pairs in histories.items():
        got = np.array([g for g, _ in pairs])
        want = np.array([w for _, w in pairs])
        assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want)), name


def test_compiled_vehicle_step_agrees_with_numpy():
    pytest.importorskip("numba")
    from railcosim_fmus.vehicle.kernels import compiled_rk4
    from railcosim_fmus.vehicle.model import RailMotion, build_model, static_equilibrium, step
    from railcosim_fmus.vehicle.parameters import x2000_parameters

    assert compiled_rk4() is not None
    model = build_model(x2000_parameters(2))
    state = static_equilibrium(model, np.zeros(2))
    fast = slow = state
    rail_z, rail_vz = np.zeros(2), np.zeros(2)
    for k in range(1, 30):
        # a rail dipping and rising under the wheels (force varies by some 20 %)
        end_z = 2e-5 * np.array([np.sin(0.7 * k), np.cos(0.5 * k)])
        end_vz = 2e-5 * np.array([0.7 * np.cos(0.7 * k), -0.5 * np.sin(0.5 * k)]) / H
        rail = RailMotion(rail_z, rail_vz, end_z, end_vz)
        fast, out_fast = step(model, fast, rail, H)
        slow, out_slow = step(model, slow, rail, H, use_compiled=False)
        rail_z, rail_vz = end_z, end_vz
        scale = np.max(np.abs(slow.positions))
        assert np.max(np.abs(fast.positions - slow.positions)) <= 1e-13 * scale
        assert np.max(np.abs(fast.velocities - slow.velocities)) <= 1e-13 * np.max(
            np.abs(slow.velocities))
        np.testing.assert_allclose(out_fast.contact_force, out_slow.contact_force, rtol=1e-12)


def test_without_numba_the_kernels_fall_back_to_numpy(ci_track, monkeypatch):
    # a host Python without numba: the import fails, the FMU cores run their numpy code
    import sys
    from pathlib import Path

    from railcosim_fmus.common import jit
    from railcosim_fmus.track_ground import kernels

    monkeypatch.setitem(sys.modules, "numba", None)  # import numba -> ImportError
    monkeypatch.setattr(jit, "_LOADED", {})
    assert jit.load_kernels(Path(kernels.__file__).with_name("kernels_numba.py"), "t") is None
    assert kernels.compiled_modal_step() is None
    _, _, _, model = ci_track("rigid")
    track = MovingLoadTrack(model)
    assert not track.compiled
    state = track.static_state(np.array([6.0, 3.1]), np.full(2, 89.5e3))
    _, out = track.step(state, np.array([6.01, 3.11]), np.full(2, 89.5e3), H)
    assert np.all(np.isfinite(out.rail_z))
    monkeypatch.setenv("RAILCOSIM_NUMBA", "0")  # and the switch forces numpy with numba too
    monkeypatch.delitem(sys.modules, "numba")
    monkeypatch.setattr(jit, "_LOADED", {})
    assert kernels.compiled_modal_step() is None


def test_scalar_contact_location_equals_the_vectorised_one_bit_for_bit(ci_track):
    """ModalRail.locate for a few points (the per-point scalar path, issue 15) against
    locate_on_rail, the vectorised element search and shape functions: the same element, dofs
    and shape functions bit for bit, on nodes, at both ends and at random points; positions off
    the track are refused as before. The rows and residual flexibilities from one gather equal
    the single ones."""
    from railcosim_fmus.track_ground.rail import ModalRail, locate_on_rail

    _, _, _, model = ci_track("rigid")
    rail = ModalRail(model)
    nodes = model.rail_x
    rng = np.random.default_rng(15)
    sets = [nodes[[0, -1]], nodes[[5, 6, 7]], np.array([nodes[-1]]), nodes[[0, 40]] + 1e-15]
    sets += [rng.uniform(nodes[0], nodes[-1], size) for size in (1, 2, 2, 3, 4, 8) * 40]
    for x in sets:
        fast = rail.locate(x, derivatives=False)
        reference = locate_on_rail(nodes, model.rail_phi, x, derivatives=False)
        for name in ("element", "dofs", "n", "dn", "d2n"):
            got, want = getattr(fast, name), getattr(reference, name)
            assert got.dtype == want.dtype and np.array_equal(got, want), (name, x)
        rows, rows_dx = rail.contact_rows(fast)
        assert np.array_equal(rows, rail.rows(reference))
        assert np.array_equal(rows_dx, rail.rows(reference, 1))
        flex, flex_da, flex_db = rail.contact_residuals(fast)
        assert np.array_equal(flex, rail.residual(reference, reference))
        assert np.array_equal(flex_da, rail.residual(reference, reference, 1, 0))
        assert np.array_equal(flex_db, rail.residual(reference, reference, 0, 1))
    for bad in (np.array([np.nan, 3.0]), np.array([-1e-9]), np.array([3.0, nodes[-1] + 1e-9])):
        with pytest.raises(ValueError, match="outside the modelled track"):
            rail.locate(bad, derivatives=False)


def test_iqn_ils_filter_norms_equal_numpys():
    """The Gram-Schmidt filter of IQN-ILS takes its norms as sqrt(c . c) (issue 15): the same
    columns kept and the same numbers as with np.linalg.norm, on random and dependent
    columns."""
    from railcosim_orchestrator.acceleration import IQNILS

    def reference_filter(v, w, tolerance):
        basis, keep = [], []
        for j in range(v.shape[1]):
            column = v[:, j]
            norm = np.linalg.norm(column)
            if norm == 0.0 or len(basis) >= v.shape[0]:
                continue
            rest = column.copy()
            for _ in range(2):
                for q in basis:
                    rest -= (q @ rest) * q
            rest_norm = np.linalg.norm(rest)
            if rest_norm > tolerance * norm:
                basis.append(rest / rest_norm)
                keep.append(j)
        return v[:, keep], w[:, keep]

    accelerator = IQNILS()
    rng = np.random.default_rng(7)
    for _ in range(200):
        v = rng.normal(size=(4, 6)) * 10.0 ** rng.integers(-8, 4)
        v[:, 3] = v[:, 0] + 1e-12 * v[:, 1]  # nearly dependent
        v[:, 5] = 0.0
        w = rng.normal(size=(4, 6))
        for got, want in zip(accelerator._filter(v, w),
                             reference_filter(v, w, accelerator.filter_tolerance), strict=True):
            assert got.shape == want.shape and np.array_equal(got, want)


def test_contact_load_equals_einsum_bit_for_bit():
    """kernels.contact_load (the modal load written out, issue 15) against the einsum it
    replaces: equal bits, signed zeros included, for 1 to 4 contacts, zero forces and zero
    mode shapes (modes that do not move the rail)."""
    from railcosim_fmus.track_ground.kernels import contact_load

    rng = np.random.default_rng(21)
    for trial in range(400):
        contacts, modes = int(rng.integers(1, 5)), int(rng.integers(1, 300))
        force = rng.normal(size=contacts) * 1e5
        rows = rng.normal(size=(contacts, modes)) + 1j * rng.normal(size=(contacts, modes))
        if trial % 4 == 0:
            force[rng.integers(contacts)] = -0.0 if trial % 8 else 0.0
        if trial % 3 == 0:
            rows[:, : modes // 2] = -0.0
        got = contact_load(force, rows).view(float)
        want = np.einsum("i,im->m", force, rows).view(float)
        assert np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want))
