"""Issue 15 (speed), session 8: the modal track FMU's cost per co-simulation step, the same
numbers.

Checked on the CI track (30 bays, stiff, default irregularity, two contacts) iterated like the
project's master (snapshot; a first pass at positions 2e-15 m off, the Jacobian read; passes
restored at the exact positions with other forces; the probes read once a step):

- the grouped getters (``group_source``/``group_index``, the FMI glue's protocol): every output
  getter equals its group source's entry bit for bit, and the sources give the numbers of the
  code before them (the rail sums on arrays with the profile's scipy splines,
  ``step_compliance``, the probes by the session-7 expressions and ``_Probes.values``), with
  numba and with the numpy fallback;
- the merged two-contact loop of the step kernel equals its general loops bit for bit;
- the compiled first pass (``kernels_numba.first_pass``) equals the step kernel followed by the
  numpy assembly of the rail outputs and the compliance (bit for bit but the G F products:
  1e-15).
"""

from __future__ import annotations

import numpy as np
import pytest
from railcosim_fmus.track_ground.fmu_core import _PROBE_GROUPS, TrackFmuCore
from test_speed_track2 import SPEED, X0, H, _initialised_core


def _core(ci_track, monkeypatch, numba: str) -> TrackFmuCore:
    """The 2-contact core on the CI track of test_speed_track2 (wheels at X0) with the kernels
    of ``numba`` ('0': numpy)."""
    from railcosim_fmus.common import jit

    if numba == "1":
        pytest.importorskip("numba")
    monkeypatch.setenv("RAILCOSIM_NUMBA", numba)
    monkeypatch.setenv("RAILCOSIM_REUSE", "1")
    monkeypatch.setattr(jit, "_LOADED", {})
    return _initialised_core(ci_track)


def _passes(core: TrackFmuCore, k: int):
    """Step k like the master: yields after each pass (0: predicted positions)."""
    saved = core.snapshot()
    for p, offset in enumerate((2e-15, 0.0, 0.0)):
        if p:
            core.restore(saved)
        for i, x in enumerate(X0):
            core.set_input("x", i, x + SPEED * H * k + offset)
            core.set_input("force", i, 90e3 + 1.5e3 * np.cos(k - i) + 250.0 * p)
        assert core.do_step((k - 1) * H, H) is None
        yield p


class _Probed:
    def __init__(self, probes: dict) -> None:
        self.probes = probes


def _previous_probes(track, state) -> _Probed:
    """The probe outputs of a repeated pass's state as the code before the stacked probes made
    them (dynamics.MovingLoadTrack._probe_source of session 7), as a stepper's outputs."""
    qdot = state.modal()[3]  # the state's dq/dt, as the step computed it
    geo = track.geometry(state.x)
    prows = track._probe_rows
    qddot = track.model.eigenvalues * qdot + state.modal_load_rate
    z = (prows @ state.q).real + geo.probe_resid @ state.force
    v = ((prows @ qdot).real + geo.probe_resid @ state.force_rate
         + geo.probe_resid_dx @ (state.speed * state.force))
    a = (prows @ qddot).real
    return _Probed({name: {"z": z[cut], "v": v[cut], "a": a[cut]}
                    for name, cut in track.probe_slices.items()})


