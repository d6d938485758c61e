"""Schedule, rollback and checking logic of the master, tested with recording fake slaves.

No FMI here: the fakes (tests/fmus_oscillator/fakes.py) record every call, so the tests assert
the order of calls (save state, step, restore, ...) and compute the expected values by hand.
"""

from __future__ import annotations

import csv
import warnings
from fractions import Fraction

import numpy as np
import pytest
from fmus_oscillator.fakes import FakeSlave, fake_pair
from railcosim_orchestrator import api
from railcosim_orchestrator.connections import Connection, connect_by_name
from railcosim_orchestrator.errors import CouplingError, FmuCallError, StepSizeTooSmallError
from railcosim_orchestrator.master import ExplicitCouplingWarning, Master
from railcosim_orchestrator.settings import (
    CouplingSettings,
    StepControl,
    ToleranceRule,
    name_matches,
)
from railcosim_orchestrator.slave import Capabilities, VariableInfo
from scipy.io import loadmat

LOOP = [Connection("b", "u", "a", "u"), Connection("a", "y", "b", "y")]
PLAIN = CouplingSettings(acceleration="constant", initial_relaxation=1.0, max_iterations=60)


def calls(log, *names):
    """The (slave, call) pairs of the log, optionally only the given calls."""
    return [(s, c) for s, c, _ in log if not names or c in names]


def test_gauss_seidel_call_order_and_fixed_point():
    log: list = []
    a, b = fake_pair(log)
    master = Master([a, b], LOOP, StepControl(0.1), PLAIN, 0.0, 1.0)
    master.initialize()
    log.clear()
    stats = master.advance()

    iteration = [("a", "set_real"), ("a", "do_step"), ("a", "get_real"),
                 ("b", "set_real"), ("b", "do_step"), ("b", "get_real")]
    expected = [("a", "get_state"), ("b", "get_state"), *iteration]
    for _ in range(stats.iterations - 1):
        expected += [("a", "set_state"), ("b", "set_state"), *iteration]
    expected += [("a", "free_state"), ("b", "free_state")]
    assert calls(log) == expected
    assert stats.iterations > 3  # plain iteration, contraction about 0.5: several passes

    # b always reads the fresh y that a produced in the same pass (Gauss-Seidel), and with
    # constant relaxation 1 a's input in pass k + 1 is b's output of pass k
    y_out = [d["y"] for s, c, d in log if s == "a" and c == "get_real"]
    y_given = [d["y"] for s, c, d in log if s == "b" and c == "set_real"]
    u_out = [d["u"] for s, c, d in log if s == "b" and c == "get_real"]
    u_given = [d["u"] for s, c, d in log if s == "a" and c == "set_real"]
    assert len(y_out) == len(u_given) == stats.iterations
    assert y_given == y_out
    assert u_given[1:] == pytest.approx(u_out[:-1], rel=1e-14)  # scaling round-off only

    # the fixed point of the first step, by hand: from s_a = s_b = 0 with h = 0.1,
    # y = h u + 0.5 u = 0.6 u and u = h (1 - y) - 0.8 y = 0.1 - 0.9 y  ->  u = 0.1 / 1.54
    u_star = 0.1 / 1.54
    index = {name: k for k, name in enumerate(master.interface_names)}
    # converged to rtol 1e-6 on u (the tear variable); y follows u within the same order
    assert master.values[index["b.u"]] == pytest.approx(u_star, rel=5e-6)
    assert master.values[index["a.y"]] == pytest.approx(0.6 * u_star, rel=5e-6)
    assert stats.residual <= 1.0 and stats.rejections == 0
    assert master.tear_names == ["b.u"]  # only the input of the first slave is iterated
    assert a.live_states == b.live_states == 0  # every saved state was freed


def test_jacobi_reads_the_iterate_for_every_input():
    log: list = []
    a, b = fake_pair(log)
    settings = CouplingSettings(scheme="jacobi", acceleration="constant",
                                initial_relaxation=1.0, max_iterations=60)
    master = Master([a, b], LOOP, StepControl(0.1), settings, 0.0, 1.0)
    master.initialize()
    log.clear()
    master.advance()
    y_given = [d["y"] for s, c, d in log if s == "b" and c == "set_real"]
    # first pass: b gets the prediction (the value at t = 0, since only one point is known),
    # not the fresh output of a
    assert y_given[0] == 0.0
    assert sorted(master.tear_names) == ["a.y", "b.u"]


