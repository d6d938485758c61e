"""Issue 15 (speed), session 8 round 2: the modal track FMU's repeated passes with fewer Python
objects and the deferred state from one compiled call, the same numbers.

Checked on the CI track (30 bays, stiff, two contacts; the helpers of test_speed_track2/3):

- ``kernels_numba.modal_state`` (the deferred state of a repeated pass: the loop of
  ``modal_step``, shared as ``_advance``, one (4, m) array returned) gives the q, g, dg/dt and
  dq/dt of ``modal_step`` bit for bit (two and three contacts, after statics and with a
  previous step of another length), and those of the numpy reference to round-off;
- a repeated pass's state (made without the class call's keyword packing, the forces and
  rates as rows of one read-only array) equals, field by field and bit for bit, the state of
  the same step computed directly (a first pass at these forces), with numba and with the
  numpy fallback; its arrays are read-only and its copy is a plain ``TrackState``;
- the first pass's state (``_new_state``) is a complete ``TrackState``: every dataclass field
  set, read-only, equal to its copy.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from railcosim_fmus.track_ground.dynamics import TrackState, _PendingTrackState
from test_speed_track2 import H
from test_speed_track3 import _core, _passes

FIELDS = [f.name for f in dataclasses.fields(TrackState)]


def test_modal_state_kernel_equals_the_step_kernel_bit_for_bit(ci_track, monkeypatch):
    """compiled_modal_state == modal_step's first four results, the same bits (the same loop),
    for 2 and 3 contacts, hp = 0 (after statics) and hp = 0.7 h; and the numpy reference
    (modal_step_numpy) within 1e-13 of each array's scale (max |q|, max |g| for g and dq/dt =
    lambda q + g, max |g| / h for dg/dt; the compiled loop multiplies by inverses where numpy
    divides: measured 3.6e-16)."""
    from railcosim_fmus.track_ground import kernels

    core = _core(ci_track, monkeypatch, "1")
    track = core.setup().track
    raw = kernels._compiled_module()
    assert raw is not None
    state_kernel = kernels.compiled_modal_state()
    for k in range(1, 3):
        for _ in _passes(core, k):
            pass
    for x in (np.array([8.2, 5.3]), np.array([8.2, 5.3, 2.4])):
        geo = track.geometry(x)
        force = np.linspace(9.1e4, 8.8e4, x.size)
        for state, hp in ((core._run.state, 0.7 * H), (track.static_state(x, force), 0.0)):
            args = (*track._coefficients(H), state.q, state.modal_load, state.previous_load,
                    geo.rows, geo.rows_dx, track.rail.weight, track.rail.eigenvalues)
            want = raw.modal_step(*args, force.copy(), H, hp, *track.gains(H, hp), 2)
            got = state_kernel(*args, force, H, hp)
            reference = kernels.modal_step_numpy(*args, force, H, hp)
            assert len(got) == 4
            load = np.max(np.abs(reference[1]))
            scales = (np.max(np.abs(reference[0])), load, load / H, load)  # q, g, rate, qdot
            for a, b, c, scale in zip(got, want[:4], reference[:4], scales, strict=True):
                assert not a.flags.writeable
                assert np.array_equal(a, b)
                assert np.max(np.abs(a - c)) <= 1e-13 * scale


@pytest.mark.parametrize("numba", ["0", "1"])
def test_repeated_pass_state_equals_the_direct_step_bit_for_bit(ci_track, monkeypatch, numba):
    """Over three steps iterated like the master: the state of the last (repeated) pass, a
    ``_PendingTrackState``, against the same step taken as a first pass (the track's kept
    forms dropped) from the same start state with the same end positions (those of the kept
    step) and forces: every
    field equal bit for bit (the modal arrays computed by the deferred state kernel or numpy,
    the forces, force rates and speeds), its arrays read-only, its copy a plain TrackState
    with the same values; the direct state, made by ``_new_state``, is read-only and equals
    its own copy."""
    core = _core(ci_track, monkeypatch, numba)
    track = core.setup().track
    for k in range(1, 4):
        saved = core.snapshot()
        for _ in _passes(core, k):
            pass
        pending = core._run.state
        assert type(pending) is _PendingTrackState
        start = saved["runtime"].state
        # the kept step's positions (pass 0's, 2e-15 m off: the repeated passes are that step)
        x, force = np.array(pending.x), core._run.force.copy()
        track._plans.clear()
        direct, _ = track.step(start, x, force, H)
        assert type(direct) is TrackState
        assert direct.frozen
        for name in FIELDS:
            got, want = getattr(pending, name), getattr(direct, name)
            assert np.array_equal(got, want), name
            if isinstance(got, np.ndarray):
                assert not got.flags.writeable, name
        copied = pending.copy()
        assert type(copied) is TrackState
        for name in FIELDS:
            assert np.array_equal(getattr(copied, name), getattr(direct, name)), name
            assert np.array_equal(getattr(direct.copy(), name), getattr(direct, name)), name