@pytest.mark.parametrize("numba", ["0", "1"])
def test_grouped_getters_equal_their_sources_and_the_previous_getters(ci_track, monkeypatch,
                                                                      numba):
    """Every output getter with a group source: getter() == group_source()[group_index], the
    same bits, after initialisation and in every pass of five steps; the sources give the
    per-contact arrays' entries (rail_z, rail_vz, rail_deflection, irregularity), the step
    compliance's entries and the probe values of the dict path (``_Probes.values`` on the
    stepper's outputs, the code before the stacked probes) bit for bit."""
    core = _core(ci_track, monkeypatch, numba)
    outputs = [(spec.name, get) for spec, get, _ in core.variables()
               if spec.causality == "output"]
    grouped = [(name, get) for name, get in outputs if hasattr(get, "group_source")]
    n = core.contact_count
    assert len(grouped) == len(outputs) == 4 * n + 2 * n * n + 3 * len(_PROBE_GROUPS)
    # three sources, each one object (the glue calls each distinct one once per read)
    assert len({id(get.group_source) for _, get in grouped}) == 3

    def check() -> None:
        for name, get in grouped:
            value = get()
            assert type(value) is float, name
            assert np.array_equal(value, get.group_source()[get.group_index]), name
        values = {name: get() for name, get in grouped}
        out = core.current_outputs()
        # the irregularity from the profile's scipy splines, the sums on arrays (the code
        # before the outputs on floats)
        state, surface = core._run.state, core.setup().surface
        at = state.x + surface.offset
        irregularity = surface.scale * surface.profile.irregularity(at)
        rate = surface.scale * surface.profile.slope(at) * state.speed
        for i in range(n):
            for suffix, array in (("rail_z", out.deflection + irregularity),
                                  ("rail_vz", out.deflection_rate + rate),
                                  ("rail_deflection", out.deflection),
                                  ("irregularity", irregularity)):
                assert values[f"contact[{i + 1}].{suffix}"] == array[i], suffix
            assert out.rail_z[i] == values[f"contact[{i + 1}].rail_z"]
            assert out.rail_vz[i] == values[f"contact[{i + 1}].rail_vz"]
        d_z, d_vz = core.step_compliance()
        for which, matrix in (("rail_z", d_z), ("rail_vz", d_vz)):
            for i in range(n):
                for j in range(n):
                    assert values[f"jacobian.{which}_force[{i + 1},{j + 1}]"] == matrix[i, j]
        return values

    check()
    setup = core.setup()
    for k in range(1, 6):
        for _ in _passes(core, k):
            values = check()
        dict_path = setup.probes.values(_previous_probes(setup.track, core._run.state))
        for group in _PROBE_GROUPS:
            for j, suffix in enumerate(("z", "vz", "az")):
                assert values[f"probe.{group}.{suffix}"] == dict_path[group][j], (group, j)


def test_two_contact_kernel_sums_equal_the_general_loops_bit_for_bit(ci_track, monkeypatch):
    """The compiled step's merged two-contact loop (kernels_numba._pair_sums) against its
    general loops, run with a third contact of zero force (which adds +-0 to every modal load:
    the same state): q, g, dg/dt, dq/dt, the three rail sums and the Jacobian's (3, 2, 2)
    entries equal bit for bit, at a state after three steps (hp > 0) and after statics."""
    core = _core(ci_track, monkeypatch, "1")
    track = core.setup().track
    from railcosim_fmus.common import jit

    kernel = jit._LOADED["track"].modal_step
    for k in range(1, 4):
        for _ in _passes(core, k):
            pass
    x3 = np.array([8.2, 5.3, 2.4])
    rows, rows_dx = track.geometry(x3).rows, track.geometry(x3).rows_dx
    two = [np.array(a[:2]) for a in (rows, rows_dx)]
    for array in two:
        array.setflags(write=False)  # read-only as in a run: the signature compiled already
    for state, hp in ((core._run.state, H), (track.static_state(x3[:2], [9e4, 9e4]), 0.0)):
        E, c0, c1, c2 = track._coefficients(H)
        wk, wk_rate = track.gains(H, hp)
        common = (E, c0, c1, c2, state.q, state.modal_load, state.previous_load)
        pair = kernel(*common, *two, track.rail.weight,
                      track.rail.eigenvalues, np.array([9.1e4, 8.9e4]), H, hp, wk, wk_rate, 2)
        three = kernel(*common, rows, rows_dx, track.rail.weight, track.rail.eigenvalues,
                       np.array([9.1e4, 8.9e4, 0.0]), H, hp, wk, wk_rate, 2)
        for a, b in zip(pair[:4], three[:4], strict=True):
            assert np.array_equal(a, b)
        assert np.array_equal(pair[4], three[4][:, :2])
        assert np.array_equal(pair[5], three[5][:, :2, :2])
        assert np.all(pair[5][0] != 0.0)


