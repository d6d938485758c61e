"""Swap test with FMUs that hold their inputs over the step (issue 12, items 1 and 2).

Most FMI 2.0 FMUs use each input at the value it was given, constant over the communication
step; the project's FMUs interpolate from the value of the previous step instead. Two C FMUs
of the first kind, which declare nothing about the project's convention:

- tests/c_vehicle_fmu built with -DHOLD_INPUTS: the wheelset under a sprung mass, rail held;
- tests/c_track_fmu: a rail mass on a pad on a sleeper mass under one moving wheel, contact
  force and wheel position held.

Each is checked alone against an independent ODE solution with the held inputs, then swapped
in for one side of the project's pair. The master reads from their model descriptions that
they hold their inputs and feeds the step mean of the converged interface; at 1e-4 s the
contact force must agree with a 1e-5 s run of the same pair within 0.5 % (mean) and 3 %
(dynamic RMS), and the error must fall as h^2.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from c_track_fmu.build import build_c_track_fmu
from c_vehicle_fmu.build import build_c_vehicle_fmu
from railcosim_orchestrator import FmuSlave, Result, StepControl, run
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar
from test_swap_c_vehicle import (
    SPEED,
    START_X,
    WHEEL_LOAD,
    X2000,
    X2000_HERTZ_CONSTANT,
    CVehicle,
    _couple,
)

STOP = 0.03  # s: two periods of the 64 Hz wheel-on-track oscillation started by the start
REFERENCE_STEP = 1e-5  # s
STEPS = (1e-4, 5e-5, 2e-5)  # s, the steps whose error order is measured
GRID = 1e-4  # s: every run is compared at the communication points of the coarsest step


@pytest.fixture(scope="module")
def held_c_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The held-input C FMUs: {"vehicle": c_wheelset_hold.fmu, "track": c_rail_support.fmu,
    "ramp": c_wheelset_ramp.fmu (input derivatives, canInterpolateInputs = true)}."""
    out = tmp_path_factory.mktemp("held_c_fmus")
    return {"vehicle": build_c_vehicle_fmu(out, variant="hold"),
            "track": build_c_track_fmu(out),
            "ramp": build_c_vehicle_fmu(out, variant="derivatives")}


# ------------------------------------------------------------------ the FMUs on their own
def test_held_fmus_declare_nothing_but_the_fmi_flags(held_c_fmus: dict[str, Path]) -> None:
    for key, path in held_c_fmus.items():
        slave = FmuSlave.load(path)
        try:
            assert slave.capabilities.can_interpolate_inputs == (key == "ramp")
            assert slave.capabilities.input_convention is None  # a standard FMU
        finally:
            slave.free()


def test_ramped_c_vehicle_follows_its_input_derivative(held_c_fmus: dict[str, Path]) -> None:
    vehicle = CVehicle(held_c_fmus["ramp"])
    try:
        vehicle.initialise(0.0)
        vr_z = vehicle.vr("contact[1].rail_z")
        m_u, m_s = X2000.unsprung_mass, X2000.frame_mass
        k, c = X2000.primary_stiffness, X2000.primary_damping
        y = np.array(vehicle.get("wheel[1].z", "wheel[1].vz", "sprung.z", "sprung.vz"))
        rail = 0.0
        for slope, h in zip([0.1, -0.3, 0.2, 0.0, -0.1] * 4, [1e-4, 2e-4, 5e-5, 1.5e-4] * 5,
                            strict=True):
            def rhs(t: float, s: np.ndarray, start: float = rail, slope: float = slope
                    ) -> list[float]:
                suspension = k * (s[2] - s[0]) + c * (s[3] - s[1])
                contact = X2000_HERTZ_CONSTANT * max(s[0] - start - slope * t, 0.0) ** 1.5
                return [s[1], X2000.gravity + (suspension - contact) / m_u,
                        s[3], X2000.gravity + (X2000.carbody_force - suspension) / m_s]
            y = solve_ivp(rhs, (0.0, h), y, method="DOP853", rtol=1e-12, atol=1e-15).y[:, -1]
            vehicle.slave.set_real([vr_z], [rail])  # the rail at the start of the step
            vehicle.slave.set_real_input_derivatives([vr_z], [1], [slope])
            assert vehicle.step_from_set_inputs(h)
            rail += slope * h
        wheel_z, force, rail_input = vehicle.get("wheel[1].z", "contact[1].force",
                                                 "contact[1].rail_z")
        assert rail_input == pytest.approx(rail, abs=1e-18)  # extrapolated to the new time
        assert force == pytest.approx(X2000_HERTZ_CONSTANT * (wheel_z - rail) ** 1.5, rel=1e-12)
        # RK4 with h omega <= 0.1 against DOP853, as for the held variant
        assert wheel_z == pytest.approx(y[0], abs=1e-6 * WHEEL_LOAD / X2000.
                                        linearised_contact_stiffness)
    finally:
        vehicle.close()


