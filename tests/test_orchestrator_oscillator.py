"""The master on real FMUs: the two-mass oscillator split into two pythonfmu FMUs.

    wall --k1-- [m1] --kc-- [m2] --k2-- wall     FMU 'mass1': m1, k1;  FMU 'mass2': kc, m2, k2

m1 = 1 kg, k1 = 100 N/m, m2 = 2 kg, k2 = 300 N/m, kc = 1e6 N/m: stiff, the coupling mode
(1225 rad/s) has omega h = 1.2 at the test step h = 1 ms, where every explicit scheme
diverges. Released from rest in the first mode shape (x1 = 1 m, 11.5 rad/s), 1 s simulated.
mass1 gets the coupling force, mass2 the position and velocity of mass 1 (force/displacement
coupling). The FMUs interpolate their inputs over the step (linear force ramp, cubic Hermite
position) between the values of the previous and the current step and integrate exactly,
so the remaining error is the coupling error of the scheme.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from fmus_oscillator.reference import TwoMassOscillator
from railcosim_orchestrator import api
from railcosim_orchestrator.api import load_slaves, run_master
from railcosim_orchestrator.connections import connect_by_name
from railcosim_orchestrator.errors import CouplingError, StepSizeTooSmallError
from railcosim_orchestrator.master import ExplicitCouplingWarning, Master
from railcosim_orchestrator.recording import Recorder
from railcosim_orchestrator.settings import CouplingSettings, StepControl
from scipy.io import loadmat

INTERFACE = ("coupling.*",)
STEP = 1e-3  # s


def relative_error(result, oscillator: TwoMassOscillator) -> float:
    """max |x - x_exact| / max |x_exact| over both masses and the whole run."""
    exact = oscillator.positions(result.time)
    computed = np.column_stack([result["mass1.coupling.x"], result["mass2.position"]])
    with np.errstate(all="ignore"):
        error = np.max(np.abs(computed - exact), axis=0) / np.max(np.abs(exact), axis=0)
    return float(np.max(np.nan_to_num(error, nan=np.inf)))


STIFF = TwoMassOscillator().released_in_first_mode()


def simulate(fmus, settings=None, step=STEP, oscillator=STIFF, **options):
    return api.run(fmus, 1.0, StepControl(step, min_step=options.pop("min_step", None)),
                   settings or CouplingSettings(), interface=INTERFACE,
                   start_values={**oscillator.start_values(), **options.pop("extra", {})},
                   records=["mass2.position"], **options)


def test_strong_coupling_matches_the_analytical_solution(oscillator_fmus):
    result = simulate(oscillator_fmus)
    # measured 4.8e-6 for the positions and 1.7e-5 for the force (the force is kc times a
    # stretch of 3e-5 of the amplitude, hence more sensitive); 1e-4 is the acceptance bound
    assert relative_error(result, STIFF) < 1e-4
    force = result["mass2.coupling.force"]
    exact_force = STIFF.coupling_force(result.time)
    assert np.max(np.abs(force - exact_force)) < 1e-4 * np.max(np.abs(exact_force))
    assert np.all(result.steps["residual"] <= 1.0)  # converged interface at every step
    assert result.rejections == 0 and len(result.steps["step"]) == 1000


@pytest.mark.parametrize("order", [0, 2])
@pytest.mark.parametrize("scheme", ["jacobi", "gauss-seidel"])
def test_explicit_coupling_at_the_same_step_diverges(oscillator_fmus, scheme, order):
    settings = CouplingSettings(coupling="explicit", scheme=scheme, extrapolation_order=order)
    with pytest.warns(ExplicitCouplingWarning), np.errstate(all="ignore"):
        result = simulate(oscillator_fmus, settings)
    # measured: errors of 1e114 to 1e277: the iteration is what makes it work
    assert relative_error(result, STIFF) > 1e3


@pytest.mark.slow
def test_coupling_error_is_second_order_in_the_step(oscillator_fmus):
    # both modes excited (released at x1 = x2 = 1 m) and a softer coupling (kc = 1e5 N/m) so
    # that the coupling mode is resolved at these steps: the error is then the interface
    # discretisation error, O(h^2) for inputs interpolated between end-of-step values
    soft = TwoMassOscillator(coupling_stiffness=1e5)
    steps = np.array([1e-3, 5e-4, 2.5e-4])
    errors = np.array([relative_error(simulate(oscillator_fmus, step=h, oscillator=soft), soft)
                       for h in steps])
    order = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert 1.8 < order < 2.2  # measured 1.91 (errors 3.2e-4, 8.9e-5, 2.2e-5)
    assert errors[-1] < 1e-4


@pytest.mark.parametrize(
    ("scheme", "acceleration", "relaxation", "most_iterations"),
    [
        ("gauss-seidel", "iqn-ils", 0.5, 2.2),  # measured 1.98 (reused secant: 1-2 per step)
        ("gauss-seidel", "aitken", 0.5, 2.2),  # measured 1.98 (secant on one tear variable)
        ("gauss-seidel", "constant", 1.0, 3.7),  # measured 3.31 (contraction about 0.16)
        ("jacobi", "iqn-ils", 0.5, 2.3),  # measured 2.06 (three tear variables)
        ("jacobi", "constant", 1.0, 15.2),  # measured 13.8
    ],
)
def test_iteration_counts_per_acceleration(oscillator_fmus, scheme, acceleration, relaxation,
                                           most_iterations):
    settings = CouplingSettings(scheme=scheme, acceleration=acceleration,
                                initial_relaxation=relaxation)
    result = simulate(oscillator_fmus, settings)
    assert relative_error(result, STIFF) < 1e-4  # the same converged solution
    assert result.rejections == 0
    # regression bounds on the mean passes per step, 10 % above the measured values
    assert result.mean_iterations < most_iterations


def test_discard_makes_the_master_reject_and_shrink(oscillator_fmus):
    # mass1 discards steps longer than 0.26 ms that end after 0.5002 s and start before 0.55 s
    result = simulate(oscillator_fmus, min_step=1e-5, extra={
        "mass1": {**STIFF.start_values()["mass1"], "discard_after": 0.5002,
                  "discard_until": 0.55, "discard_above": 2.6e-4}})
    steps = result.steps
    first = int(np.argmax(steps["discards"] > 0))
    # the step from 0.5 s: 1 ms and 0.5 ms discarded, 0.25 ms accepted
    assert (steps["rejections"][first], steps["discards"][first]) == (2, 2)
    assert steps["step_size"][first] == pytest.approx(2.5e-4)
    assert steps["time"][first] == pytest.approx(0.50025, abs=1e-12)
    window = (steps["time"] > 0.5) & (steps["time"] - steps["step_size"] < 0.55 - 1e-12)
    assert np.max(steps["step_size"][window]) <= 2.5e-4
    assert steps["step_size"][-1] == pytest.approx(1e-3)  # grown back after the window
    assert result.time[-1] == 1.0
    assert relative_error(result, STIFF) < 1e-4  # still the accurate solution


def test_never_converging_fmu_stops_with_error_and_results_on_disk(oscillator_fmus, tmp_path):
    # from 0.2 s on mass2 adds a perturbation of up to 1 N that changes at every evaluation
    noisy = {**STIFF.start_values()["mass2"], "noise_after": 0.2,
             "noise_amplitude": 1.0}
    with pytest.raises(StepSizeTooSmallError) as caught:
        simulate(oscillator_fmus, min_step=1e-4, extra={"mass2": noisy}, output_dir=tmp_path)
    error = caught.value
    assert error.time == pytest.approx(0.2, abs=1e-12)
    assert error.step_size == pytest.approx(1.25e-4)  # 1 ms halved three times
    assert error.residual > 1
    assert f"t = {error.time:.9g} s" in str(error) and str(tmp_path) in str(error)
    with open(tmp_path / "results.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0][0] == "time" and "mass2.position" in rows[0]
    times = np.array([float(r[0]) for r in rows[1:]])
    assert len(times) == 201 and times[-1] == pytest.approx(0.2, abs=1e-12)
    mat = loadmat(tmp_path / "results.mat")
    assert mat["time"].ravel()[-1] == pytest.approx(0.2, abs=1e-12)
    assert mat["mass1_coupling_x"].ravel() == pytest.approx(
        [float(r[rows[0].index("mass1.coupling.x")]) for r in rows[1:]])


def _master(fmus, settings=None):
    slaves = load_slaves(fmus)
    connections, problems = connect_by_name(slaves, INTERFACE)
    assert problems == []
    return Master(slaves, connections, StepControl(STEP), settings or CouplingSettings(), 0.0,
                  1.0, STIFF.start_values(), [("mass2", "position")])


def test_pause_and_continue_give_the_same_result(oscillator_fmus):
    straight = _master(oscillator_fmus)
    try:
        whole = run_master(straight).result()
    finally:
        straight.close()

    paused = _master(oscillator_fmus)
    try:
        recorder = Recorder()
        run_master(paused, until=0.5, recorder=recorder)
        snapshot = paused.save_state()
        run_master(paused, recorder=recorder)  # continue to the stop time
        continued = recorder.result()
        assert np.array_equal(continued.time, whole.time)
        assert np.array_equal(continued.values, whole.values)  # bit for bit

        # back to 0.5 s from the snapshot and once more: the same second half again
        again = Recorder()
        again.start(continued.names)
        paused.restore_state(snapshot)
        run_master(paused, recorder=again)
        second = again.result()
        assert np.array_equal(second.values, whole.values[whole.time > 0.5])
        paused.free_snapshot(snapshot)
    finally:
        paused.close()


def test_mismatched_fmu_pair_lists_every_problem(oscillator_fmus, tmp_path):
    from railcosim.build.fmubuild import build_fmu

    scripts = oscillator_fmus["mass1"].parent
    no_state = build_fmu(
        Path(__file__).parent / "fmus_oscillator" / "osc_mass_wall.py",
        tmp_path, can_get_and_set_fmu_state=False)
    assert scripts != no_state.parent
    # two copies of mass 1: nobody offers the force, nobody takes x and v
    with pytest.raises(CouplingError) as caught:
        api.run({"left": oscillator_fmus["mass1"], "right": no_state}, 1.0, StepControl(STEP),
                interface=INTERFACE, records=["left.positon"])
    problems = caught.value.problems
    expected = [
        "input left.coupling.force has no output of the same name",
        "input right.coupling.force has no output of the same name",
        "output left.coupling.x matches the interface but no other FMU",
        "output left.coupling.v matches the interface but no other FMU",
        "output right.coupling.x matches the interface but no other FMU",
        "output right.coupling.v matches the interface but no other FMU",
        "FMU 'right' cannot get and set its state",
        "there are no connections",
        "recorded variable left.positon: FMU 'left' has no variable 'positon'",
    ]
    assert len(problems) == len(expected)
    for piece in expected:
        assert sum(piece in p for p in problems) == 1, piece


def test_fmu_state_is_usable_after_a_discard(oscillator_fmus):
    """fmpy raises on fmi2Discard and pythonfmu then reports fmi2Terminated = true (and keeps
    it); restoring the saved state must still give a working FMU: the wrapper reports the
    discard as False and the retried step equals the same step done without any discard."""
    from fmpy.fmi2 import fmi2Terminated
    from railcosim_orchestrator.fmu import FmuSlave

    def prepared(discard_after: float) -> FmuSlave:
        slave = FmuSlave.load(oscillator_fmus["mass1"], "mass1")
        slave.setup_experiment(0.0, 1.0)
        for name, value in {"discard_after": discard_after, "discard_until": 1.0,
                            "discard_above": 1e-3}.items():
            slave.set_value(slave.variables[name], value)
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
        return slave

    variables = FmuSlave.variables_of(oscillator_fmus["mass1"])
    vrs = [variables[name].value_reference for name in ("coupling.force", "coupling.x",
                                                         "coupling.v")]
    discarding, clean = prepared(0.0), prepared(-1.0)
    try:
        state = discarding.get_state()
        discarding.set_real(vrs[:1], [50.0])
        assert discarding.do_step(0.0, 2e-3) is False  # longer than 1 ms: discarded
        assert discarding._fmu.getBooleanStatus(fmi2Terminated) is True  # pythonfmu's flag
        discarding.set_state(state)
        discarding.set_real(vrs[:1], [50.0])
        assert discarding.do_step(0.0, 1e-3) is True
        clean.set_real(vrs[:1], [50.0])
        assert clean.do_step(0.0, 1e-3) is True
        assert discarding.get_real(vrs[1:]) == clean.get_real(vrs[1:])  # bit for bit
        discarding.free_state(state)
    finally:
        discarding.free()
        clean.free()
