"""Swap test (issue 5, item 5): the wheel-rail interface is a contract, not an implementation.

A vehicle FMU written in C (tests/c_vehicle_fmu: one wheelset under a sprung mass, Hertz
contact, its own RK4 substeps and Hermite rail interpolation, FMU state) is first checked
alone, through the orchestrator's fmpy wrapper, against statics, the project's vehicle model
and an independent ODE solution; then it replaces the project's pythonfmu vehicle on the
project's track FMU, coupled by the project's master with nothing changed but the FMU path.
"""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
from railcosim_fmus.vehicle.model import RailMotion, build_model, static_equilibrium, step
from railcosim_fmus.vehicle.parameters import X2000_HERTZ_CONSTANT, x2000_parameters
from railcosim_orchestrator import CouplingSettings, FmuSlave, StepControl, run
from scipy.integrate import solve_ivp

from railcosim.build.fmubuild import validate

# The project's X2000 values for one wheel (railcosim_fmus.vehicle.parameters, Table 1);
# the C FMU's defaults are the same numbers, the Hertz constant is set from the project's.
X2000 = x2000_parameters(1)
C_VEHICLE_PARAMETERS = {
    "unsprung_mass": X2000.unsprung_mass,
    "sprung_mass": X2000.frame_mass,
    "carbody_load": X2000.carbody_force,
    "primary_stiffness": X2000.primary_stiffness,
    "primary_damping": X2000.primary_damping,
    "hertz_constant": X2000_HERTZ_CONSTANT,
    "gravity": X2000.gravity,
}
WHEEL_LOAD = X2000.static_wheel_load  # P0/2 g = 89 516.25 N
HERTZ_TANGENT = X2000.linearised_contact_stiffness  # 1.43e9 N/m at the wheel load

SPEED = 200.0 / 3.6  # m/s, the paper's train speed
BAYS = 24  # a 15.6 m track: small enough to reduce in seconds
SLEEPER_SPACING = 0.65  # m, the project's sleeper spacing (track length = bays * 0.65 m)
START_X = 4.0  # m, wheel position at the start (2.6 m before mid-track)


def _track_start_values(cache_dir: Path, speed: float) -> dict[str, object]:
    middle_sleeper = BAYS // 2
    return {
        "subsoil": "rigid", "bays": BAYS, "probe_sleeper": middle_sleeper,
        "probe_rail_x": BAYS * SLEEPER_SPACING / 2, "probe_soil_x": BAYS * SLEEPER_SPACING / 2,
        "initial_speed": speed, "cache_directory": str(cache_dir),
    }


class CVehicle:
    """The C FMU through the orchestrator's wrapper, with name-based access (test helper)."""

    def __init__(self, fmu: Path, **parameters: float) -> None:
        self.slave = FmuSlave.load(fmu, "c_vehicle")
        self.slave.setup_experiment(0.0, None)
        for name, value in {**C_VEHICLE_PARAMETERS, **parameters}.items():
            self.slave.set_value(self.slave.variables[name], value)
        self.time = 0.0

    def vr(self, name: str) -> int:
        return self.slave.variables[name].value_reference

    def get(self, *names: str) -> list[float]:
        return self.slave.get_real([self.vr(n) for n in names])

    def set_rail(self, z: float, vz: float) -> None:
        self.slave.set_real([self.vr("contact[1].rail_z"), self.vr("contact[1].rail_vz")],
                            [z, vz])

    def initialise(self, rail_z: float, rail_vz: float = 0.0) -> None:
        self.slave.enter_initialization_mode()
        self.set_rail(rail_z, rail_vz)
        self.slave.exit_initialization_mode()

    def step(self, rail_z_end: float, rail_vz_end: float, h: float) -> bool:
        self.set_rail(rail_z_end, rail_vz_end)
        return self.step_from_set_inputs(h)

    def step_from_set_inputs(self, h: float) -> bool:
        ok = self.slave.do_step(self.time, h)
        if ok:
            self.time += h
        return ok

    def close(self) -> None:
        self.slave.free()


@pytest.fixture
def c_vehicle(c_vehicle_fmu: Path):
    vehicle = CVehicle(c_vehicle_fmu)
    yield vehicle
    vehicle.close()


