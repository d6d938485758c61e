"""The master's float paths (issue 15, session 8, round 2) against the numpy code they
replace, bit for bit.

`Master._float_paths` works the convergence test of every pass and the error estimate of
every accepted step out in Python floats over the tear variables; False gives the numpy
code as it was. Elementwise IEEE arithmetic is the same in both (no reduction is reordered),
so every iterate, residual and estimate must be equal with ==. The runs of the linear pair
(test_master_speed2's schedules, and error step control, where the estimate decides
rejections and step sizes) compare every value set, every doStep (t, h), the results and
the step statistics; the helpers are compared directly with the numpy expressions on random
values and on the cases they hand back to numpy (None): NaN, inf, zero scales, overflow.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from fmus_oscillator.linear_fakes import linear_pair
from railcosim_orchestrator.api import run_master
from railcosim_orchestrator.master import Master
from railcosim_orchestrator.recording import Recorder
from railcosim_orchestrator.schedule import chord_deviation, scaled
from railcosim_orchestrator.settings import CouplingSettings, StepControl
from test_master_speed2 import LOOP, SCHEDULES, _logged, _same
from test_master_speed2 import _run as _run_clock


def _run(new: bool, monkeypatch, **options):
    with monkeypatch.context() as patch:
        patch.setattr(Master, "_float_paths", new)
        return _run_clock(True, monkeypatch, **options)


@pytest.mark.parametrize("schedule", SCHEDULES)
def test_float_paths_give_the_numpy_iterates_bit_for_bit(monkeypatch, schedule):
    options = SCHEDULES[schedule]
    new = _run(True, monkeypatch, **options)
    old = _run(False, monkeypatch, **options)
    _same(new, old)
    steps = new[1].steps
    assert len(steps["step"]) > 20 and np.mean(steps["total_iterations"]) > 1.2  # iterated
    assert np.isfinite(steps["error_estimate"][2:]).all()  # estimated


def _error_controlled(new: bool, monkeypatch, tolerance: float):
    log: list = []
    with monkeypatch.context() as patch:
        patch.setattr(Master, "_float_paths", new)
        a, b = linear_pair()
        for slave in (a, b):
            _logged(slave, log)
        control = StepControl(max_step=0.05, control="error", error_tolerance=tolerance,
                              initial_step=0.001)
        master = Master([a, b], LOOP, control, CouplingSettings(acceleration="newton"),
                        stop_time=0.6, records=[("a", "y1")])
        result = run_master(master, recorder=Recorder()).result()
        report = master.error_report()
        master.close()
    return log, result, report


@pytest.mark.parametrize("tolerance", [1e-3, 1e-5])
def test_error_control_decides_the_same_steps(monkeypatch, tolerance):
    """Error control: the estimate sets every step size and rejects steps; the float path
    gives the same schedule, values, statistics and the same run report."""
    (log1, result1, report1), (log2, result2, report2) = (
        _error_controlled(new, monkeypatch, tolerance) for new in (True, False))
    assert log1 == log2
    assert np.array_equal(result1.time, result2.time)
    assert np.array_equal(result1.values, result2.values)
    for name in result1.steps:
        assert np.array_equal(result1.steps[name], result2.steps[name], equal_nan=True), name
    assert report1 == report2
    sizes = np.diff(result1.time)
    assert len(set(sizes.round(12))) > 3  # the step size changed
    if tolerance == 1e-5:
        assert result1.steps["error_rejections"].sum() >= 1  # the estimate rejected steps


def _numpy_estimate(master, t_end, values):
    """`Master._estimate`'s numpy expressions (its code before the float path)."""
    (t0, y0), (t1, y1) = master._history[-2], master._history[-1]
    error = chord_deviation((t0, t1, t_end), (y0, y1, values))
    tear = master._tear
    magnitude = np.maximum(master._error_magnitude[tear], np.abs(values[tear]))
    estimate, k = scaled(error[tear], master._error_atol, magnitude,
                         master.step_control.error_tolerance)
    return (estimate, int(tear[k]) if k >= 0 else -1), error[tear]


def _numpy_residual(master, fresh, x, start):
    tear = master._tear
    image = fresh[tear]
    tolerance = master._atol + master._rtol * np.maximum(start, np.maximum(np.abs(x),
                                                                           np.abs(image)))
    return float((np.abs(image - x) / tolerance).max())


