"""Tests of the wheel-rail contact module (railcosim_fmus.vehicle.contact): compression, the Hertz
law and
its linearised variant (force, tangent, inverse), and the contact-force Newton solve.

The Hertz constant from geometry is tested in test_vehicle_model.py.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from railcosim_fmus.vehicle.contact import (
    HertzLaw,
    LinearisedHertzLaw,
    contact_compression,
    solve_contact_forces,
)
from railcosim_fmus.vehicle.parameters import VehicleParameters, x2000_parameters

C_H = 9.88e10  # N/m^1.5, the X2000 value (rounded)
P_REF = 89.5e3  # N, about the X2000 static wheel load
COMPRESSIONS = np.array([1e-7, 3.3e-6, 2.5e-5, 6.2e-5, 4e-4])  # m, 0.003 to 200 times P_REF
LAWS = [HertzLaw(C_H), LinearisedHertzLaw(C_H, P_REF)]


# ---------------------------------------------------------------------------- compression
def test_compression_is_wheel_minus_rail_minus_irregularity():
    wheel, rail, irregularity = 1.0e-4, 2.0e-5, 3.0e-5
    # a wheel moving down presses in; a rail (or a dip of its surface) moving down relieves
    assert contact_compression(wheel, rail, irregularity) == (wheel - rail) - irregularity
    assert contact_compression(wheel, rail) == wheel - rail
    assert contact_compression(wheel, rail, irregularity) == pytest.approx(5.0e-5, rel=1e-15)
    assert contact_compression(wheel, rail + 1e-6, irregularity) < \
        contact_compression(wheel, rail, irregularity)
    assert contact_compression(wheel, rail, irregularity + 1e-6) < \
        contact_compression(wheel, rail, irregularity)


def test_compression_is_vectorised_over_wheels_and_stages():
    rng = np.random.default_rng(3)
    wheel, rail, irregularity = (1e-4 * rng.standard_normal((3, 2)) for _ in range(3))
    compression = contact_compression(wheel, rail, irregularity)
    assert compression.shape == (3, 2)
    for index in np.ndindex(3, 2):
        # element by element the same arithmetic, to the bit
        assert compression[index] == contact_compression(
            float(wheel[index]), float(rail[index]), float(irregularity[index]))
    assert contact_compression(list(wheel[0]), list(rail[0])).shape == (2,)


# ---------------------------------------------------------------------------- Hertz law
def test_hertz_force_against_the_closed_form():
    law = HertzLaw(C_H)
    expected = np.array([C_H * d * math.sqrt(d) for d in COMPRESSIONS])
    # delta**1.5 and delta*sqrt(delta) round differently: a few ulp apart, no more
    np.testing.assert_allclose(law.force(COMPRESSIONS), expected, rtol=4e-15, atol=0)
    # the inverse: F(delta(P)) = P (round trip through (P/C_H)**(2/3) and **1.5, a few ulp)
    loads = np.array([1.0, 1e3, P_REF, 1e6])
    np.testing.assert_allclose(law.force(law.compression_at_load(loads)), loads, rtol=1e-14)
    # the tangent written in the load is the tangent at delta(P)
    np.testing.assert_allclose(law.stiffness_at_load(loads),
                               law.tangent(law.compression_at_load(loads)), rtol=1e-14)


@pytest.mark.parametrize("law", LAWS, ids=["hertz", "linearised"])
def test_no_force_and_no_stiffness_in_tension(law):
    lift = [-1e-3, -1e-9, -0.0] if isinstance(law, HertzLaw) else \
        [-1e-3, law.reference_compression - law.reference_load / law.stiffness - 1e-12]
    assert np.all(law.force(lift) == 0.0)
    assert np.all(law.tangent(lift) == 0.0)
    assert HertzLaw(C_H).force(0.0) == 0.0 and HertzLaw(C_H).tangent(0.0) == 0.0


@pytest.mark.parametrize("law", LAWS, ids=["hertz", "linearised"])
def test_tangent_against_a_central_difference(law):
    """Step h = 1e-4 delta. Hertz: truncation F''' h^2/6 relative to F' is (h/delta)^2 / 24 =
    4e-10, round-off eps F / (h F') = eps (delta/h) / 1.5 = 1.5e-12; the linearised law is
    linear where F > 0, so only round-off (same size). Tolerance 1e-9 covers both."""
    delta = COMPRESSIONS
    h = 1e-4 * delta
    difference = (law.force(delta + h) - law.force(delta - h)) / (2.0 * h)
    np.testing.assert_allclose(law.tangent(delta), difference, rtol=1e-9, atol=0)


@pytest.mark.parametrize("law", LAWS, ids=["hertz", "linearised"])
def test_laws_are_vectorised(law):
    delta = COMPRESSIONS.reshape(5, 1) * np.array([[1.0, -1.0, 0.5]])  # (5, 3), some in tension
    force, tangent = law.force(delta), law.tangent(delta)
    assert force.shape == tangent.shape == (5, 3)
    for index in np.ndindex(5, 3):
        assert force[index] == law.force(float(delta[index]))
        assert tangent[index] == law.tangent(float(delta[index]))
    loads = np.full((2, 2), P_REF)
    assert np.shape(law.compression_at_load(loads)) == np.shape(law.stiffness_at_load(loads)) \
        == (2, 2)


def test_linearised_law_is_the_hertz_tangent_at_the_reference_load():
    hertz, linear = HertzLaw(C_H), LinearisedHertzLaw(C_H, P_REF)
    assert linear.reference_compression == hertz.compression_at_load(P_REF)
    assert linear.stiffness == hertz.tangent(linear.reference_compression)
    assert linear.force(linear.reference_compression) == P_REF
    assert linear.compression_at_load(P_REF) == linear.reference_compression
    assert linear.stiffness_at_load(2.0 * P_REF) == linear.stiffness
    # second order contact with the Hertz law: F_H - F_lin = F''/2 d^2 (1 + O(d/delta))
    d = 1e-3 * linear.reference_compression
    curvature = 0.75 * C_H / math.sqrt(linear.reference_compression)
    gap = hertz.force(linear.reference_compression + d) - linear.force(
        linear.reference_compression + d)
    assert gap == pytest.approx(0.5 * curvature * d**2, rel=2e-3)


def test_vehicle_parameters_choose_the_law():
    p = x2000_parameters(2)
    assert p.contact_law == HertzLaw(p.hertz_constant)
    linear = replace(p, linearised_contact=True).contact_law
    assert linear == LinearisedHertzLaw(p.hertz_constant, p.static_wheel_load)
    assert linear.stiffness == p.linearised_contact_stiffness
    assert linear.reference_compression == p.static_compression


@pytest.mark.parametrize(("make", "message"), [
    (lambda: HertzLaw(-1.0), "hertz_constant = -1.0"),
    (lambda: HertzLaw(math.inf), "hertz_constant = inf"),
    (lambda: HertzLaw(True), "hertz_constant = True"),
    (lambda: LinearisedHertzLaw(C_H, 0.0), "reference_load = 0.0"),
    (lambda: LinearisedHertzLaw(0.0, P_REF), "hertz_constant = 0.0"),
])
def test_bad_law_parameters_are_named(make, message):
    with pytest.raises(ValueError, match=message):
        make()


# ---------------------------------------------------------------------------- force solve
def test_solve_linearised_law_on_a_spring_matches_the_closed_form():
    """One contact on a spring of compliance c: F = P + k (d0 - c F - delta_ref), so
    F = (P + k (d0 - delta_ref)) / (1 + k c)."""
    law = LinearisedHertzLaw(C_H, P_REF)
    c = 1e-9  # m/N, a rail pad and track of 1e9 N/m
    free = np.array([law.reference_compression + 2e-5])
    force, iterations, _ = solve_contact_forces(law, free, np.array([[-c]]), np.zeros(1),
                                                1e-9, 20)
    expected = (P_REF + law.stiffness * (free[0] - law.reference_compression)) / (
        1.0 + law.stiffness * c)
    assert force[0] == pytest.approx(expected, rel=1e-12)
    assert iterations <= 3  # linear: exact after one step, a second to see the zero correction


def test_solve_hertz_law_satisfies_the_law_on_coupled_contacts():
    law = HertzLaw(C_H)
    compliance = -np.array([[1.2e-9, 0.3e-9], [0.3e-9, 0.9e-9]])  # m/N, coupled contacts
    free = np.array([2e-4, 1.5e-4])
    tolerance = 1e-6
    force, iterations, scaled = solve_contact_forces(law, free, compliance,
                                                     np.full(2, P_REF), tolerance, 30)
    assert scaled <= 1.0 and iterations < 30
    # the law holds at the solution far inside the tolerance (quadratic convergence)
    np.testing.assert_allclose(force, law.force(free + compliance @ force), rtol=0,
                               atol=tolerance)
    assert np.all(force > 0.0)


def test_solve_gives_zero_force_for_a_lifted_wheel():
    law = HertzLaw(C_H)
    compliance = -1e-9 * np.eye(2)
    force, _, _ = solve_contact_forces(law, np.array([-1e-5, 1e-4]), compliance,
                                       np.full(2, P_REF), 1e-6, 30)
    assert force[0] == 0.0
    assert force[1] == pytest.approx(float(law.force(1e-4 - 1e-9 * force[1])), abs=1e-6)


def test_solve_reports_no_convergence():
    with pytest.raises(RuntimeError, match="did not converge in 1 iterations"):
        solve_contact_forces(HertzLaw(C_H), np.array([2e-4]), np.array([[-1e-9]]),
                             np.zeros(1), 1e-6, 1)


def test_default_parameters_law_is_hertz():
    assert isinstance(VehicleParameters().contact_law, HertzLaw)