# ---------------------------------------------------------------- the C FMU on its own
def test_c_fmu_is_a_valid_non_pythonfmu_cosimulation_fmu(c_vehicle_fmu: Path) -> None:
    assert validate(c_vehicle_fmu) == []  # fmpy's validation, as for the project's FMUs
    with zipfile.ZipFile(c_vehicle_fmu) as archive:
        names = set(archive.namelist())
    assert names == {"modelDescription.xml", "binaries/linux64/c_wheelset.so"}
    slave = FmuSlave.load(c_vehicle_fmu, "probe")
    try:
        assert slave.capabilities.can_get_and_set_state
        assert slave.capabilities.can_handle_variable_step
        interface = {name: (v.causality, v.unit) for name, v in slave.variables.items()
                     if name.startswith("contact[")}
        assert interface == {
            "contact[1].x": ("output", "m"), "contact[1].force": ("output", "N"),
            "contact[1].rail_z": ("input", "m"), "contact[1].rail_vz": ("input", "m/s"),
            "contact[1].compression": ("output", "m"),
        }
    finally:
        slave.free()


def test_static_equilibrium_on_a_rigid_rail(c_vehicle: CVehicle) -> None:
    rail_z = 1e-3
    c_vehicle.initialise(rail_z)
    compression = (WHEEL_LOAD / X2000_HERTZ_CONSTANT) ** (2.0 / 3.0)  # Eq. 2 inverted
    sprung_above = (X2000.frame_mass * X2000.gravity + X2000.carbody_force) / (
        X2000.primary_stiffness)
    force, delta, wheel_z, sprung_z, load = c_vehicle.get(
        "contact[1].force", "contact[1].compression", "wheel[1].z", "sprung.z", "wheel_load")
    # closed-form statics evaluated in double precision: a few ulps
    assert load == pytest.approx(WHEEL_LOAD, rel=1e-14)
    assert force == pytest.approx(WHEEL_LOAD, rel=1e-12)
    assert delta == pytest.approx(compression, rel=1e-12)
    assert wheel_z == pytest.approx(rail_z + compression, rel=1e-12)
    assert sprung_z == pytest.approx(rail_z + compression + sprung_above, rel=1e-12)
    # The equilibrium is a fixed point of the integration for any step sequence: only
    # rounding moves it (1e-9 of the load is ~1e4 times the rounding seen).
    for h in (1e-4, 3e-4, 7e-5, 1e-3, 2.5e-5):
        assert c_vehicle.step(rail_z, 0.0, h)
        (force,) = c_vehicle.get("contact[1].force")
        assert force == pytest.approx(WHEEL_LOAD, rel=1e-9)
    (x,) = c_vehicle.get("contact[1].x")
    assert x == 0.0  # speed 0 by default


def _oscillating_rail(amplitude: float, frequency: float):
    """Rail z(t) = amplitude (1 - cos(omega t)) and its velocity: starts at rest at z = 0."""
    omega = 2 * math.pi * frequency
    return (lambda t: amplitude * (1.0 - math.cos(omega * t)),
            lambda t: amplitude * omega * math.sin(omega * t))


def test_dynamics_match_the_project_model_and_an_ode_solution(c_vehicle: CVehicle) -> None:
    # Rail oscillating under the wheel, 0.2 mm at 40 Hz, fed as end-of-step values with
    # varying step sizes: the wheel follows (it never lifts), the load swings by about +-30 %.
    rail_z, rail_vz = _oscillating_rail(2e-4, 40.0)
    c_vehicle.initialise(rail_z(0.0), rail_vz(0.0))
    model = build_model(X2000)
    state = static_equilibrium(model, np.array([rail_z(0.0)]))
    steps = [1e-4, 2e-4, 5e-5, 1.5e-4] * 40
    times, c_forces, model_forces = [0.0], [c_vehicle.get("contact[1].force")[0]], [WHEEL_LOAD]
    t = 0.0
    for h in steps:
        motion = RailMotion(np.array([rail_z(t)]), np.array([rail_vz(t)]),
                            np.array([rail_z(t + h)]), np.array([rail_vz(t + h)]))
        assert c_vehicle.step(rail_z(t + h), rail_vz(t + h), h)
        state, outputs = step(model, state, motion, h)
        t += h
        times.append(t)
        c_forces.append(c_vehicle.get("contact[1].force")[0])
        model_forces.append(float(outputs.contact_force[0]))
    c_forces = np.array(c_forces)
    assert np.ptp(c_forces) > 0.3 * WHEEL_LOAD  # a real dynamic test, not statics
    # Same scheme (RK4, Hermite rail) in two codes with their own substep bounds: RK4's
    # relative error per substep is ~1e-7 at h |lambda| <= 0.1, so 1e-6 of the load.
    assert np.max(np.abs(c_forces - model_forces)) < 1e-6 * WHEEL_LOAD

    # Independent check: the same ODE with the exact rail motion, DOP853 at tight tolerances.
    # The Hermite rail differs from the cosine by ~(omega h)^4/384 of the amplitude (1e-11 m,
    # 0.01 N through the Hertz stiffness); the rest is RK4's error as above.
    m_u, m_s, k, c = X2000.unsprung_mass, X2000.frame_mass, X2000.primary_stiffness, (
        X2000.primary_damping)

    def rhs(time: float, y: np.ndarray) -> list[float]:
        wheel_z, wheel_vz, sprung_z, sprung_vz = y
        suspension = k * (sprung_z - wheel_z) + c * (sprung_vz - wheel_vz)
        contact = X2000_HERTZ_CONSTANT * max(wheel_z - rail_z(time), 0.0) ** 1.5
        return [wheel_vz, X2000.gravity + (suspension - contact) / m_u,
                sprung_vz, X2000.gravity + (X2000.carbody_force - suspension) / m_s]

    y0 = [*c_vehicle_initial_state(rail_z(0.0))]
    solution = solve_ivp(rhs, (0.0, t), y0, method="DOP853", t_eval=times, rtol=1e-11,
                         atol=1e-14)
    reference = X2000_HERTZ_CONSTANT * np.maximum(
        solution.y[0] - np.array([rail_z(s) for s in times]), 0.0) ** 1.5
    assert np.max(np.abs(c_forces - reference)) < 1e-6 * WHEEL_LOAD