def test_first_pass_kernel_equals_the_step_kernel_and_the_numpy_assembly(ci_track, monkeypatch):
    """kernels_numba.first_pass (the compiled first pass: step, rail outputs and compliance in
    one call) against the session-7 path, the step kernel with its Jacobian followed by the
    numpy assembly (MovingLoadTrack._outputs' expressions, compliance.assemble_compliance):
    the state arrays and the (2P, P) compliance bit for bit; rail_z, rail_vz within 1e-15 of
    their size (the products G F summed in order where numpy's matmul may fuse them;
    measured: equal bits here, the residual terms being small), over the states of four
    steps (the first after statics)."""
    from railcosim_fmus.track_ground import kernels
    from railcosim_fmus.track_ground.compliance import assemble_compliance

    core = _core(ci_track, monkeypatch, "1")
    track = core.setup().track
    step_jacobian, first_pass = kernels.compiled_modal_step_jacobian(), track._first_pass
    state = core._run.state
    for k in range(1, 5):
        x = np.array(X0) + SPEED * H * k
        force = np.array([9.05e4 + 700.0 * k, 8.97e4 - 300.0 * k])
        h, hp = H, state.previous_step
        geo = track.geometry(x)
        speed = (x - state.x) / h
        force_rate = (force - state.force) / h  # any rates: the assembly is what is compared
        args = (*track._coefficients(h), state.q, state.modal_load, state.previous_load,
                geo.rows, geo.rows_dx, track.rail.weight, track.rail.eigenvalues, force, h, hp,
                *track.gains(h, hp))
        q, g, rate, qdot, z_m, vz_m, dz_m, *modal = step_jacobian(*args)
        got = first_pass(*args, geo.flex, geo.flex_da, geo.flex_db, speed, force_rate, 2)
        without = first_pass(*args, geo.flex, geo.flex_da, geo.flex_db, speed, force_rate, 1)
        for a, b in zip(got[:5], without[:5], strict=True):
            assert np.array_equal(a, b)
        assert not np.any(without[5])
        for a, b in zip(got[:4], (q, g, rate, qdot), strict=True):
            assert np.array_equal(a, b)
        d_z, d_vz = assemble_compliance(tuple(modal), geo.flex, geo.flex_da, geo.flex_db, speed,
                                        h, hp)
        assert np.array_equal(got[5], np.vstack((d_z, d_vz)))
        flex_rate = speed[:, None] * geo.flex_da + geo.flex_db * speed[None, :]
        rail_z = z_m + geo.flex @ force
        rail_vz = vz_m + geo.flex @ force_rate + flex_rate @ force + speed * dz_m
        for a, b in ((got[4][:2], rail_z), (got[4][2:], rail_vz)):
            assert np.max(np.abs(a - b)) <= 1e-15 * np.max(np.abs(b))
        state, _ = track.step(state, x, force, h)


@pytest.mark.parametrize("contacts", [3, 4, 16])
def test_first_pass_kernel_for_more_contacts(ci_track, monkeypatch, contacts):
    """The compiled first pass for trains (review of session 8): at 3 and 4 contacts with its
    Jacobian (the fused form MovingLoadTrack.step uses up to _FUSED_JACOBIAN_CONTACTS), at 16
    without (as a 16-wheel train runs it), against the step kernel followed by the numpy
    assembly, from the state of a 2-contact run after two steps (the modal state does not
    depend on the number of contacts): the state arrays and the compliance bit for bit;
    rail_z and rail_vz within 1e-15 of their size (G F summed in order where numpy's matmul
    may block it; measured: at most a few ulps)."""
    from railcosim_fmus.track_ground import kernels
    from railcosim_fmus.track_ground.compliance import assemble_compliance
    from railcosim_fmus.track_ground.dynamics import _FUSED_JACOBIAN_CONTACTS

    core = _core(ci_track, monkeypatch, "1")
    track = core.setup().track
    for k in range(1, 3):
        for _ in _passes(core, k):
            pass
    state = core._run.state
    step_jacobian, first_pass = kernels.compiled_modal_step_jacobian(), track._first_pass
    rng = np.random.default_rng(contacts)
    x = np.sort(rng.uniform(1.5, core.track_length() - 1.5, contacts))
    force = rng.uniform(6e4, 1.1e5, contacts)
    speed = np.full(contacts, SPEED)
    force_rate = rng.uniform(-1e7, 1e7, contacts)
    h, hp = H, state.previous_step
    geo = track.geometry(x)
    args = (*track._coefficients(h), state.q, state.modal_load, state.previous_load, geo.rows,
            geo.rows_dx, track.rail.weight, track.rail.eigenvalues, force, h, hp,
            *track.gains(h, hp))
    q, g, rate, qdot, z_m, vz_m, dz_m, *modal = step_jacobian(*args)
    parts = 2 if contacts <= _FUSED_JACOBIAN_CONTACTS else 1
    got = first_pass(*args, geo.flex, geo.flex_da, geo.flex_db, speed, force_rate, parts)
    for a, b in zip(got[:4], (q, g, rate, qdot), strict=True):
        assert np.array_equal(a, b)
    if parts == 2:
        d_z, d_vz = assemble_compliance(tuple(modal), geo.flex, geo.flex_da, geo.flex_db,
                                        speed, h, hp)
        assert np.array_equal(got[5], np.vstack((d_z, d_vz)))
    flex_rate = speed[:, None] * geo.flex_da + geo.flex_db * speed[None, :]
    rail_z = z_m + geo.flex @ force
    rail_vz = vz_m + geo.flex @ force_rate + flex_rate @ force + speed * dz_m
    for a, b in ((got[4][:contacts], rail_z), (got[4][contacts:], rail_vz)):
        assert np.max(np.abs(a - b)) <= 1e-15 * np.max(np.abs(b))
