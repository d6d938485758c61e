"""Segmented Craig-Bampton reduction of the soil (fmus/track_ground/segments.py) against the
unreduced FE model of the same parameters.

References: statics from a direct sparse solve of the full system; receptances from the
full system's frequency-domain solve (``receptance.rail_load_vector`` on each system, one
sparse LU per frequency for both load points).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from railcosim_fmus.track_ground import MeshParameters, ParameterError, TrackParameters, assemble
from railcosim_fmus.track_ground.receptance import rail_load_vector, unreduced_receptance
from railcosim_fmus.track_ground.segments import (
    SegmentSettings,
    reduce_segments,
    segment_reduction,
)


def _track(ground: str, bays: int, fine: bool = False) -> TrackParameters:
    mesh = MeshParameters(bays=bays, soil_elements_per_wavelength=6.0 if fine else 0.0)
    return TrackParameters.paper(ground, mesh=mesh)


@pytest.fixture(scope="module")
def stiff16():
    p = _track("stiff", 16)
    system = assemble(p)
    return p, system, segment_reduction(system, SegmentSettings(segment_bays=5))


def _rail_loads(system, p, sleepers):
    return np.column_stack([rail_load_vector(system, p.sleeper_position(k)) for k in sleepers])


def test_static_response_to_loads_on_kept_dofs_is_exact(stiff16):
    """Craig-Bampton with static constraint modes spans the exact static response to any load
    on the kept dofs: rail loads and a load on the soil surface (16 bays = 3 segments of 5 +
    one of 1, the last one short)."""
    p, system, red = stiff16
    r = red.system
    assert red.segments == 4
    f_full = _rail_loads(system, p, (2, 8, 15))
    f_red = _rail_loads(r, p, (2, 8, 15))
    u_full = sla.splu(system.K.tocsc()).solve(f_full)
    u_red = sla.splu(r.K.tocsc()).solve(f_red)
    scale = np.abs(u_full).max()
    # round-off of two sparse solves and the projection: 1e-10 of the largest displacement
    assert np.abs(red.basis @ u_red - u_full).max() < 1e-10 * scale
    # every observation operator reads the same static field
    for name in ("rail_above_sleeper", "sleepers", "ballast_bottom"):
        a = getattr(system, name)() @ u_full
        b = getattr(r, name)() @ u_red
        assert np.abs(a - b).max() < 1e-10 * scale, name
    x_full, surf_full = system.soil_surface()
    x_red, surf_red = r.soil_surface()
    np.testing.assert_array_equal(x_full, x_red)
    assert np.abs(surf_full @ u_full - surf_red @ u_red).max() < 1e-10 * scale
    # the kinetic energy of a static field: u^T M u, reduced and full (the mass seen by it)
    m_full = np.einsum("ij,ij->j", u_full, system.M @ u_full)
    m_red = np.einsum("ij,ij->j", u_red, r.M @ u_red)
    np.testing.assert_allclose(m_red, m_full, rtol=1e-9)


def test_rail_dofs_stay_physical(stiff16):
    p, system, red = stiff16
    w_full, t_full = system.rail_dofs()
    w_red, t_red = red.system.rail_dofs()
    np.testing.assert_array_equal(red.kept[w_red[w_red >= 0]], w_full[w_full >= 0])
    np.testing.assert_array_equal(red.kept[t_red[t_red >= 0]], t_full[t_full >= 0])


def test_rigid_base_is_returned_unchanged():
    system = assemble(_track("rigid", 6))
    assert reduce_segments(system, SegmentSettings()) is system


@pytest.mark.parametrize("field, value", [("segment_bays", 0), ("segment_bays", 2.5),
                                          ("cutoff", -1.0), ("cutoff", float("nan")),
                                          ("shifts", (1.0, -2.0)), ("shifts", "a")])
def test_bad_settings_are_refused_by_name(field, value):
    with pytest.raises(ParameterError, match=f"segments.{field}"):
        SegmentSettings(**{field: value})


def test_stiff_receptance_matches_full_model(stiff16):
    p, system, red = stiff16
    f = np.array([10.0, 60.0, 150.0, 300.0, 700.0])
    x = p.sleeper_position(8)
    hf = unreduced_receptance(system, f, x, x)
    hr = unreduced_receptance(red.system, f, x, x)
    assert (np.abs(hr - hf) / np.abs(hf)).max() < 0.01
    assert sp.issparse(red.system.K)
