"""Segmented Craig-Bampton reduction of the soil (fmus/track_ground/segments.py) against the
unreduced FE model of the same parameters.

References: statics from a direct sparse solve of the full system; receptances from the
full system's frequency-domain solve (``receptance.rail_load_vector`` on each system, one
sparse LU per frequency for both load points).
"""

from __future__ import annotations

from dataclasses import replace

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

#: worst receptance error of ``test_soft_fine_mesh_receptance_per_band`` (12 bays): measured
#: 2.05 % (40-80 Hz; 0.36 / 2.05 / 1.65 / 0.03 % per band; 16 bays gave 1.44 % at twice the CPU)
SOFT12_WORST = 0.0235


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


BANDS = ((5.0, 40.0), (40.0, 80.0), (80.0, 400.0), (400.0, 1000.0))


def _band_errors(p, system, reduced, frequencies, middle):
    """Worst relative error per band of three rail receptances of ``reduced`` against
    ``system``: point receptances above sleeper ``middle`` and at the next midspan, and the
    transfer from the first to the midspan two bays on (against the geometric mean of the two
    point receptances, its natural scale: transfer receptances have deep minima). One sparse
    LU per frequency and system serves both load points."""
    a = p.sleeper_position(middle)
    b = a + 0.5 * p.sleeper.spacing
    c = p.sleeper_position(middle + 2) + 0.5 * p.sleeper.spacing

    def receptances(s):
        loads = np.column_stack([rail_load_vector(s, x) for x in (a, b)]).astype(complex)
        reads = np.column_stack([rail_load_vector(s, x) for x in (a, b, c)])
        K, C, M = (A.tocsc() for A in (s.K, s.C, s.M))
        out = []
        for f in frequencies:
            w = 2 * np.pi * f
            H = reads.T @ sla.splu(sp.csc_matrix(K + 1j * w * C - w * w * M)).solve(loads)
            out.append((H[0, 0], H[1, 1], H[2, 0]))
        return np.array(out)

    hf, hr = receptances(system), receptances(reduced)
    scale = np.abs(hf)
    scale[:, 2] = np.sqrt(np.abs(hf[:, 0] * hf[:, 1]))
    err = (np.abs(hr - hf) / scale).max(axis=1)
    return [err[(frequencies >= lo) & (frequencies <= hi)].max() for lo, hi in BANDS]


def test_receptance_above_sleeper_agrees_with_unreduced_receptance(stiff16):
    """The reduced system goes through ``receptance.unreduced_receptance`` unchanged."""
    p, system, red = stiff16
    f = np.array([10.0, 60.0, 150.0, 300.0, 700.0])
    x = p.sleeper_position(8)
    hf = unreduced_receptance(system, f, x, x)
    hr = unreduced_receptance(red.system, f, x, x)
    # measured 1.1e-6 (the segment reduction's error on stiff ground); 1e-3: any reduction
    # error of the defaults' size would pass, a wrong observation or load mapping would not
    assert (np.abs(hr - hf) / np.abs(hf)).max() < 1e-3
    assert sp.issparse(red.system.K)


def test_stiff_30_bays_receptance_per_band():
    """Default settings, 30-bay paper track on stiff ground: measured worst errors on 150
    frequencies 0.000 / 0.000 / 0.001 / 0.000 % per band (docs/track_segments.md); here on
    24 frequencies, asserted at 0.05 %, far inside the issue's 1 % (1.5 % in 80-400 Hz)."""
    p = _track("stiff", 30)
    system = assemble(p)
    reduced = reduce_segments(system, SegmentSettings())
    f = np.concatenate([np.linspace(5, 40, 6), np.linspace(44, 80, 5),
                        np.linspace(90, 400, 8), np.linspace(450, 1000, 5)])
    errors = _band_errors(p, system, reduced, f, 15)
    assert max(errors) < 5e-4, errors


@pytest.mark.slow
def test_soft_fine_mesh_receptance_per_band():
    """Default settings, soft ground with the soil mesh of 6 elements per shear wavelength at
    80 Hz, 12 bays (the 30-bay track is measured in docs/track_segments.md: 0.18 / 0.22 /
    1.23 / 0.02 % per band on 150 frequencies; the short track's ends raise the error). Here 12
    frequencies, asserted at the measured worst of this grid with a margin, and inside the
    issue's 3 % in every band. 8 s CPU (16 bays: 16 s, 66 s beside another test worker)."""
    p = _track("soft", 12, fine=True)
    system = assemble(p)
    red = segment_reduction(system, SegmentSettings())
    f = np.array([8.0, 23.0, 37.0, 47.0, 62.0, 77.0, 110.0, 190.0, 290.0, 390.0, 560.0, 900.0])
    errors = _band_errors(p, system, red.system, f, 5)
    print("soft 12 bays, worst error per band:", [f"{100 * e:.3f} %" for e in errors])
    assert max(errors) < SOFT12_WORST < 0.03, errors
    # far fewer dofs than the fine mesh (1,212 of 9,302)
    assert red.system.n_dofs < 0.15 * system.n_dofs


def test_hanging_sleeper_gap_operator_reads_the_same_closure():
    """A hanging sleeper's closure d = w_sleeper - w_ballast_top (supports.support_gap_operator)
    reads the same static field on the reduced system."""
    from railcosim_fmus.track_ground.sections import HangingSleeper, TrackSections
    from railcosim_fmus.track_ground.supports import support_gap_operator

    p = replace(_track("stiff", 10), sections=TrackSections(
        hanging_sleepers=(HangingSleeper(sleeper=5, gap=1e-3, residual_stiffness=5e6),)))
    system = assemble(p)
    red = segment_reduction(system, SegmentSettings(segment_bays=3))
    f_full = _rail_loads(system, p, (5,))
    f_red = _rail_loads(red.system, p, (5,))
    u_full = sla.splu(system.K.tocsc()).solve(f_full)
    u_red = sla.splu(red.system.K.tocsc()).solve(f_red)
    g_full = support_gap_operator(system) @ u_full
    g_red = support_gap_operator(red.system) @ u_red
    assert abs(g_full).max() > 0
    np.testing.assert_allclose(g_red, g_full, rtol=1e-9)


def test_segments_share_reductions_and_scale_with_length():
    """Identical segments (a uniform track: the end columns' dashpot dofs are kept like a cut
    line) share one interior reduction, and the reduced size is affine in the bays: every 9
    bays add the same dofs (no shifts: the vectors per segment do not depend on the
    length)."""
    settings = SegmentSettings(segment_bays=3, cutoff=300.0, shifts=())
    sizes = []
    for bays in (9, 18, 27):
        red = segment_reduction(assemble(_track("stiff", bays)), settings)
        assert red.distinct == 1
        assert red.segments == bays // 3
        sizes.append(red.system.n_dofs)
    assert sizes[2] - sizes[1] == sizes[1] - sizes[0] > 0