def test_held_c_vehicle_holds_the_rail_and_feeds_it_through(
        held_c_fmus: dict[str, Path]) -> None:
    vehicle = CVehicle(held_c_fmus["vehicle"])
    try:
        vehicle.initialise(0.0)
        # rail values held over steps of varying length: the same ODE with a piecewise
        # constant rail, solved by DOP853 step by step, must give the same wheel motion
        rails = [1e-5, -2e-5, 4e-5, 0.0, 3e-5] * 4
        steps = [1e-4, 2e-4, 5e-5, 1.5e-4, 1e-4] * 4
        m_u, m_s = X2000.unsprung_mass, X2000.frame_mass
        k, c = X2000.primary_stiffness, X2000.primary_damping
        y = np.array(vehicle.get("wheel[1].z", "wheel[1].vz", "sprung.z", "sprung.vz"))
        for rail, h in zip(rails, steps, strict=True):
            def rhs(_t: float, s: np.ndarray, rail: float = rail) -> list[float]:
                suspension = k * (s[2] - s[0]) + c * (s[3] - s[1])
                contact = X2000_HERTZ_CONSTANT * max(s[0] - rail, 0.0) ** 1.5
                return [s[1], X2000.gravity + (suspension - contact) / m_u,
                        s[3], X2000.gravity + (X2000.carbody_force - suspension) / m_s]
            y = solve_ivp(rhs, (0.0, h), y, method="DOP853", rtol=1e-12, atol=1e-15).y[:, -1]
            assert vehicle.step(rail, 0.0, h)
        wheel_z, force = vehicle.get("wheel[1].z", "contact[1].force")
        # RK4 substeps (relative error ~1e-7 per substep at h omega <= 0.1): 1e-6 of the load
        assert X2000_HERTZ_CONSTANT * (wheel_z - rails[-1]) ** 1.5 == pytest.approx(
            force, rel=1e-12)
        assert wheel_z == pytest.approx(y[0], abs=1e-6 * WHEEL_LOAD / X2000.
                                        linearised_contact_stiffness)
        # direct feedthrough: a new rail input changes the force before the next step
        vehicle.set_rail(rails[-1] + 1e-5, 0.0)
        (moved,) = vehicle.get("contact[1].force")
        assert moved == pytest.approx(X2000_HERTZ_CONSTANT * (wheel_z - rails[-1] - 1e-5) ** 1.5,
                                      rel=1e-12)
    finally:
        vehicle.close()


TRACK = {"rail_mass": 150.0, "pad_stiffness": 3e8, "pad_damping": 4e4, "sleeper_mass": 150.0,
         "ballast_stiffness": 2e8, "ballast_damping": 6e4, "pad_stiffness_variation": 0.1,
         "sleeper_spacing": 0.65}  # the defaults of c_rail_support (modelDescription.xml.in)


def _pad_stiffness(x: float) -> float:
    return TRACK["pad_stiffness"] * (1 + TRACK["pad_stiffness_variation"] * math.cos(
        2 * math.pi * x / TRACK["sleeper_spacing"]))


