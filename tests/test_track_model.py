"""Track-ground FE model: parameters, elements, assembly invariants, statics, receptance.

Reference values are analytical (Timoshenko beam theory, rigid-body motion, component masses)
or independent computations (direct sparse solves). Tolerances are stated where they are used.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg as sl
import scipy.sparse.linalg as sla
from railcosim_fmus.track_ground import (
    BallastParameters,
    MeshParameters,
    PadParameters,
    ParameterError,
    RailParameters,
    SleeperParameters,
    SoilLayer,
    SubsoilParameters,
    TrackParameters,
    assemble,
)
from railcosim_fmus.track_ground.assembly import assemble_free_rail, ballast_area
from railcosim_fmus.track_ground.elements import plane_strain_elasticity, quad4, timoshenko_beam
from railcosim_fmus.track_ground.receptance import rail_load_vector, unreduced_receptance

WHEEL_LOAD = 18.25e3 * 9.81 / 2  # N, half the paper's axle load (Table 1)


# --- parameters -----------------------------------------------------------------------------

@pytest.mark.parametrize("factory, field, value", [
    (lambda v: RailParameters(mass_per_length=v), "rail.mass_per_length", -1.0),
    (lambda v: RailParameters(youngs_modulus=v), "rail.youngs_modulus", float("nan")),
    (lambda v: RailParameters(poissons_ratio=v), "rail.poissons_ratio", 0.5),
    (lambda v: PadParameters(stiffness=v), "pad.stiffness", 0.0),
    (lambda v: PadParameters(damping=v), "pad.damping", -3.0),
    (lambda v: SleeperParameters(spacing=v), "sleeper.spacing", 0.0),
    (lambda v: SleeperParameters(rail_share=v), "sleeper.rail_share", 1.5),
    (lambda v: BallastParameters(elements=v), "ballast.elements", 0),
    (lambda v: BallastParameters(depth=v), "ballast.depth", float("inf")),
    (lambda v: SoilLayer(thickness=v, youngs_modulus=1e8), "soil layer.thickness", -4.0),
    (lambda v: SoilLayer(thickness=4.0, youngs_modulus=1e8, poissons_ratio=v),
     "soil layer.poissons_ratio", 0.5),
    (lambda v: SubsoilParameters(sides=v), "subsoil.sides", "sticky"),
    (lambda v: SubsoilParameters(layers=v), "subsoil.layers", ()),
    (lambda v: MeshParameters(bays=v), "mesh.bays", 0),
    (lambda v: MeshParameters(rail_elements_per_bay=v), "mesh.rail_elements_per_bay", 2.5),
    (lambda v: MeshParameters(rail_ends=v), "mesh.rail_ends", "welded"),
])
def test_invalid_parameters_name_field_and_value(factory, field, value):
    with pytest.raises(ParameterError) as err:
        factory(value)
    assert field in str(err.value)
    assert repr(value) in str(err.value) or str(value) in str(err.value)


def test_sleeper_support_wider_than_spacing_is_refused():
    with pytest.raises(ParameterError, match="support_width"):
        SleeperParameters(spacing=0.25, support_width=0.29)


def test_paper_cases():
    stiff, soft, rigid = (TrackParameters.paper(g) for g in ("stiff", "soft", "rigid"))
    assert stiff.subsoil.layers[1].youngs_modulus == 1.2e9  # Section 4
    assert soft.subsoil.layers[1].youngs_modulus == 1.2e7
    assert stiff.subsoil.layers[0].youngs_modulus == soft.subsoil.layers[0].youngs_modulus == 8e7
    assert stiff.subsoil.depth == soft.subsoil.depth == 8.0
    assert not rigid.subsoil.enabled
    assert stiff.track_length == pytest.approx(65.0)  # 100 bays of 0.65 m
    assert stiff.sleeper_position(30) == pytest.approx(29.5 * 0.65)
    with pytest.raises(ParameterError, match="sleeper index"):
        stiff.sleeper_position(101)
    with pytest.raises(ParameterError, match="subsoil"):
        TrackParameters.paper("marsh")


# --- elements -------------------------------------------------------------------------------

def _simply_supported_beam(n_elements: int, length: float, rail: RailParameters) -> np.ndarray:
    """First five natural frequencies (Hz) of a pinned-pinned beam of ``n_elements``."""
    le = length / n_elements
    ke, me = timoshenko_beam(le, rail.bending_stiffness, rail.shear_stiffness,
                             rail.mass_per_length, rail.rotary_inertia_per_length)
    n = 2 * n_elements + 2
    K = np.zeros((n, n))
    M = np.zeros((n, n))
    for e in range(n_elements):
        d = slice(2 * e, 2 * e + 4)
        K[d, d] += ke
        M[d, d] += me
    free = [i for i in range(n) if i not in (0, 2 * n_elements)]
    w2 = sl.eigh(K[np.ix_(free, free)], M[np.ix_(free, free)], eigvals_only=True)
    return np.sqrt(w2[:5]) / (2 * math.pi)


def _timoshenko_pinned_frequencies(length: float, rail: RailParameters) -> np.ndarray:
    """Exact Rayleigh-Timoshenko frequencies of a pinned-pinned beam, lower branch (Hz).

    With w = W sin(kx), theta = T cos(kx), k = n pi / L in m w'' = kGA (w'' - theta') and
    mu theta'' = EI theta'' + kGA (w' - theta):
    (kGA k^2 - m w^2)(EI k^2 + kGA - mu w^2) - (kGA k)^2 = 0.
    """
    m, mu = rail.mass_per_length, rail.rotary_inertia_per_length
    EI, kGA = rail.bending_stiffness, rail.shear_stiffness
    out = []
    for n in range(1, 6):
        k = n * math.pi / length
        a = m * mu
        b = -(m * (EI * k * k + kGA) + mu * kGA * k * k)
        c = kGA * k * k * (EI * k * k + kGA) - (kGA * k) ** 2
        out.append(math.sqrt((-b - math.sqrt(b * b - 4 * a * c)) / (2 * a)) / (2 * math.pi))
    return np.array(out)


def test_timoshenko_beam_frequencies_and_convergence_rate():
    rail = RailParameters()
    length = 2.0  # m: short enough that shear and rotary inertia matter (mode 5 at 1.9 kHz)
    exact = _timoshenko_pinned_frequencies(length, rail)
    # The shear terms matter: Euler-Bernoulli would give mode 5 some 40 % higher.
    eb5 = (5 * math.pi / length) ** 2 * math.sqrt(rail.bending_stiffness
                                                 / rail.mass_per_length) / (2 * math.pi)
    assert eb5 > 1.3 * exact[4]
    errors = {n: np.abs(_simply_supported_beam(n, length, rail) - exact) / exact
              for n in (12, 24, 48)}
    # 48 elements of 4.2 cm (19 per wavelength of mode 5): within 0.5 % for modes 1-5.
    assert errors[48].max() < 5e-3, errors[48]
    # Rate: the interdependent-interpolation element converges as h^2 in frequency (its
    # deflection interpolation tends to linear where shear dominates); assert the slope.
    rates = np.log2(errors[24] / errors[48])
    assert np.all(np.abs(rates - 2.0) < 0.15), rates


def test_timoshenko_element_is_exact_in_statics():
    """A cantilever of one element under a tip load deflects P L^3/(3EI) + P L/(kGA)."""
    rail = RailParameters()
    L, P = 0.65, 1e4
    K, _ = timoshenko_beam(L, rail.bending_stiffness, rail.shear_stiffness,
                           rail.mass_per_length, rail.rotary_inertia_per_length)
    u = np.linalg.solve(K[2:, 2:], np.array([P, 0.0]))
    exact = P * L**3 / (3 * rail.bending_stiffness) + P * L / rail.shear_stiffness
    assert u[0] == pytest.approx(exact, rel=1e-12)


def test_quad4_patch_rigid_motion_and_mass():
    """Bilinear quad: rigid translations and rotation cost no energy; mass sums to rho t A."""
    xz = np.array([[0.0, 0.0], [0.4, 0.0], [0.45, 0.3], [-0.05, 0.35]])
    K, M = quad4(xz, plane_strain_elasticity(8e7, 0.3), 2000.0, 1.5)
    tx = np.tile([1.0, 0.0], 4)
    tz = np.tile([0.0, 1.0], 4)
    rot = np.column_stack([-xz[:, 1], xz[:, 0]]).ravel()
    scale = np.abs(K).max()
    for mode in (tx, tz, rot):
        assert np.abs(K @ mode).max() < 1e-9 * scale
    area = 0.5 * abs(np.dot(xz[:, 0], np.roll(xz[:, 1], -1)) - np.dot(xz[:, 1],
                                                                      np.roll(xz[:, 0], -1)))
    assert tx @ M @ tx == pytest.approx(2000.0 * 1.5 * area, rel=1e-12)
    assert np.allclose(K, K.T) and np.all(np.linalg.eigvalsh(K) > -1e-6 * scale)


# --- assembly invariants --------------------------------------------------------------------

@pytest.fixture(scope="module", params=["rigid", "stiff"])
def small_system(request):
    return assemble(TrackParameters.paper(request.param, mesh=MeshParameters(bays=12)))


def test_matrices_symmetric(small_system):
    for A in (small_system.M, small_system.C, small_system.K):
        scale = abs(A).max()
        assert abs(A - A.T).max() <= 1e-12 * scale


def test_total_mass_equals_sum_of_components(small_system):
    p = small_system.params
    bays = p.mesh.bays
    rail = p.rail.mass_per_length * p.track_length
    sleepers = bays * p.sleeper.mass_per_rail
    # Ballast pyramid volume by independent quadrature of the area law, per rod.
    z = np.linspace(0.0, p.ballast.depth, 20001)
    area = ballast_area(p, z)
    volume = np.sum(0.5 * (area[1:] + area[:-1]) * np.diff(z))
    ballast = bays * p.ballast.density * volume
    soil = 0.0
    if p.subsoil.enabled:
        soil = sum(layer.density * layer.thickness for layer in p.subsoil.layers) \
            * p.track_length * p.subsoil.width
    expected = rail + sleepers + ballast + soil
    # 1e-6: trapezoidal quadrature of the piecewise quadratic area on 20000 intervals (error
    # below 1e-8 of the ballast mass); everything else is exact.
    assert small_system.total_mass() == pytest.approx(expected, rel=1e-6)


def test_free_rail_has_no_rigid_body_energy():
    p = TrackParameters.paper("rigid", mesh=MeshParameters(bays=6))
    K, _, x = assemble_free_rail(p)
    translation = np.zeros(2 * x.size)
    translation[0::2] = 1.0
    rotation = np.zeros(2 * x.size)
    rotation[0::2] = x
    rotation[1::2] = 1.0  # theta = dw/dx = 1
    scale = abs(K).max()
    assert np.abs(K @ translation).max() < 1e-9 * scale
    assert np.abs(K @ rotation).max() < 1e-9 * scale


def test_mesh_sizes_of_the_paper_case():
    system = assemble(TrackParameters.paper("stiff"))
    p = system.params
    rail_nodes = (p.mesh.bays - 1) * 4 + 2 * 2 + 1
    assert system.mesh.rail_x.size == rail_nodes
    assert np.allclose(system.mesh.rail_x[system.mesh.sleeper_rail_node], system.mesh.sleeper_x)
    # About 7,400 free dofs, the size the brief calls the paper mesh.
    assert 7000 < system.n_dofs < 8000


def test_odd_rail_elements_per_bay_keep_a_node_on_every_sleeper():
    system = assemble(TrackParameters.paper("rigid",
                                            mesh=MeshParameters(bays=5, rail_elements_per_bay=3)))
    assert np.allclose(system.mesh.rail_x[system.mesh.sleeper_rail_node],
                       system.mesh.sleeper_x)


# --- statics --------------------------------------------------------------------------------

def _static_deflection(system, x):
    f = rail_load_vector(system, x)
    u = sla.spsolve(system.K.tocsc(), WHEEL_LOAD * f)
    return float(f @ u), u


def test_rigid_base_static_deflection_matches_series_springs():
    """On a rigid base, a very stiff rail shares the load over many sleepers; with only one
    bay the load path is rail -> pad -> ballast column in series, which is checked exactly."""
    p = TrackParameters.paper("rigid", mesh=MeshParameters(bays=1, rail_ends="free"))
    system = assemble(p)
    w, u = _static_deflection(system, p.sleeper_position(1))
    # Ballast column: springs in series of E * int dz / A.
    z = np.linspace(0.0, p.ballast.depth, 20001)
    inv_area = 1.0 / ballast_area(p, z)
    compliance = np.sum(0.5 * (inv_area[1:] + inv_area[:-1]) * np.diff(z)) / \
        p.ballast.youngs_modulus
    expected = WHEEL_LOAD * (1.0 / p.pad.stiffness + compliance)
    assert w == pytest.approx(expected, rel=1e-6)


def test_stiff_versus_soft_static_deflection(capsys):
    results = {}
    for ground in ("stiff", "soft"):
        p = TrackParameters.paper(ground, mesh=MeshParameters(bays=40))
        results[ground], _ = _static_deflection(assemble(p), p.sleeper_position(20))
    with capsys.disabled():
        print(f"\nstatic rail deflection under {WHEEL_LOAD / 1e3:.1f} kN (40 bays): "
              f"stiff {results['stiff'] * 1e3:.3f} mm, soft {results['soft'] * 1e3:.3f} mm")
    assert results["soft"] > 1.5 * results["stiff"]


def test_soil_settles_under_the_load_and_not_at_the_base():
    p = TrackParameters.paper("stiff", mesh=MeshParameters(bays=20))
    system = assemble(p)
    _, u = _static_deflection(system, p.sleeper_position(10))
    surface = system.soil_surface()[1] @ u
    assert surface.max() > 0  # downward under the load
    assert np.argmax(surface) == pytest.approx(np.argmin(np.abs(system.mesh.soil_x
                                                                - p.sleeper_position(10))),
                                               abs=1)


# --- receptance of the unreduced model ------------------------------------------------------

def test_rigid_base_resonances():
    """UIC60 on 0.65 m spacing: pinned-pinned resonance 900-960 Hz (Timoshenko theory gives
    about 912 Hz for kappa = 0.34 over a pinned span); full-track resonance below 300 Hz."""
    p = TrackParameters.paper("rigid", mesh=MeshParameters(bays=30))
    system = assemble(p)
    x = p.sleeper_position(15)
    f = np.arange(700.0, 1200.0, 5.0)
    mid = np.abs(unreduced_receptance(system, f, x + 0.325, x + 0.325))
    f_pp = f[np.argmax(mid)]
    assert 900.0 <= f_pp <= 960.0, f_pp
    fl = np.arange(10.0, 300.0, 5.0)
    low = np.abs(unreduced_receptance(system, fl, x, x))
    k = int(np.argmax(low))
    assert 0 < k < fl.size - 1  # an interior peak: the track resonance
    assert low[k] > 1.5 * low[0]


def test_track_stiffness_in_the_swedish_range():
    """Static track stiffness per wheel on the paper's stiff ground: 50-150 kN/mm is the
    range measured on Swedish lines (Berggren 2009, PhD thesis KTH); the model sits in it."""
    p = TrackParameters.paper("stiff", mesh=MeshParameters(bays=40))
    w, _ = _static_deflection(assemble(p), p.sleeper_position(20))
    stiffness = WHEEL_LOAD / w / 1e6  # kN/mm
    assert 50.0 < stiffness < 150.0, stiffness


def test_unreduced_receptance_static_limit_and_bad_position():
    p = TrackParameters.paper("rigid", mesh=MeshParameters(bays=10))
    system = assemble(p)
    x = p.sleeper_position(5)
    h0 = unreduced_receptance(system, np.array([0.0]), x, x)[0]
    w, _ = _static_deflection(system, x)
    assert h0.real == pytest.approx(w / WHEEL_LOAD, rel=1e-12)
    with pytest.raises(ValueError, match="outside the modelled track"):
        rail_load_vector(system, -0.1)


def test_rail_ends_pinned_reduce_end_deflection():
    free = TrackParameters.paper("rigid", mesh=MeshParameters(bays=6))
    pinned = replace(free, mesh=MeshParameters(bays=6, rail_ends="pinned"))
    w_free, _ = _static_deflection(assemble(free), 0.0)
    w_pinned, _ = _static_deflection(assemble(pinned), 0.0)
    assert w_pinned == pytest.approx(0.0, abs=1e-15)
    assert w_free > 0