def _master(atol=1e-6):
    master = Master(list(linear_pair()), LOOP, StepControl(max_step=0.01),
                    CouplingSettings(acceleration="newton"))
    master._atol = np.full(len(master._tear), atol)
    master._atol_list = master._atol.tolist()
    master._error_atol = master._atol.copy()
    master._error_atol_list = master._atol_list.copy()
    return master


def test_float_helpers_equal_the_numpy_expressions_on_random_values():
    """20000 random cases over 12 decades, signed values and exact ties of the largest ratio
    (np.argmax and list.index both take the first): the same floats and indices."""
    rng = np.random.default_rng(7)
    master = _master()
    n = len(master._sources)
    for trial in range(20000):
        scale = 10.0 ** rng.integers(-6, 6)
        values = [rng.normal(size=n) * scale for _ in range(3)]
        if trial % 10 == 0:
            values[2] = values[1].copy()  # equal ratios: the first index wins
        times = sorted(rng.uniform(0, 1, size=3))
        if times[0] == times[1] or times[1] == times[2]:
            continue
        master._history.clear()
        master._history.extend([(times[0], values[0]), (times[1], values[1])])
        master._error_magnitude = np.abs(rng.normal(size=n)) * scale
        expected, error = _numpy_estimate(master, times[2], values[2])
        assert master._estimate_in_floats(times[2], values[2]) == expected
        assert np.array_equal(master._pending_error, error)
        x = values[0][master._tear]
        start = np.abs(values[1][master._tear])
        quick = master._residual_in_floats(values[2], x, start.tolist())
        assert quick == _numpy_residual(master, values[2], x, start)


def test_float_helpers_leave_the_odd_cases_to_numpy():
    """None (numpy decides, with its warnings) where floats could differ: a value that is not
    finite, a zero or overflowing scale, equal times."""
    master = _master(atol=0.0)
    n = len(master._sources)
    ones = np.ones(n)
    tear = master._tear
    start = [0.0] * len(tear)
    for fresh, x in [(np.full(n, np.nan), ones[tear]), (ones, np.full(len(tear), np.inf)),
                     (ones, np.full(len(tear), np.nan)), (np.full(n, 1e308), -ones[tear] * 1e308),
                     (np.zeros(n), np.zeros(len(tear)))]:  # the last: zero scales
        assert master._residual_in_floats(fresh, x, start) is None
    master._history.extend([(0.0, ones), (0.1, ones)])
    master._error_magnitude = np.zeros(n)
    assert master._estimate_in_floats(0.1, ones) is None  # equal times
    assert master._estimate_in_floats(0.2, np.zeros(n)) is None  # zero scales (atol 0)
    master._error_magnitude = np.full(n, np.nan)
    assert master._estimate_in_floats(0.2, ones) is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # none of this warns on the float path
        master._atol_list = [1e-6] * len(tear)
        assert master._residual_in_floats(ones, ones[tear], start) == 0.0
    assert math.isnan(_numpy_estimate(master, 0.2, ones)[0][0])  # what numpy gives instead


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_jacobian_blocks_read_from_float_lists_as_from_arrays(scheme):
    """`_SlaveBlock.read` on lists of Python floats (what get_real gives: its short way) and
    on numpy floats (the way through `matrix_and_finite`): the same block, finiteness and
    pattern bytes; `assemble` (slices, put) equals `assemble_full` bit for bit, with exact
    zeros, signed zeros, NaN and inf among the values."""
    master = Master(list(linear_pair()), LOOP, StepControl(max_step=0.01),
                    CouplingSettings(acceleration="newton", scheme=scheme))
    jacobian = master._jacobian
    rng = np.random.default_rng(11)
    short = 0
    for trial in range(300):
        values = [rng.normal(size=len(jacobian.value_refs(j))).tolist() for j in range(2)]
        if trial % 4 == 1:
            values[0][0] = 0.0 if trial % 8 == 1 else -0.0
        if trial % 4 == 2:
            values[1][-1] = [math.nan, math.inf, -math.inf][trial % 3]
        for j, block in enumerate(jacobian.blocks):
            assert block is not None
            one = block.read(values[j])
            two = block.read([np.float64(v) for v in values[j]])  # not floats: the long way
            matrix, finite = block.matrix_and_finite(values[j])
            assert np.array_equal(one[0], matrix) and np.array_equal(two[0], matrix)
            assert one[1] == two[1] == finite
            assert one[2] == two[2] == (matrix != 0).tobytes()
            short += all(v and math.isfinite(v) for v in values[j])
        fast, complete = jacobian.assemble(values)
        full, full_complete = jacobian.assemble_full(values)
        assert np.array_equal(fast, full) and complete == full_complete
        assert fast.base is None  # a matrix of its own, not a view of the assembly's rows
    assert short > 300  # the short way was taken
    assert len(jacobian._complete) <= 6  # one entry per pattern, whichever way it was read