def c_vehicle_initial_state(rail_z: float) -> tuple[float, float, float, float]:
    """Static equilibrium (wheel z, vz, sprung z, vz) on a rail at rail_z, from statics."""
    compression = (WHEEL_LOAD / X2000_HERTZ_CONSTANT) ** (2.0 / 3.0)
    suspension = X2000.frame_mass * X2000.gravity + X2000.carbody_force
    wheel_z = rail_z + compression
    return wheel_z, 0.0, wheel_z + suspension / X2000.primary_stiffness, 0.0


def test_state_rollback_repeats_steps_exactly(c_vehicle: CVehicle) -> None:
    rail_z, rail_vz = _oscillating_rail(1e-4, 50.0)
    c_vehicle.initialise(0.0)
    t = 0.0
    for h in (1e-4, 1e-4):
        assert c_vehicle.step(rail_z(t + h), rail_vz(t + h), h)
        t += h
    saved_time = c_vehicle.time
    state = c_vehicle.slave.get_state()
    outputs = ["contact[1].force", "wheel[1].z", "wheel[1].vz", "sprung.z", "sprung.vz"]

    def run_on() -> list[list[float]]:
        c_vehicle.time = saved_time
        rows, s = [], saved_time
        for h in (2e-4, 5e-5, 1e-4):
            assert c_vehicle.step(rail_z(s + h), rail_vz(s + h), h)
            s += h
            rows.append(c_vehicle.get(*outputs))
        return rows

    first = run_on()
    c_vehicle.slave.set_state(state)
    assert run_on() == first  # bit-identical after a rollback
    c_vehicle.slave.set_state(state)
    assert run_on() == first  # and after a second rollback to the same state
    c_vehicle.slave.free_state(state)


def test_wrong_communication_point_is_discarded_and_changes_nothing(
        c_vehicle: CVehicle, caplog: pytest.LogCaptureFixture) -> None:
    c_vehicle.initialise(0.0)
    assert c_vehicle.step(1e-6, 0.0, 1e-4)
    before = c_vehicle.get("contact[1].force", "wheel[1].z", "wheel[1].vz")
    caplog.set_level("WARNING", logger="railcosim_orchestrator.fmu")
    assert not c_vehicle.slave.do_step(5.0, 1e-4)  # fmi2Discard
    assert c_vehicle.get("contact[1].force", "wheel[1].z", "wheel[1].vz") == before
    # the FMU's printf arguments were formatted by fmpy's logger proxy
    assert "fmi2DoStep at communication point 5 s but the FMU is at 0.0001" in caplog.text
    assert c_vehicle.step(2e-6, 0.0, 1e-4)  # and it goes on from its own time


# ------------------------------------------------------- the swap onto the project's track
def _couple(vehicle_fmu: Path, track_fmu: Path, cache_dir: Path, speed: float,
            stop_time: float, settings: CouplingSettings | None = None, step: float = 1e-4,
            input_modes: dict[str, str] | None = None):
    return run(
        {"vehicle": vehicle_fmu, "track": track_fmu},
        stop_time=stop_time,
        step_control=StepControl(max_step=step),
        settings=settings,
        input_modes=input_modes,
        start_values={
            "vehicle": {"speed": speed, "first_wheel_position": START_X,
                        "hertz_constant": X2000_HERTZ_CONSTANT},
            "track": _track_start_values(cache_dir, speed),
        },
        records=["vehicle.wheel[1].z", "track.contact[1].rail_deflection"],
    )