def test_explicit_mode_never_saves_state_and_warns():
    log: list = []
    no_state = Capabilities(can_get_and_set_state=False, can_handle_variable_step=True)
    a, b = fake_pair(log, capabilities=no_state)
    with pytest.raises(CouplingError, match="canGetAndSetFMUstate=false"):
        Master([a, b], LOOP, StepControl(0.1), CouplingSettings(), 0.0, 1.0)
    settings = CouplingSettings(coupling="explicit", scheme="jacobi", extrapolation_order=0)
    with pytest.warns(ExplicitCouplingWarning):
        master = Master([a, b], LOOP, StepControl(0.1), settings, 0.0, 1.0)
    master.initialize()
    log.clear()
    for _ in range(3):
        stats = master.advance()
        assert stats.iterations == 1
    assert not calls(log, "get_state", "set_state", "free_state")
    assert calls(log, "do_step") == [("a", "do_step"), ("b", "do_step")] * 3


def test_explicit_mode_cannot_retry_a_discard():
    log: list = []
    a, b = fake_pair(log, a_discard=lambda t, h: t >= 0.2 - 1e-12)
    settings = CouplingSettings(coupling="explicit")
    with pytest.warns(ExplicitCouplingWarning):
        master = Master([a, b], LOOP, StepControl(0.1), settings, 0.0, 1.0)
    master.advance()
    master.advance()
    with pytest.raises(FmuCallError, match="explicit coupling cannot roll back"):
        master.advance()


def test_discard_rejects_restores_and_shrinks_then_grows_back():
    log: list = []

    def discards(t: float, h: float) -> bool:  # steps longer than 0.03 s ending in (0.5, 0.6]
        return t + h > 0.5 + 1e-12 and t < 0.6 - 1e-12 and h > 0.03

    a, b = fake_pair(log, a_discard=discards)
    master = Master([a, b], LOOP, StepControl(0.1, min_step=1e-3), CouplingSettings(), 0.0, 1.0)
    master.initialize()
    all_stats = []
    while master.time < 1:
        log.clear()
        all_stats.append(master.advance())
        if all_stats[-1].discards:
            discard_log = list(log)
    at_half = next(s for s in all_stats if s.discards)
    # from t = 0.5: 0.1 and 0.05 are discarded, 0.025 is accepted
    assert (at_half.rejections, at_half.discards, at_half.step_size) == (2, 2, 0.025)
    assert at_half.time == pytest.approx(0.525, abs=1e-12)
    # after the discard of a, b is not stepped; both are restored before the retry
    sequence = calls(discard_log)
    first_discard = sequence.index(("a", "do_step"))
    assert sequence[first_discard + 1: first_discard + 3] == [("a", "set_state"),
                                                             ("b", "set_state")]
    retried = [d for s, c, d in discard_log if s == "a" and c == "do_step"]
    assert [h for _, h in retried[:3]] == [0.1, 0.05, 0.025]
    assert all(t == 0.5 for t, _ in retried[:3])
    # inside (0.5, 0.6] no step is longer than 0.025; after 4 clean steps the step doubles
    inside = [s.step_size for s in all_stats if 0.5 < s.time <= 0.6 + 1e-12]
    assert max(inside) == 0.025
    # 0.025 from 0.5 on, 0.05 after the 4th clean step (t = 0.625), whose first step is
    # shortened to 0.025 so that the steps end on multiples of 0.05 again; 0.1 after 4 more
    # (t = 0.8, on the 0.1 grid), and the run ends on the nominal grid, 0.9 and 1.0
    after = [(round(s.time - s.step_size, 12), s.step_size) for s in all_stats if s.time > 0.6]
    expected = [(0.6, 0.025), (0.625, 0.025), (0.65, 0.05), (0.7, 0.05), (0.75, 0.05),
                (0.8, 0.1), (0.9, 0.1)]
    # flat lists: pytest >= 9.2 refuses approx on nested structures
    assert [v for pair in after for v in pair] == pytest.approx(
        [v for pair in expected for v in pair])
    assert master.time == Fraction(1)  # the end time is hit exactly


