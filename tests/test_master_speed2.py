"""The master's integer clock and merged reads (issue 15, session 8) against the paths they
replace, bit for bit.

`Master._integer_clock` works the steps of fixed step control out in integer ticks instead of
Fractions; `Master._merge_reads` reads the step-Jacobian values in the same fmi2GetReal call
as the outputs. Both are class switches: False gives the previous code path, which every
test here runs next to the new one, comparing every value the master sets, every
(t, h) it passes to doStep, the recorded times and values and the step statistics with ==
(floats bit for bit, times as exact Fractions). The schedules are chosen where floats would
drift or land off the grid: a start time of 0.1 s, 1 ms steps summed over 437 steps, output
times that clip steps, slivers halved by `_clip`, rejections (halving, a shrink factor of 0.3
whose steps leave the ticks), growth and realignment, pauses at given times and restores of
snapshots.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from fmus_oscillator.linear_fakes import linear_pair
from railcosim_orchestrator.api import run_master
from railcosim_orchestrator.connections import Connection
from railcosim_orchestrator.master import Master
from railcosim_orchestrator.recording import Recorder
from railcosim_orchestrator.settings import CouplingSettings, StepControl

LOOP = [Connection("a", "y1", "b", "y1"), Connection("a", "y2", "b", "y2"),
        Connection("b", "u1", "a", "u1"), Connection("b", "u2", "a", "u2")]


def _logged(slave, log: list) -> None:
    """Log every set_real, do_step and get_real of `slave` (values as passed / returned)."""
    set_real, do_step, get_real = slave.set_real, slave.do_step, slave.get_real

    def logged_set(vrs, values):
        log.append((slave.name, "set", tuple(vrs), tuple(values)))
        set_real(vrs, values)

    def logged_step(t, h):
        log.append((slave.name, "step", t, h))
        return do_step(t, h)

    def logged_get(vrs):
        values = get_real(vrs)
        log.append((slave.name, "get", tuple(values)))
        return values

    slave.set_real, slave.do_step, slave.get_real = logged_set, logged_step, logged_get


def _discard_windows(windows):
    """discard(t, h): True for steps longer than the window's limit starting in it."""
    def discard(t, h):
        return any(low <= t < high and h > limit for low, high, limit in windows)
    return discard


TEN_MS = StepControl(max_step=0.01)


def _run(new: bool, monkeypatch, *, stop=0.437, start=0.1, step=TEN_MS, interval=None,
         discard=None, pauses=(), restore_at=None, acceleration="newton"):
    """A run of the linear pair with the new paths on or off: (log, result, times, master)."""
    log: list = []
    with monkeypatch.context() as patch:
        patch.setattr(Master, "_integer_clock", new)
        patch.setattr(Master, "_merge_reads", new)
        a, b = linear_pair(discard=discard)
        for slave in (a, b):
            _logged(slave, log)
        master = Master([a, b], LOOP, step, CouplingSettings(acceleration=acceleration),
                        start_time=start, stop_time=stop, output_interval=interval,
                        records=[("a", "y1"), ("b", "u2")])
        recorder = Recorder()
        times = []
        for until in [*pauses, None]:
            run_master(master, until=until, recorder=recorder)
            times.append(master.time)
            if restore_at is not None and until == restore_at:
                snapshot = master.save_state()
                run_master(master, until=stop, recorder=Recorder())
                times.append(master.time)
                master.restore_state(snapshot)
                master.free_snapshot(snapshot)
                times.append(master.time)
        return log, recorder.result(), times, master


def _same(one, two) -> None:
    (log1, result1, times1, _), (log2, result2, times2, _) = one, two
    assert times1 == times2 and all(type(t) is Fraction for t in times1)
    assert np.array_equal(result1.time, result2.time)
    assert np.array_equal(result1.values, result2.values)
    for name in result1.steps:
        assert np.array_equal(result1.steps[name], result2.steps[name], equal_nan=True), name
    sets = [entry for entry in log1 if entry[1] != "get"]
    assert sets == [entry for entry in log2 if entry[1] != "get"]  # every set, every doStep


