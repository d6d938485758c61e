"""Unreduced FE reference (railcosim.reference.unreduced) and the modal truncation error it
measures: load vectors, statics, Newmark convergence, modal vs unreduced within 2 % at the
default cut-off, and the truncation error falling as the cut-off rises."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from railcosim_fmus.track_ground.fmu_core import load_modal_model
from railcosim_fmus.track_ground.modal import ModalParameters
from railcosim_fmus.track_ground.receptance import rail_load_vector
from railcosim_fmus.vehicle.parameters import x2000_parameters
from reference_support import LEAD_IN

from railcosim.irregularity import default_profile_path
from railcosim.reference import (
    ProbePoints,
    RailSurface,
    ReferenceCase,
    solve_monolithic,
    solve_unreduced,
)
from railcosim.reference.metrics import relative_differences, series_error, summary
from railcosim.reference.monolithic import MonolithicSettings, MonolithicSolver
from railcosim.reference.unreduced import RailLoads, UnreducedSettings, UnreducedSolver

# slow: unreduced Newmark runs of the CI case
pytestmark = pytest.mark.slow

QUANTITIES = ("peak_force", "rms_force[1]", "rms_force[2]", "peak_rail_displacement",
              "peak_sleeper_acceleration")


def test_rail_load_vectors_equal_the_receptance_module(ci_track):
    """RailLoads keeps N(x)^T as 4 entries; densified it is rail_load_vector (exactly)."""
    _, _, system, _ = ci_track("stiff")
    loads = RailLoads(system)
    x = np.array([0.0, 0.3, 9.425, 9.51, system.params.track_length])
    dense = loads.vectors(x)
    for row, xi in zip(dense, x, strict=True):
        assert np.array_equal(row, rail_load_vector(system, float(xi)))


def test_initial_state_is_the_static_deflection_of_both_models(ci_track):
    """Both references start from statics: the unreduced rail deflection under the static
    wheel loads (direct sparse solve) equals the modal one (modes + static correction)
    within 1e-9 relative, and the unreduced start has zero acceleration (equilibrium)."""
    _, params, system, model = ci_track("stiff")
    case = ReferenceCase(vehicle=x2000_parameters(2), track=params, stop_time=0.01,
                         output_interval=1e-3, first_wheel_position=5.9023,
                         probes=ProbePoints(15, 9.75, 9.5))
    unreduced = UnreducedSolver(case, system)
    modal = MonolithicSolver(case, model)
    u_state, m_state = unreduced.initial_state(), modal.initial_state()
    a = unreduced.snapshot(u_state)
    b = modal.snapshot(m_state)
    assert np.allclose(a.rail_deflection, b.rail_deflection, rtol=1e-9, atol=0)
    assert np.allclose(a.force, case.vehicle.static_wheel_load, rtol=1e-12, atol=0)
    residual = system.K @ u_state.u - unreduced.loads.vectors(a.x).T @ a.force
    assert np.max(np.abs(residual)) <= 1e-9 * np.max(np.abs(a.force))
    assert np.max(np.abs(a.probes["sleeper"][2])) == 0.0


def test_modal_equals_unreduced_within_two_percent(reference_study):
    """Default modal settings (cut-off 2000 Hz, soil cut-off 100 Hz with shifted soil
    vectors), CI case with irregularity: the monolithic modal and the unreduced FE solution
    (Newmark 1e-5 s) agree within 2 % on peak and RMS contact force, peak rail displacement
    above the probe sleeper and peak sleeper acceleration (measured: forces and displacement
    within 0.4 %, sleeper acceleration 0.5 %)."""
    modal = summary(reference_study.monolithic("default"), lead_in=LEAD_IN)
    full = summary(reference_study.unreduced("default"), lead_in=LEAD_IN)
    differences = relative_differences(modal, full)
    for name in QUANTITIES:
        assert abs(differences[name]) <= 0.02, (name, differences[name])


@pytest.fixture(scope="module")
def cutoff_study(ci_track, track_cache_root):
    """Rigid-base 30-bay CI track, default irregularity, 0.03 s from x = 5.9023 m: unreduced
    solutions at Newmark steps 5e-6 and 2.5e-6, monolithic modal solutions at cut-offs 500,
    1000, 2000 and 4000 Hz (each model reduced once into the shared cache)."""
    _, params, system, _ = ci_track("rigid")
    case = ReferenceCase(vehicle=x2000_parameters(2), track=params, stop_time=0.03,
                         output_interval=1e-4, first_wheel_position=5.9023,
                         surface=RailSurface.from_csv(default_profile_path()),
                         probes=ProbePoints(15, 9.75, 9.5))
    full = {h: solve_unreduced(case, UnreducedSettings(step=h), system=system, write_mat=False)
            for h in (5e-6, 2.5e-6)}
    cutoffs = (500.0, 1000.0, 2000.0, 4000.0)
    modal = {}
    for cutoff in cutoffs:
        c = replace(case, modal=ModalParameters(cutoff=cutoff))
        model = load_modal_model(c.track, c.modal, track_cache_root / "modal")
        modal[cutoff] = solve_monolithic(c, MonolithicSettings(max_step=2.5e-5), model=model,
                                         write_mat=False)
    return cutoffs, modal, full


NAMES = ("vehicle.contact[1].force", "vehicle.contact[2].force",
         "track.probe.rail_at_sleeper.z", "track.probe.sleeper.az")


@pytest.mark.parametrize("name", NAMES)
def test_modal_truncation_error_falls_as_the_cutoff_rises(cutoff_study, name):
    """The truncation error (max |modal - unreduced| / max |unreduced| over the run) falls
    strictly from 500 to 1000, 2000 and 4000 Hz for the signals of the compared quantities:
    both contact forces, the rail displacement above and the acceleration of the probe
    sleeper (measured 2e-2 -> 3e-3 -> 2e-3 -> 1e-3 for the force). Peak values alone do not
    fall monotonically (one sample each; nor does the sleeper displacement's error between
    1000 and 2000 Hz on this short run), see the README. The unreduced reference is step-
    converged for this purpose: its change between 5e-6 and 2.5e-6 s is below half the
    smallest truncation error measured."""
    cutoffs, modal, full = cutoff_study
    reference = full[2.5e-6]
    errors = np.array([series_error(modal[c], reference, name) for c in cutoffs])
    assert np.all(np.diff(errors) < 0), errors
    newmark_change = series_error(full[5e-6], reference, name)
    assert newmark_change < 0.5 * errors[-1], (newmark_change, errors)