def test_never_converging_slave_stops_with_clear_error_and_results_on_disk(tmp_path):
    log: list = []
    a, b = fake_pair(log, b_noise_after=0.3)
    step = StepControl(0.1, min_step=0.01)
    with pytest.raises(StepSizeTooSmallError) as caught:
        api.run([a, b], 1.0, step, CouplingSettings(max_iterations=8), connections=LOOP,
                output_dir=tmp_path)
    error = caught.value
    # the noise starts with the step from t = 0.3; halving 0.1 -> 0.05 -> 0.025 -> 0.0125,
    # the next (0.00625) would be below min_step
    assert error.time == pytest.approx(0.3, abs=1e-12)
    assert error.step_size == pytest.approx(0.0125)
    assert error.residual > 1
    text = str(error)
    for piece in ("t = 0.3 s", "1.250e-02 s", "no convergence in 8 iterations",
                  "scaled interface residual", str(tmp_path)):
        assert piece in text
    with open(tmp_path / "results.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["time", "b.u", "a.y"]
    assert [float(r[0]) for r in rows[1:]] == pytest.approx([0.0, 0.1, 0.2, 0.3])
    mat = loadmat(tmp_path / "results.mat")
    assert mat["time"].ravel()[-1] == pytest.approx(0.3)
    assert a.live_states == b.live_states == 0


def test_mismatched_pair_gives_one_error_listing_every_problem():
    log: list = []
    vehicle = FakeSlave("vehicle", ["contact[1].rail_z"],
                        ["contact[1].force", "contact[2].force"], log,
                        units={"contact[1].force": "N", "contact[1].rail_z": "m"})
    track = FakeSlave("track", ["contact[1].force", "contact[3].force"],
                      ["contact[1].rail_z", "contact[1].rail_vz"], log,
                      units={"contact[1].force": "kN", "contact[1].rail_z": "m"},
                      capabilities=Capabilities(False, False, False))
    with pytest.raises(CouplingError) as caught:
        api.run([vehicle, track], 1.0, StepControl(1e-3, min_step=1e-5), CouplingSettings(),
                interface=["contact[*]*"], records=["track.sleeper_z"],
                start_values={"vehicle": {"speedd": 10.0}})
    problems = caught.value.problems
    expected = [
        "input track.contact[3].force has no output of the same name",
        "output vehicle.contact[2].force matches the interface but no other FMU",
        "output track.contact[1].rail_vz matches the interface but no other FMU",
        "unit mismatch, output in 'N' but input in 'kN'",
        "FMU 'track' cannot get and set its state",
        "FMU 'track' cannot handle a variable communication step",
        "recorded variable track.sleeper_z: FMU 'track' has no variable 'sleeper_z'",
        "start value vehicle.speedd: FMU 'vehicle' has no variable 'speedd'",
    ]
    assert len(problems) == len(expected)
    for piece in expected:
        assert sum(piece in p for p in problems) == 1, piece
    assert str(caught.value).startswith(f"the coupled system is invalid ({len(expected)} ")


def test_explicit_connection_problems_are_all_reported():
    log: list = []
    a, b = fake_pair(log)
    wrong = [Connection("a", "y", "b", "y"), Connection("b", "uu", "a", "u"),
             Connection("a", "u", "b", "y"), Connection("c", "y", "a", "u")]
    with pytest.raises(CouplingError) as caught:
        Master([a, b], wrong, StepControl(0.1), CouplingSettings(), 0.0, 1.0)
    text = str(caught.value)
    assert "FMU 'b' has no variable 'uu' (did you mean 'u'?)" in text
    assert "source has causality 'input', must be 'output'" in text
    assert "input b.y is fed twice" in text
    assert "there is no FMU named 'c'" in text
    assert "input a.u is fed twice" in text
    assert len(caught.value.problems) == 5


def test_time_is_exact_and_steps_are_clipped_to_output_times():
    log: list = []
    a, b = fake_pair(log)
    master = Master([a, b], LOOP, StepControl(0.1), CouplingSettings(), 0.0, 1.0)
    master.initialize()
    for _ in range(10):
        master.advance()
    assert master.time == Fraction(1)
    starts = [d[0] for s, c, d in log if s == "a" and c == "do_step"]
    # each step starts at float(k/10): no drift (a float sum 0.1 + 0.1 + ... gives
    # 0.6000000000000001 at k = 6)
    assert sorted(set(starts)) == [float(Fraction(k, 10)) for k in range(10)]

    result = api.run(list(fake_pair([])), 1.0, StepControl(0.1), CouplingSettings(),
                     connections=LOOP, output_interval=0.25)
    assert result.time.tolist() == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert result.steps["step_size"].tolist() == pytest.approx([0.1, 0.1, 0.05] * 4)

    # a step that would leave a sliver before the end is split into two equal ones
    result = api.run(list(fake_pair([])), 1.0, StepControl(0.32), CouplingSettings(),
                     connections=LOOP)
    assert result.steps["step_size"].tolist() == pytest.approx([0.32, 0.32, 0.18, 0.18])
    assert result.time[-1] == 1.0


def test_snapshot_restore_continues_identically_twice():
    a, b = fake_pair([])
    master = Master([a, b], LOOP, StepControl(0.05), CouplingSettings(), 0.0, 1.0)
    for _ in range(5):
        master.advance()
    snapshot = master.save_state()
    runs = []
    for _ in range(3):  # the first run, then twice from the same snapshot
        values = []
        for _ in range(6):
            master.advance()
            values.append(master.values.copy())
        runs.append((float(master.time), np.array(values)))
        master.restore_state(snapshot)
    master.free_snapshot(snapshot)
    assert runs[0][0] == runs[1][0] == runs[2][0] == pytest.approx(0.55)
    assert np.array_equal(runs[0][1], runs[1][1]) and np.array_equal(runs[0][1], runs[2][1])
    assert a.live_states == b.live_states == 0


def test_input_derivatives_give_start_value_and_slope():
    log: list = []
    ramp = Capabilities(True, True, can_interpolate_inputs=True)
    a, b = fake_pair(log, capabilities=ramp)
    settings = CouplingSettings(input_derivatives=True, acceleration="constant",
                                initial_relaxation=1.0, max_iterations=60)
    master = Master([a, b], LOOP, StepControl(0.1), settings, 0.0, 1.0)
    master.advance()
    start = dict(zip(master.interface_names, master.values, strict=True))
    log.clear()
    master.advance()
    end = dict(zip(master.interface_names, master.values, strict=True))
    b_values = [d for s, c, d in log if s == "b" and c == "set_real"]
    b_slopes = [d for s, c, d in log if s == "b" and c == "set_real_input_derivatives"]
    # b is set to the value at the start of the step and ramps to the end value
    assert all(d["y"] == start["a.y"] for d in b_values)
    assert b_slopes[-1]["y"] == pytest.approx((end["a.y"] - start["a.y"]) / 0.1, rel=1e-5)

    plain = fake_pair([])
    with pytest.raises(CouplingError, match="canInterpolateInputs=false"):
        Master(list(plain), LOOP, StepControl(0.1), settings, 0.0, 1.0)


def test_start_values_are_set_before_initialization_and_checked():
    log: list = []
    parameter = VariableInfo("gain", 10, "Real", "parameter", variability="fixed")
    a, b = fake_pair(log, a_extra=[parameter])
    master = Master([a, b], LOOP, StepControl(0.1), CouplingSettings(), 0.0, 1.0,
                    start_values={"a": {"gain": 2.5}})
    master.initialize()
    sequence = calls(log, "set_value", "enter_initialization_mode")
    assert sequence.index(("a", "set_value")) < sequence.index(("a", "enter_initialization_mode"))
    assert ("a", "set_value", ("gain", 2.5)) in log
    with pytest.raises(CouplingError) as caught:
        Master(list(fake_pair([], a_extra=[parameter])), LOOP, StepControl(0.1),
               CouplingSettings(), 0.0, 1.0, start_values={"a": {"gain": "x", "u": 1.0}})
    text = str(caught.value)
    assert "start value a.gain = 'x': the variable is of type Real" in text
    assert "start value a.u: this input is connected" in text


def test_tolerance_rules_by_pattern_and_unit():
    assert name_matches("contact[*].force", "contact[12].force")
    assert not name_matches("contact[1].*", "contact1.force")  # brackets are literal
    settings = CouplingSettings(tolerances=(ToleranceRule(unit="N", atol=1e-3),
                                            ToleranceRule(pattern="*.rail_z", atol=1e-12)))
    assert settings.tolerance_for("v.contact[1].force", "contact[1].force", "N").atol == 1e-3
    assert settings.tolerance_for("t.contact[1].rail_z", "contact[1].rail_z", "m").atol == 1e-12
    assert settings.tolerance_for("t.other", "other", None).atol == 1e-10  # the default rule
    with pytest.raises(ValueError, match=r"ToleranceRule.rtol = -1.0: must be a finite"):
        ToleranceRule(rtol=-1.0)
    with pytest.raises(ValueError, match=r"StepControl.min_step = 2.0: must be <= max_step"):
        StepControl(1.0, min_step=2.0)
    with pytest.raises(ValueError, match="CouplingSettings.scheme = 'gs': must be one of"):
        CouplingSettings(scheme="gs")


def test_connect_by_name_builds_the_mirror_connections():
    log: list = []
    a = FakeSlave("vehicle", ["contact[1].rail_z"],
                  ["contact[1].force", "contact[1].compression"], log)
    b = FakeSlave("track", ["contact[1].force"], ["contact[1].rail_z", "sleeper_z"], log)
    connections, problems = connect_by_name([a, b], ["contact[*]*"])
    # a monitor output that matches the pattern but feeds nothing is no problem by itself
    assert problems == []
    assert {str(c) for c in connections} == {
        "track.contact[1].rail_z -> vehicle.contact[1].rail_z",
        "vehicle.contact[1].force -> track.contact[1].force"}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # iterative coupling does not warn
        Master([a, b], connections, StepControl(0.1), CouplingSettings(), 0.0, 1.0)


class _Wobbling(FakeSlave):
    """A fake whose output changes by up to `wobble` (relative) with every read: outputs
    settled to the last bits (wobble 1 ulp) or not settled at all (wobble 1e-3)."""

    def __init__(self, *args, wobble: float, **kwargs):
        super().__init__(*args, **kwargs)
        self.wobble, self.reads = wobble, 0

    def _output(self, name: str) -> float:
        self.reads += 1
        return (1.0 + super()._output(name)) * (1.0 + self.wobble * np.sin(1.3 * self.reads))


@pytest.mark.parametrize(("wobble", "warns"), [(2.2e-16, False), (1e-3, True)])
def test_initial_sweeps_settle_at_the_coupling_tolerance(wobble, warns, caplog):
    # issue 20: values that flip in the last bits (here by one ulp) are settled; the sweeps
    # compare with the coupling tolerances (default rtol 1e-6), not for exact equality
    log: list = []
    a, b = fake_pair(log)
    # b's output does not depend on its input, so the values settle in one sweep but for
    # the wobble
    wobbling = _Wobbling("b", ["y"], ["u"], log, gain=-1.0, drift=1.0, wobble=wobble)
    master = Master([a, wobbling], LOOP, StepControl(0.1), CouplingSettings(), 0.0, 1.0)
    caplog.set_level("WARNING", logger="orchestrator")
    master.initialize(max_sweeps=10)
    warned = "did not settle in 10 sweeps" in caplog.text
    assert warned == warns
    a_sets = len([c for s, c, _ in log if s == "a" and c == "set_real"])
    # a sweep sets a's input once: settled after the second sweep (the first one moves the
    # values from the start values), or all 10 sweeps when the values never settle
    assert a_sets == (10 if warns else 2)


class _RefusesUntilSet(FakeSlave):
    """A slave whose outputs are undefined (FmuCallError, as an FMU's fmi2Error) until the
    master has set its input: a track FMU whose default wheel positions are off a short track."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.input_set = False

    def set_real(self, vrs, values):
        self.input_set = True
        super().set_real(vrs, values)

    def get_real(self, vrs):
        if not self.input_set:
            from railcosim_orchestrator.errors import FmuCallError

            raise FmuCallError(f"FMU '{self.name}': fmi2GetReal failed with status 3 (error)")
        return super().get_real(vrs)


def test_initialisation_waits_for_an_fmu_that_needs_its_inputs_first():
    """The first read of the initialisation tolerates an FMU that refuses outputs for its start
    inputs: its values are unknown (not passed on) until the sweep has set its inputs, and the
    sweeps then settle as usual; outside the first read such a refusal is an error."""
    log: list = []
    track = _RefusesUntilSet("a", ["u"], ["y"], log)
    _, vehicle = fake_pair(log)
    master = Master([track, vehicle], LOOP, StepControl(0.1), CouplingSettings(), 0.0, 1.0)
    master.initialize(max_sweeps=10)
    assert np.all(np.isfinite(master.values))
    # the vehicle never got a NaN input: its inputs were only set from known values
    vehicle_inputs = [d for s, c, d in log if s == "b" and c == "set_real"]
    assert vehicle_inputs and all(np.isfinite(v) for d in vehicle_inputs for v in d.values())