def test_held_c_track_statics_and_dynamics(held_c_fmus: dict[str, Path]) -> None:
    track = FmuSlave.load(held_c_fmus["track"], "c_track")
    try:
        vr = {name: var.value_reference for name, var in track.variables.items()}
        track.setup_experiment(0.0, None)
        track.enter_initialization_mode()
        track.set_real([vr["contact[1].x"], vr["contact[1].force"]], [START_X, WHEEL_LOAD])
        rail_z, sleeper_z = track.get_real([vr["contact[1].rail_z"], vr["sleeper.z"]])
        track.exit_initialization_mode()
        # pad and ballast in series under the load (closed form, double precision)
        expected_sleeper = WHEEL_LOAD / TRACK["ballast_stiffness"]
        assert sleeper_z == pytest.approx(expected_sleeper, rel=1e-14)
        assert rail_z == pytest.approx(expected_sleeper + WHEEL_LOAD / _pad_stiffness(START_X),
                                       rel=1e-14)

        # held force and position over steps of varying length against DOP853
        y = np.array([rail_z, 0.0, sleeper_z, 0.0])
        t = 0.0
        state = None
        outputs = [vr["contact[1].rail_z"], vr["contact[1].rail_vz"], vr["sleeper.z"]]
        rows = []
        for j, h in enumerate([1e-4, 2e-4, 5e-5, 1.5e-4] * 5):
            force = WHEEL_LOAD * (1 + 0.3 * math.sin(400 * t))
            x = START_X + SPEED * t
            k_pad = _pad_stiffness(x)

            def rhs(_t: float, s: np.ndarray, k_pad: float = k_pad,
                    force: float = force) -> list[float]:
                pad = k_pad * (s[0] - s[2]) + TRACK["pad_damping"] * (s[1] - s[3])
                ballast = TRACK["ballast_stiffness"] * s[2] + TRACK["ballast_damping"] * s[3]
                return [s[1], (force - pad) / TRACK["rail_mass"], s[3],
                        (pad - ballast) / TRACK["sleeper_mass"]]
            y = solve_ivp(rhs, (0.0, h), y, method="DOP853", rtol=1e-12, atol=1e-16).y[:, -1]
            track.set_real([vr["contact[1].x"], vr["contact[1].force"]], [x, force])
            if j == 10:
                state, saved_t = track.get_state(), t
            assert track.do_step(t, h)
            t += h
            rows.append(track.get_real(outputs))
        # RK4 with h omega <= 0.1 against a converged solution: 1e-6 of the motion
        assert rows[-1][0] == pytest.approx(y[0], rel=1e-6)
        assert rows[-1][2] == pytest.approx(y[2], rel=1e-6)
        # the saved state repeats the last steps bit for bit (inputs as set then included)
        track.set_state(state)
        t = saved_t
        for j, h in enumerate(([1e-4, 2e-4, 5e-5, 1.5e-4] * 5)[10:], start=10):
            if j > 10:  # the inputs of step 10 are in the saved state
                track.set_real([vr["contact[1].x"], vr["contact[1].force"]],
                               [START_X + SPEED * t, WHEEL_LOAD * (1 + 0.3 * math.sin(400 * t))])
            assert track.do_step(t, h)
            t += h
            assert track.get_real(outputs) == rows[j]
        track.free_state(state)
    finally:
        track.free()


# ------------------------------------------------------------------- the swaps, measured
def _on_grid(result: Result) -> np.ndarray:
    """The vehicle's contact force at the multiples of GRID (exactly hit by every step)."""
    index = np.rint(result.time / GRID)
    on = np.abs(result.time - index * GRID) < 1e-12
    assert np.array_equal(index[on], np.arange(round(STOP / GRID) + 1))
    return result["vehicle.contact[1].force"][on]


def fitted_order(steps: np.ndarray, errors: np.ndarray, reference_step: float) -> float:
    """Order p of errors measured against a run at `reference_step`, which has its own
    error: for e(h) = C h^p g(t) the measured difference is C (h^p - h_ref^p) g, so p is
    fitted to log e = log C + log(h^p - h_ref^p) by least squares (C eliminated)."""
    def misfit(p: float) -> float:
        offsets = np.log(errors) - np.log(steps ** p - reference_step ** p)
        return float(np.sum((offsets - offsets.mean()) ** 2))
    return float(minimize_scalar(misfit, bounds=(0.3, 5.0), method="bounded").x)