def test_step_statistics_made_and_read_quickly_are_the_dataclass():
    """`master._step_stats` gives the object StepStats(...) gives (==, hash, repr, pickle,
    frozen), and `recording._row` the fields getattr reads, in STEP_FIELDS order."""
    import dataclasses
    import pickle

    from railcosim_orchestrator.master import StepStats, _step_stats
    from railcosim_orchestrator.recording import STEP_FIELDS, _row

    values = (7, 0.123, 1e-3, 2, 5, 0.25, 1, 1, 0.5, 3, 0)
    quick, plain = _step_stats(*values), StepStats(*values)
    assert type(quick) is StepStats and quick == plain and hash(quick) == hash(plain)
    assert dataclasses.astuple(quick) == dataclasses.astuple(plain) == values
    assert repr(quick) == repr(plain)
    assert pickle.loads(pickle.dumps(quick)) == plain
    with pytest.raises(dataclasses.FrozenInstanceError):
        quick.step = 8  # type: ignore[misc]
    assert _row(quick) == tuple(getattr(plain, f) for f in STEP_FIELDS) == values
    unknown = _step_stats(*values[:8], math.nan, -1, 0)  # NaN estimate: the first step
    assert repr(unknown) == repr(StepStats(*values[:8], math.nan, -1, 0))
    with pytest.raises(ValueError):
        _step_stats(*values[:-1])  # every field must be given


def test_lapack_calls_set_and_restore_numpys_error_state():
    """`solve` / `least_squares` set numpy's error state as np.errstate does and restore it
    afterwards, also when the call raises (a singular matrix: LinAlgError, no warning)."""
    from railcosim_orchestrator import acceleration

    assert acceleration._ERROR_STATE is not None  # the direct path is the one tested
    before = np.geterr()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(np.linalg.LinAlgError):
            acceleration.solve(np.zeros((3, 3)), np.ones(3))
        assert np.geterr() == before
        with np.errstate(all="raise"):
            inside = np.geterr()
            a = np.array([[2.0, 1.0], [1.0, 3.0]])
            assert np.array_equal(acceleration.solve(a, np.ones(2)),
                                  np.linalg.solve(a, np.ones(2)))
            v = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 2.0]])
            assert np.array_equal(acceleration.least_squares(v, np.ones(3)),
                                  np.linalg.lstsq(v, np.ones(3), rcond=None)[0])
            assert np.geterr() == inside
    assert np.geterr() == before


@pytest.mark.parametrize("schedule", ["1 ms from 0.1 s", "iqn-ils"])
def test_size_limits_choose_the_numpy_paths_with_the_same_iterates(monkeypatch, schedule):
    """Beyond `Master._FLOAT_PATH_LIMIT` tear variables and `jacobian._QUICK_READ` Jacobian
    values the numpy code runs (faster there); the linear pair (2 tear variables) is run with
    both limits as shipped (the float paths and the short read run) and with both limits below
    its size (they do not), every iterate equal with ==."""
    from railcosim_orchestrator import jacobian

    calls = {"floats": 0, "arrays": 0}
    residual, matrix = Master._residual_in_floats, jacobian._SlaveBlock.matrix_and_finite

    def counted_residual(self, *args):
        calls["floats"] += 1
        return residual(self, *args)

    def counted_matrix(self, *args):
        calls["arrays"] += 1
        return matrix(self, *args)

    monkeypatch.setattr(Master, "_residual_in_floats", counted_residual)
    monkeypatch.setattr(jacobian._SlaveBlock, "matrix_and_finite", counted_matrix)
    shipped = _run(True, monkeypatch, **SCHEDULES[schedule])
    as_shipped = dict(calls)
    calls.update(floats=0, arrays=0)
    monkeypatch.setattr(Master, "_FLOAT_PATH_LIMIT", 1)
    monkeypatch.setattr(jacobian, "_QUICK_READ", 0)
    limited = _run(True, monkeypatch, **SCHEDULES[schedule])
    _same(shipped, limited)
    assert as_shipped["floats"] > 20 and calls["floats"] == 0
    if schedule != "iqn-ils":  # Newton: the step Jacobians are read and assembled
        # shipped: the short read for all but the first reads (zeros before the first step)
        assert calls["arrays"] > 20 and as_shipped["arrays"] < calls["arrays"] / 10
