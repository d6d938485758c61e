"""Speed paths of the direct track (railcosim_fmus.track_ground.direct, issue 15) against the
eager computation: the Radau step's outputs from the contacts' rows block and its end state
computed when first read (``_PendingDirectState``), the unit columns kept unstacked
(``_ColumnSet``), the compliance from the rows block. Reference: the same track with
``reuse=False`` (every (n,) array computed in the step, the outputs from the full state) and
plain numpy products of the stacked columns.

Tolerances, of each history's peak: SuperLU's solve of a block of right-hand sides is bit for
bit that of one right-hand side only for small blocks (measured: up to 4 at 16 bays, not 8),
and the eager path solves its unit columns in other blocks than the reused one (which solves a
step's new columns with the free response). That round-off is amplified in the velocities and
accelerations (u'' = 2 Re(sigma^2 y) cancels against the free response's, sigma ~ 2.4e4 / s):
the previous code's own reuse and eager paths differ by as much (measured there: u 4.7e-15,
rail_vz 2.5e-13, v 8.8e-13, a 5.2e-12, probes 1.4e-12 of peak; here: 3.5e-15, 3.1e-13,
8.5e-13, 5.4e-12, 1.5e-12)."""

from __future__ import annotations

import numpy as np
import pytest
from railcosim_fmus.track_ground import MeshParameters, TrackParameters, assemble
from railcosim_fmus.track_ground.direct import DirectState, DirectTrack, _ColumnSet

BAYS = 16
PROBES = {"sleeper": [7], "rail": [5.0], "soil_surface": [3]}
H = 1e-4


@pytest.fixture(scope="module")
def system():
    """16 bays on the paper's stiff ground (1,218 dofs)."""
    return assemble(TrackParameters.paper("stiff", mesh=MeshParameters(bays=BAYS)))


def _forces(i: int, passes: int, P: int) -> list[np.ndarray]:
    base = 8e4 + 2e3 * np.sin(0.3 * i + np.arange(P))
    return [base + 150.0 * k * np.cos(np.arange(P) + k) for k in range(passes)]


def _history(track: DirectTrack, steps: int, passes: int, P: int = 3
             ) -> dict[str, np.ndarray]:
    """A master-like run at 40 m/s: each step ``passes`` passes (same start, positions and h;
    other end forces), the compliance read after the first, the probes after the last."""
    x0 = 2.0 + 1.3 * np.arange(P)
    speed = np.full(P, 40.0)
    state = track.static_state(x0, np.full(P, 8e4), speed)
    out: dict[str, list[np.ndarray]] = {k: [] for k in
                                        ("z", "vz", "u", "v", "a", "probe", "dz", "dvz")}
    for i in range(steps):
        x = x0 + speed * H * (i + 1)
        for k, force in enumerate(_forces(i, passes, P)):
            new, outputs = track.step(state, x, force, H)
            if k == 0:
                d_z, d_vz = track.compliance(x, speed, H, H)
                out["dz"].append(d_z)
                out["dvz"].append(d_vz)
        out["z"].append(outputs.rail_z)
        out["vz"].append(outputs.rail_vz)
        out["probe"].append(np.concatenate([outputs.probes[g][q] for g in PROBES
                                            for q in ("z", "v", "a")]))
        state = new
        for name in ("u", "v", "a"):
            out[name].append(getattr(state, name))
    return {k: np.array(v) for k, v in out.items()}


def test_reused_radau_run_equals_the_eager_run(system):
    fast = _history(DirectTrack(system, probes=PROBES), 40, 3)
    eager = _history(DirectTrack(system, probes=PROBES, reuse=False), 40, 3)
    tolerance = {"z": 1e-13, "u": 1e-13, "dz": 1e-13, "dvz": 1e-13, "vz": 3e-12, "v": 5e-12,
                 "probe": 1e-11, "a": 3e-11}
    for name, values in eager.items():
        peak = np.abs(values).max()
        assert peak > 0, name
        np.testing.assert_allclose(fast[name], values, rtol=0, atol=tolerance[name] * peak,
                                   err_msg=name)


def _six_steps(track: DirectTrack) -> DirectState:
    x0, speed = np.array([3.0, 5.5]), np.array([40.0, 40.0])
    state = track.static_state(x0, np.array([8e4, 9e4]), speed)
    for i in range(6):
        state, _ = track.step(state, x0 + speed * H * (i + 1), np.array([8e4, 9e4]), H)
    return state