SCHEDULES = {
    "1 ms from 0.1 s": dict(step=StepControl(max_step=0.001), stop=0.537),
    "output times clip the steps": dict(interval=0.025),
    "a sliver halved at the end": dict(stop=0.442),
    "the output interval a multiple of the step": dict(step=StepControl(max_step=0.002),
                                                       interval=0.006, stop=0.3),
    "rejections, growth, realignment": dict(
        interval=0.03, discard=_discard_windows([(0.15, 0.16, 0.004), (0.2, 0.2001, 0.001)])),
    "shrink 0.3: steps off the ticks": dict(
        step=StepControl(max_step=0.01, shrink_factor=0.3, growth_factor=1.7),
        discard=_discard_windows([(0.13, 0.14, 0.005), (0.3, 0.31, 0.0001)])),
    "pauses at given times": dict(interval=0.02, pauses=(0.1234, 0.2, 0.35)),
    "a restored snapshot": dict(pauses=(0.25,), restore_at=0.25,
                                discard=_discard_windows([(0.3, 0.31, 0.004)])),
    "iqn-ils": dict(acceleration="iqn-ils", interval=0.025),
    "a negative start time": dict(start=-0.05, interval=0.02, stop=0.3),
}


@pytest.mark.parametrize("schedule", SCHEDULES)
def test_integer_clock_gives_the_fraction_schedule_bit_for_bit(monkeypatch, schedule):
    options = SCHEDULES[schedule]
    new = _run(True, monkeypatch, **options)
    old = _run(False, monkeypatch, **options)
    _same(new, old)
    steps = new[1].steps
    assert len(steps["step"]) > 20 and np.mean(steps["total_iterations"]) > 1.2  # iterated
    if "discard" in options:
        assert steps["rejections"].sum() >= 2  # the rejections happened


def test_integer_clock_lands_on_the_exact_times(monkeypatch):
    """437 steps of 1 ms from 0.1 s: every communication point is float(0.1 + k / 1000) (a
    float sum would drift by several ulps), and the clock kept the time in ticks."""
    log, result, times, master = _run(True, monkeypatch, step=StepControl(max_step=0.001),
                                      stop=0.537)
    expected = [float(Fraction(1, 10) + Fraction(k, 1000)) for k in range(438)]
    assert result.time.tolist() == expected
    drifting = np.cumsum([0.1] + [0.001] * 437)
    assert np.count_nonzero(drifting != np.array(expected)) > 100  # floats would drift
    starts = [entry[2] for entry in log if entry[:2] == ("a", "step")]
    assert sorted(set(starts)) == expected[:-1]
    assert master._ticks is not None and times[-1] == Fraction(537, 1000)


def test_merged_reads_give_the_same_jacobians_with_fewer_calls(monkeypatch):
    """The first pass of a step reads outputs and step-Jacobian values in one call per slave:
    the same values (the Newton iterates above are bit for bit), one call fewer per slave."""
    new = _run(True, monkeypatch, stop=0.2)
    old = _run(False, monkeypatch, stop=0.2)
    _same(new, old)
    reads = [sum(entry[1] == "get" for entry in run[0]) for run in (new, old)]
    assert reads[0] == reads[1] - 2 * new[3].jacobian_reads
    assert new[3].jacobian_reads == old[3].jacobian_reads > 5


def test_refused_advances_keep_their_messages(monkeypatch):
    for new in (True, False):
        with monkeypatch.context() as patch:
            patch.setattr(Master, "_integer_clock", new)
            master = Master(list(linear_pair()), LOOP, StepControl(max_step=0.01),
                            CouplingSettings(), start_time=0.1, stop_time=0.2)
            master.advance()
            with pytest.raises(ValueError, match=r"cannot advance from t = 0.11 s to 0.3 s "
                                                 r"\(stop time 0.2 s\)"):
                master.advance(0.3)
            with pytest.raises(ValueError, match="cannot advance from t = 0.11 s to 0.105 s"):
                master.advance(0.105)
            master.close()