def _static_rail_deflection(track_fmu: Path, cache_dir: Path, force: float) -> float:
    """The track FMU alone: rail z under a static force at START_X (initialisation mode)."""
    track = FmuSlave.load(track_fmu, "track_alone")
    try:
        track.setup_experiment(0.0, None)
        for name, value in _track_start_values(cache_dir, 0.0).items():
            track.set_value(track.variables[name], value)
        track.enter_initialization_mode()
        vrs = [track.variables[n].value_reference for n in ("contact[1].x", "contact[1].force")]
        track.set_real(vrs, [START_X, force])
        (rail_z,) = track.get_real([track.variables["contact[1].rail_z"].value_reference])
        track.exit_initialization_mode()
        return rail_z
    finally:
        track.free()


@pytest.mark.slow
def test_swap_c_vehicle_carries_its_static_wheel_load_on_the_track(
        c_vehicle_fmu: Path, single_contact_fmus: dict[str, Path], swap_cache_dir: Path) -> None:
    result = _couple(c_vehicle_fmu, single_contact_fmus["track"], swap_cache_dir, 0.0, 0.01)
    force = result["vehicle.contact[1].force"]
    rail_z = result["track.contact[1].rail_z"]
    # At rest the coupled pair must sit in the static equilibrium: the contact force is the
    # wheel load (1e-9: rounding and the converged interface, far below the 1e-6 tolerance)
    assert np.max(np.abs(force - WHEEL_LOAD)) < 1e-9 * WHEEL_LOAD
    # and the rail is where the track alone puts it under that load
    expected_rail = _static_rail_deflection(single_contact_fmus["track"], swap_cache_dir,
                                            WHEEL_LOAD)
    assert expected_rail > 1e-4  # a real deflection (about 0.44 mm on the rigid base)
    np.testing.assert_allclose(rail_z, expected_rail, rtol=1e-9)
    steps = result.steps
    assert np.all(steps["residual"] <= 1.0)  # converged at every accepted step
    assert result.rejections == 0
    assert len(steps["residual"]) == 100


@pytest.mark.slow
def test_swap_c_vehicle_for_the_pythonfmu_vehicle_gives_the_same_run(
        c_vehicle_fmu: Path, single_contact_fmus: dict[str, Path], swap_cache_dir: Path) -> None:
    # 0.03 s at 200 km/h: 1.7 m over the sleepers from a static start, a dynamic run
    # both with IQN-ILS: the C vehicle declares no step Jacobian, so with the default 'auto'
    # the pythonfmu pair would couple by Newton (fewer passes) and the counts not compare
    iqn = CouplingSettings(acceleration="iqn-ils")
    results = {name: _couple(path, single_contact_fmus["track"], swap_cache_dir, SPEED, 0.03,
                             iqn)
               for name, path in (("c", c_vehicle_fmu),
                                  ("pythonfmu", single_contact_fmus["vehicle"]))}
    for result in results.values():
        assert np.all(result.steps["residual"] <= 1.0)
        assert result.rejections == 0
        assert result["vehicle.contact[1].force"][0] == pytest.approx(WHEEL_LOAD, rel=1e-12)
    c_run, py_run = results["c"], results["pythonfmu"]
    np.testing.assert_array_equal(c_run.time, py_run.time)
    c_force = c_run["vehicle.contact[1].force"]
    assert np.ptp(c_force) > 0.1 * WHEEL_LOAD  # sleeper passing and start transient
    # Two converged coupled runs differ by at most twice the interface tolerance on rail_z
    # (rtol 1e-6 of 0.44 mm) times the Hertz tangent stiffness, about 1.2 N, plus the RK4
    # differences of the two codes (~1e-7 of the load): 2e-5 of the load bounds both.
    rail_tolerance = 2 * 1e-6 * np.max(np.abs(c_run["track.contact[1].rail_z"]))
    assert rail_tolerance * HERTZ_TANGENT < 2e-5 * WHEEL_LOAD
    np.testing.assert_allclose(c_force, py_run["vehicle.contact[1].force"], rtol=0,
                               atol=2e-5 * WHEEL_LOAD)
    np.testing.assert_allclose(c_run["track.contact[1].rail_z"],
                               py_run["track.contact[1].rail_z"], rtol=0,
                               atol=2e-5 * WHEEL_LOAD / HERTZ_TANGENT)
    assert c_run.mean_iterations == pytest.approx(py_run.mean_iterations, abs=0.2)