def _measure(couple) -> dict:
    """Runs at STEPS and REFERENCE_STEP; the figures the tests assert."""
    runs = {h: couple(h, None) for h in (*STEPS, REFERENCE_STEP)}
    runs["end-of-step"] = couple(STEPS[0], "end-of-step")  # the master before issue 12
    reference = _on_grid(runs[REFERENCE_STEP])
    figures = {}
    for key, result in runs.items():
        force = _on_grid(result)
        figures[key] = {
            "mean": abs(force.mean() / reference.mean() - 1),
            "rms": abs(force.std() / reference.std() - 1),
            "max": float(np.max(np.abs(force - reference))),
            "passes": result.mean_iterations,
            "rejections": result.rejections,
            "converged": bool(np.all(result.steps["residual"] <= 1.0)),
        }
    figures["order"] = fitted_order(np.array(STEPS), np.array(
        [figures[h]["max"] for h in STEPS]), REFERENCE_STEP)
    figures["dynamic"] = float(reference.std())
    return figures


def _check(figures: dict) -> None:
    for key in (*STEPS, REFERENCE_STEP, "end-of-step"):
        assert figures[key]["converged"] and figures[key]["rejections"] == 0
    assert figures["dynamic"] > 0.02 * WHEEL_LOAD  # a dynamic run (measured 3-7 % of it)
    # issue 12's targets at 1e-4 s (measured, vehicle / track swapped: mean 3e-5 / 1e-7,
    # RMS 4.9e-4 / 4.4e-4)
    assert figures[1e-4]["mean"] < 0.005
    assert figures[1e-4]["rms"] < 0.03
    # second order: the mean of the linear course of the input integrates it to O(h^3) per
    # step (see docs/orchestrator.md); measured 2.00 and 2.02. 0.2: the max norm over a
    # short run samples the error at different times for each step
    assert figures["order"] == pytest.approx(2.0, abs=0.2)


@pytest.mark.slow
@pytest.mark.parametrize("vehicle", ["vehicle", "ramp"])
def test_held_c_vehicle_on_the_project_track(
        vehicle: str, held_c_fmus: dict[str, Path], single_contact_fmus: dict[str, Path],
        swap_cache_dir: Path) -> None:
    # "vehicle" holds its rail input and gets the step mean, "ramp" declares
    # canInterpolateInputs and gets the start value and the slope (input derivatives)
    def couple(step: float, mode: str | None) -> Result:
        return _couple(held_c_fmus[vehicle], single_contact_fmus["track"], swap_cache_dir,
                       SPEED, STOP, step=step, input_modes={"vehicle": mode} if mode else None)
    figures = _measure(couple)
    _check(figures)
    # fed end-of-step values, as before issue 12, the vehicle holds them (the ramp's slope
    # is reset by fmi2SetReal) and lags by h / 2: the 64 Hz oscillation is damped less and
    # its RMS is 21 % off at 1e-4 s (the case discriminates)
    assert figures["end-of-step"]["rms"] > 0.1


@pytest.mark.slow
def test_project_vehicle_on_the_held_c_track(
        held_c_fmus: dict[str, Path], single_contact_fmus: dict[str, Path]) -> None:
    def couple(step: float, mode: str | None) -> Result:
        return run({"vehicle": single_contact_fmus["vehicle"], "track": held_c_fmus["track"]},
                   stop_time=STOP, step_control=StepControl(max_step=step),
                   start_values={"vehicle": {"speed": SPEED, "first_wheel_position": START_X}},
                   input_modes={"track": mode} if mode else None)
    figures = _measure(couple)
    _check(figures)
    # end-of-step values to the held track: 5 times the error of the step mean at 1e-4 s
    assert figures["end-of-step"]["max"] > 3 * figures[1e-4]["max"]
