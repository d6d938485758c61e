"""Issue 15 (speed), the vehicle FMU cores: the whole-step plan (fmus/vehicle/stepper.py) gives
the numbers of the previous path to round-off, its numba kernel and its pure-Python fallback
agree, and the compiled step Jacobian equals the numpy tangent-linear of jacobian.py.

Each run is a core driven as the master drives it: per step a snapshot, three passes (restore,
set the rail inputs, step, read every output), the step Jacobian read once after the last
pass. The rail either drops away under the leading wheel faster than the wheel can follow
(loss of contact and landing) or stays level while a wheel flat hits it. Compared per output
variable: the largest difference over the run against the largest magnitude of that
variable (round-off of sums taken in another order: BLAS in numpy, column order in the plan).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from railcosim_fmus.vehicle.car_fmu_core import car_fmu_core
from railcosim_fmus.vehicle.fmu_core import VehicleFmuCore
from railcosim_fmus.vehicle.kernels import compiled_vehicle_kernels
from railcosim_fmus.vehicle.model import RailMotion, build_model, static_equilibrium, step
from railcosim_fmus.vehicle.parameters import x2000_parameters
from railcosim_fmus.vehicle.stepper import kernel_arrays, plan_for, stage_fractions

H = 1e-4
STEPS = 90
FLAT = {"wheel[1].flat.length": 0.05, "wheel[1].flat.depth": 0.1e-3,
        "wheel[1].flat.angle": 0.2 / 0.55}
"""A rounded 50 mm flat on wheel 1 whose centre reaches the rail after 0.2 m (3.6 ms)."""


def _core(kind: str, whole_step: bool, compiled: bool, values: dict) -> VehicleFmuCore:
    core = VehicleFmuCore(2) if kind == "bogie" else car_fmu_core("power")
    core.whole_step = whole_step
    core._compiled = compiled
    setters = {spec.name: setter for spec, _, setter in core.variables()}
    for name, value in values.items():
        setters[name](value)
    core.setup_experiment(0.0)
    for i in range(core.wheelset_count):  # the master sets the rail in initialisation
        core._set_rail_z(i, 0.0)
    assert core.exit_initialisation() is None
    return core


def _rail(case: str, k: int, i: int) -> tuple[float, float]:
    """Rail position and velocity under wheel i at the end of step k."""
    if case == "lift" and i == 0:  # drops at 0.5 m/s for 1 mm, then rests there
        return 0.5 * H * min(k + 1, 20), 0.5 if k + 1 < 20 else 0.0
    phase = 0.3 * k + 0.7 * i
    return 2e-6 * math.sin(phase), 2e-6 * 0.3 / H * math.cos(phase)


def _run(kind: str, case: str, whole_step: bool, compiled: bool) -> dict[str, np.ndarray]:
    """Every output of the core after every step (the Jacobian after every step)."""
    core = _core(kind, whole_step, compiled, FLAT if case == "flat" else {})
    getters = {spec.name: getter for spec, getter, _ in core.variables()
               if spec.causality == "output"}
    history: dict[str, list[float]] = {name: [] for name in getters}
    for k in range(STEPS):
        saved = core.snapshot()
        for p in range(3):
            if p:
                core.restore(saved)
            for i in range(core.wheelset_count):
                z, vz = _rail(case, k, i)
                core._set_rail_z(i, z + 1e-9 * (2 - p))  # the passes converge on the rail
                core._set_rail_vz(i, vz)
            assert core.do_step(k * H, H) is None
        for name, getter in getters.items():
            history[name].append(getter())
    return {name: np.array(values) for name, values in history.items()}


def _worst(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> float:
    """Largest difference of an output over the run relative to its largest magnitude."""
    assert a.keys() == b.keys()
    worst = 0.0
    for name in a:
        scale = float(np.max(np.abs(b[name])))
        difference = float(np.max(np.abs(a[name] - b[name])))
        worst = max(worst, difference / scale if scale else difference)
    return worst


@pytest.fixture(scope="module")
def runs():
    cache: dict[tuple, dict[str, np.ndarray]] = {}

    def run(kind: str, case: str, whole_step: bool, compiled: bool) -> dict[str, np.ndarray]:
        key = (kind, case, whole_step, compiled)
        if key not in cache:
            cache[key] = _run(*key)
        return cache[key]

    return run


@pytest.mark.parametrize("kind", ["bogie", "car"])
@pytest.mark.parametrize("case", ["lift", "flat"])
def test_python_fallback_equals_the_previous_numpy_path_to_round_off(runs, kind, case):
    new, old = runs(kind, case, True, False), runs(kind, case, False, False)
    # what the runs cover: a wheel in the air (no force) and landing, or the flat's impact
    if case == "lift":
        airborne = new["contact[1].compression"] < 0.0
        assert airborne.any() and not airborne[0]
        assert np.all(new["contact[1].force"][airborne] == 0.0)
    else:
        assert new["contact[1].force"].max() > 1.3 * new["contact[1].force"][0]
    # measured: bogie 6.5e-15 (wheel 2's acceleration), car 7.3e-12 (the carbody
    # acceleration, a small difference of large suspension forces; its velocity 7e-13, the
    # carbody barely moves in 9 ms), contact forces and wheel motion below 4e-15, the step
    # Jacobian (numpy both) 2e-15
    assert _worst(new, old) <= 1e-11


@pytest.mark.parametrize("kind", ["bogie", "car"])
@pytest.mark.parametrize("case", ["lift", "flat"])
def test_compiled_whole_step_equals_the_python_fallback(runs, kind, case):
    pytest.importorskip("numba")
    assert compiled_vehicle_kernels() is not None
    compiled, fallback = runs(kind, case, True, True), runs(kind, case, True, False)
    # the same operations in the same order: measured 0 here (bit for bit), allowed 1e-13 for
    # a compiler that contracts a product and a sum; the Jacobian: compiled tangent-linear
    # against jacobian.step_jacobian (numpy), measured 1.3e-15
    steps = {name: values for name, values in compiled.items()
             if not name.startswith("jacobian.")}
    assert _worst(steps, {name: fallback[name] for name in steps}) <= 1e-13
    assert _worst(compiled, fallback) <= 1e-12


def test_model_step_runs_the_plan_and_agrees_with_the_reference():
    # model.step (default) is the core's whole step; use_compiled=False the numpy reference
    model = build_model(x2000_parameters(2))
    plan = plan_for(model)
    assert plan is not None
    start = static_equilibrium(model, np.zeros(2))
    rail = RailMotion(np.zeros(2), np.zeros(2), np.array([3e-6, -1e-6]), np.array([0.02, 0.0]))
    fast, out_fast = step(model, start, rail, H)
    slow, out_slow = step(model, start, rail, H, use_compiled=False)
    substeps = plan.substeps(H)
    got = plan.step(start.positions, start.velocities, rail.start_z, rail.start_vz,
                    rail.end_z, rail.end_vz, H, substeps, None)
    assert got is not None
    assert np.array_equal(got[0], fast.positions) and np.array_equal(got[1], fast.velocities)
    assert got[2][8:10] == out_fast.contact_force.tolist()
    # round-off of the other summation order only: measured 8.7e-16 relative (positions) and
    # 8.3e-17 m/s^2 (accelerations of 1e-3 to 4 m/s^2); the bounds leave room for another BLAS
    np.testing.assert_allclose(fast.positions, slow.positions, rtol=1e-14, atol=0)
    np.testing.assert_allclose(out_fast.accelerations, out_slow.accelerations, rtol=1e-12,
                               atol=1e-9)
    assert stage_fractions(2) == [0.0, 0.25, 0.5, 0.75, 1.0]


@pytest.mark.parametrize("compiled", [False, True])
def test_failed_steps_give_the_previous_reasons_and_change_nothing(compiled):
    if compiled:
        pytest.importorskip("numba")
    for spoil, reason in (((0, math.nan), "all values must be finite"),
                          ((1, -0.02), "exceeds max_compression")):
        reasons = []
        for whole_step in (True, False):
            core = _core("bogie", whole_step, compiled, {})
            before = core._value_list()
            core._set_rail_z(*spoil)
            reasons.append(core.do_step(0.0, H))
            assert core._value_list() == before and core._run.time == 0.0
            core._set_rail_z(spoil[0], 0.0)
            assert core.do_step(0.0, H) is None
        assert reasons[0] == reasons[1] and reason in reasons[0]


def test_restored_outputs_are_those_read_before_the_snapshot():
    core = _core("car", True, True, {})
    getters = [getter for spec, getter, _ in core.variables() if spec.causality == "output"]
    core._set_rail_z(0, 1e-6)
    assert core.do_step(0.0, H) is None
    saved, before = core.snapshot(), [getter() for getter in getters]
    core._set_rail_z(0, 3e-6)
    assert core.do_step(H, H) is None
    assert [getter() for getter in getters] != before
    for _ in range(2):
        core.restore(saved)
        assert [getter() for getter in getters] == before


def test_without_numba_the_plan_runs_its_python_fallback(monkeypatch):
    # RAILCOSIM_NUMBA=0 (or no numba): no kernels, the core steps with the pure-Python plan,
    # and gives the numbers of a core whose plan skips the kernels by itself
    from railcosim_fmus.common import jit
    from railcosim_fmus.vehicle import kernels

    monkeypatch.setenv("RAILCOSIM_NUMBA", "0")
    monkeypatch.setattr(jit, "_LOADED", {})
    monkeypatch.setattr(kernels, "_WHOLE_STEP", [])
    assert compiled_vehicle_kernels() is None
    plan = plan_for(build_model(x2000_parameters(2)))
    assert plan is not None and not plan.compiled
    assert plan.tangent(*([np.zeros(2)] * 6), H, 2, None) is None  # numpy Jacobian then
    cores = [VehicleFmuCore(2), _core("bogie", True, False, {})]
    cores[0].setup_experiment(0.0)
    cores[0]._set_rail_z(0, 0.0)
    assert cores[0].exit_initialisation() is None
    for core in cores:
        core._set_rail_z(0, 2e-6)
        assert core.do_step(0.0, H) is None
        assert core._setup is not None and core._setup.plan is not None
        assert not core._setup.plan.compiled
    assert cores[0]._value_list() == cores[1]._value_list()
    assert cores[0]._step_jacobian.values() == cores[1]._step_jacobian.values()


@pytest.mark.parametrize("compiled", [False, True])
def test_a_train_plan_steps_each_car_as_its_own_plan_bit_for_bit(compiled):
    # a power car and a trailer (different Hertz constants, per wheel in the plan): the
    # block-diagonal train adds exact zeros for the other cars, so each car's part equals
    # its own step to the last bit, and the numpy reference to round-off
    if compiled:
        pytest.importorskip("numba")
    from railcosim_fmus.vehicle.car import build_car_model, x2000_car_parameters
    from railcosim_fmus.vehicle.train import compose_train, static_state

    cars = [build_car_model(x2000_car_parameters(kind)) for kind in ("power", "trailer")]
    train = compose_train(cars, (0.0, -30.0))
    plan = plan_for(train, compiled=compiled)
    assert plan is not None and plan.compiled == compiled
    assert plan.hertz.tolist() == [cars[0].contact_law.hertz_constant] * 4 + [
        cars[1].contact_law.hertz_constant] * 4
    start = static_state(train, np.zeros(8))
    z1 = 1e-5 * np.sin(np.arange(8.0))
    vz1 = 0.05 * np.cos(np.arange(8.0))
    zeros = np.zeros(8)
    substeps = plan.substeps(H)
    got = plan.step(*kernel_arrays(start.positions, start.velocities, zeros, zeros, z1, vz1),
                    H, substeps, None)
    assert got is not None
    for k, car in enumerate(cars):
        alone = plan_for(car, compiled=compiled)
        assert alone is not None and alone.substeps(H) == substeps
        dofs, wheels = slice(10 * k, 10 * k + 10), slice(4 * k, 4 * k + 4)
        own = alone.step(*kernel_arrays(start.positions[dofs], start.velocities[dofs],
                                        zeros[wheels], zeros[wheels], z1[wheels], vz1[wheels]),
                         H, substeps, None)
        assert own is not None
        assert np.array_equal(got[0][dofs], own[0]) and np.array_equal(got[1][dofs], own[1])
    reference, _ = step(train, start, RailMotion(zeros, zeros, z1, vz1), H, use_compiled=False)
    scale = np.max(np.abs(reference.positions))  # measured 1e-16 of it
    assert np.max(np.abs(got[0] - reference.positions)) <= 1e-14 * scale