def test_repeated_pass_equals_a_fresh_step_and_defers_the_state(system):
    track = DirectTrack(system, probes=PROBES)
    state = _six_steps(track)
    x = state.x + 40.0 * H
    first, _ = track.step(state, x, np.array([8.1e4, 9.2e4]), H)
    solves = track.solves
    again, out = track.step(state, x, np.array([7.5e4, 9.9e4]), H)
    assert track.solves == solves  # nothing solved in a repeated pass
    assert again._values is None  # the (n,) state not computed by the pass
    assert again.frozen
    # a first pass with these forces on a track with the same history: bit for bit
    fresh = DirectTrack(system, probes=PROBES)
    start = _six_steps(fresh)
    assert np.array_equal(start.u, state.u) and np.array_equal(start.a, state.a)
    alone, out_alone = fresh.step(start, x, np.array([7.5e4, 9.9e4]), H)
    assert np.array_equal(out.rail_z, out_alone.rail_z)
    assert np.array_equal(out.rail_vz, out_alone.rail_vz)
    for name in ("u", "v", "a", "x", "force", "speed", "support_force"):
        assert np.array_equal(getattr(again, name), getattr(alone, name)), name
    for group in PROBES:
        for q in ("z", "v", "a"):
            assert np.array_equal(out.probes[group][q], out_alone.probes[group][q])
    # a copy is a plain, writeable DirectState with the same numbers
    copy = again.copy()
    assert type(copy) is DirectState and not copy.frozen
    assert np.array_equal(copy.u, again.u) and copy.previous_step == again.previous_step
    with pytest.raises(ValueError):
        again.u[0] = 1.0
    # the rail outputs equal those of the full state
    np.testing.assert_allclose(track.outputs(again).rail_z, out.rail_z, rtol=0,
                               atol=1e-13 * np.abs(out.rail_z).max())


def test_compliance_from_the_rows_block_is_affine_in_the_forces(system):
    """Two passes of one step differ by the compliance times the force change (exact to
    round-off: the Radau step is affine in the end forces)."""
    track = DirectTrack(system)
    P = 4
    x0, speed = 2.0 + 1.3 * np.arange(P), np.full(P, 40.0)
    state = track.static_state(x0, np.full(P, 8e4), speed)
    for i in range(8):
        state, _ = track.step(state, x0 + speed * H * (i + 1), np.full(P, 8e4), H)
    x = state.x + speed * H
    f1 = np.full(P, 8e4)
    f2 = f1 + np.array([300.0, -500.0, 200.0, 700.0])
    _, o1 = track.step(state, x, f1, H)
    _, o2 = track.step(state, x, f2, H)
    d_z, d_vz = track.compliance(x, (x - state.x) / H, H, H)
    np.testing.assert_allclose(o2.rail_z - o1.rail_z, d_z @ (f2 - f1), rtol=1e-9,
                               atol=1e-9 * np.abs(d_z @ (f2 - f1)).max())
    np.testing.assert_allclose(o2.rail_vz - o1.rail_vz, d_vz @ (f2 - f1), rtol=1e-9,
                               atol=1e-9 * np.abs(d_vz @ (f2 - f1)).max())


@pytest.mark.parametrize("dtype", [float, complex])
def test_column_set_products_equal_the_stacked_matrix(dtype):
    rng = np.random.default_rng(3)
    n, k = 500, 7
    stacked = rng.standard_normal((n, k)).astype(dtype)
    if dtype is complex:
        stacked = stacked + 1j * rng.standard_normal((n, k))
    columns = _ColumnSet(tuple(np.ascontiguousarray(stacked[:, j]) for j in range(k)), n,
                         dtype)
    c = rng.standard_normal(k) + (1j * rng.standard_normal(k) if dtype is complex else 0.0)
    expected = stacked @ c
    np.testing.assert_allclose(columns.dot(c), expected, rtol=0,
                               atol=1e-14 * np.abs(expected).max())
    index = np.array([4, 17, 3, 499])
    assert np.array_equal(columns.rows(index), stacked[index])
    empty = _ColumnSet((), n, dtype)
    assert np.array_equal(empty.dot(np.zeros(0)), np.zeros(n))
    assert empty.rows(index).shape == (4, 0)