@pytest.mark.parametrize("seed", range(3))
def test_tick_floats_equal_the_fraction_floats(seed):
    """float(n / d) of two ints and float(Fraction(n, d)) are the same correctly rounded float,
    reduced or not (what the clock relies on), also for large and awkward numbers."""
    rng = np.random.default_rng(seed)
    for _ in range(2000):
        d = int(rng.integers(1, 10**6)) * 10 ** int(rng.integers(0, 12)) * 2 ** int(
            rng.integers(0, 8))
        n = int(rng.integers(0, 10**9)) * int(rng.integers(1, 10**6))
        assert n / d == float(Fraction(n, d))


def _extrapolate_loop(times, values, time, order):
    """acceleration.extrapolate as it was before its three-point case was written out."""
    used = min(order, len(times) - 1) + 1
    ts, ys = list(times)[-used:], list(values)[-used:]
    result = None
    for i, (ti, yi) in enumerate(zip(ts, ys, strict=True)):
        weight = 1.0
        for j, tj in enumerate(ts):
            if j != i:
                weight *= (time - tj) / (ti - tj)
        term = weight * np.asarray(yi, dtype=float)
        result = 0.0 + term if result is None else result + term
    return result


def test_three_point_extrapolation_equals_the_loop_bit_for_bit():
    from railcosim_orchestrator.acceleration import extrapolate

    rng = np.random.default_rng(7)
    for trial in range(300):
        t0 = float(rng.uniform(0, 10))
        steps = rng.uniform(1e-6, 1e-2, size=3) if trial % 2 else np.full(3, 1e-4)
        times = [t0, t0 + steps[0], t0 + steps[0] + steps[1]]
        values = [rng.normal(size=6) * 10.0 ** rng.integers(-8, 8) for _ in range(3)]
        if trial % 7 == 0:
            values[0][0] = -0.0
            values[1][0] = values[2][0] = 0.0
        for order in (2, 3):
            new = extrapolate(times, values, times[-1] + steps[2], order)
            old = _extrapolate_loop(times, values, times[-1] + steps[2], order)
            assert np.array_equal(new, old) and new.tobytes() == old.tobytes()


@pytest.mark.slow  # two FMU builds and the 30-bay modal model (cached per session)
def test_merged_reads_on_the_project_fmus(host_case, host_modal_cache, ci_track, monkeypatch):
    """The project's FMUs (they declare step Jacobians: Newton, as the paper case): reading the
    Jacobian values in the outputs' fmi2GetReal call sets the same values in every pass and
    gives the same results, bit for bit, with 2 fmi2GetReal calls fewer per step."""
    import dataclasses

    from railcosim_orchestrator.api import run_case
    from railcosim_orchestrator.case import load_case
    from railcosim_orchestrator.fmu import FmuSlave

    ci_track("rigid")  # the model the track FMU finds in $RAILCOSIM_CACHE_DIR
    case = dataclasses.replace(load_case(host_case), stop_time=0.003)
    runs = []
    for merged in (True, False):
        sent, reads = [], []
        set_real, get_real = FmuSlave.set_real, FmuSlave.get_real

        def logged_set(self, vrs, values, sent=sent, set_real=set_real):
            sent.append((self.name, tuple(vrs), tuple(values)))
            set_real(self, vrs, values)

        def logged_get(self, vrs, reads=reads, get_real=get_real):
            reads.append(self.name)
            return get_real(self, vrs)

        with monkeypatch.context() as patch:
            patch.setattr(Master, "_merge_reads", merged)
            patch.setattr(FmuSlave, "set_real", logged_set)
            patch.setattr(FmuSlave, "get_real", logged_get)
            result = run_case(case, output_dir=None, progress=False)
        runs.append((sent, len(reads), result))
    (sent_new, reads_new, new), (sent_old, reads_old, old) = runs
    steps = len(new.steps["step"])
    assert steps == 30 and new.mean_iterations > 1.5
    assert sent_new == sent_old
    assert np.array_equal(new.values, old.values) and np.array_equal(new.time, old.time)
    for name in new.steps:
        assert np.array_equal(new.steps[name], old.steps[name], equal_nan=True), name
    assert reads_old - reads_new == 2 * steps  # both FMUs declare: one call fewer each
