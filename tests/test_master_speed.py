"""The faster paths of the master and the FMI layer (issue 15) against the paths they replace.

Each fast path must give the previous one's numbers bit for bit (and its messages word for
word): the direct ctypes calls of `FmuSlave` against fmpy's, the LAPACK gufuncs of
`acceleration.least_squares` / `solve` against np.linalg.lstsq / solve, the interface
Jacobian assembled from its cached structure against `assemble_full`, the FMI adapter's
vectorised getters and setters against its per-variable path, the recorder's step rows against
dataclasses.astuple. How fast they are is measured by benchmarks/bench_master_pass.py.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from fmus_oscillator.linear_fakes import linear_pair
from fmus_oscillator.reference import TwoMassOscillator
from railcosim_orchestrator import acceleration, api
from railcosim_orchestrator.connections import Connection
from railcosim_orchestrator.fmu import FmuSlave
from railcosim_orchestrator.master import Master, StepStats
from railcosim_orchestrator.recording import _row
from railcosim_orchestrator.settings import CouplingSettings, StepControl

OSCILLATOR = TwoMassOscillator().released_in_first_mode()


def _oscillator_run(fmus, monkeypatch, previous: bool, acceleration_name: str):
    """A 0.2 s oscillator run with every value the master sets on an FMU logged."""
    sent: list[tuple[str, tuple[int, ...], tuple[float, ...]]] = []
    original = FmuSlave.set_real

    def logged(self, vrs, values):
        sent.append((self.name, tuple(vrs), tuple(values)))
        original(self, vrs, values)

    with monkeypatch.context() as patch:
        patch.setattr(FmuSlave, "set_real", logged)
        if previous:  # fmpy's calls and numpy's wrappers, as before issue 15
            patch.setattr(FmuSlave, "_direct_functions", lambda self: None)
            patch.setattr(acceleration, "least_squares",
                          lambda v, b: np.linalg.lstsq(v, b, rcond=None)[0])
            patch.setattr(acceleration, "solve", np.linalg.solve)
        result = api.run(fmus, 0.2, StepControl(1e-3),
                         CouplingSettings(acceleration=acceleration_name),
                         interface=("coupling.*",), start_values=OSCILLATOR.start_values(),
                         records=["mass2.position"])
    return result, sent


@pytest.mark.parametrize("acceleration_name", ["iqn-ils", "aitken"])
def test_direct_fmi_calls_and_lapack_calls_give_the_previous_iterates_bit_for_bit(
        oscillator_fmus, monkeypatch, acceleration_name):
    new, new_sent = _oscillator_run(oscillator_fmus, monkeypatch, False, acceleration_name)
    old, old_sent = _oscillator_run(oscillator_fmus, monkeypatch, True, acceleration_name)
    assert len(new.time) == 201 and np.mean(new.steps["total_iterations"]) > 1.5  # iterated
    assert new_sent == old_sent  # every iterate, every pass: the same floats
    assert np.array_equal(new.values, old.values)
    for name in new.steps:
        assert np.array_equal(new.steps[name], old.steps[name], equal_nan=True), name


def test_direct_calls_keep_fmpys_error_messages(oscillator_fmus):
    slave = FmuSlave.load(oscillator_fmus["mass1"], "mass1")
    try:
        assert slave._direct is not None  # the direct path is the one tested
        force = slave.variables["coupling.force"].value_reference
        slave.setup_experiment(0.0, 1.0)
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
        slave.set_real([force], [2.5])
        assert slave.get_real([force]) == [2.5]
        slave.set_real([force], [1.0, 2.0])  # one value too many: fmpy's path, as before
    except Exception as error:
        assert "fmi2SetReal failed" in str(error) and "mass1" in str(error)
    else:
        raise AssertionError("two values for one variable were accepted")
    finally:
        slave.free()


@pytest.mark.parametrize("shape", [(1, 1), (4, 1), (4, 3), (6, 6), (3, 5), (8, 2)])
def test_least_squares_and_solve_equal_numpy_bit_for_bit(shape):
    rng = np.random.default_rng(sum(shape))
    m, n = shape
    for trial in range(20):
        v = rng.normal(size=shape) * 10.0 ** rng.integers(-6, 6)
        if trial % 5 == 4 and n > 1:
            v[:, -1] = v[:, 0]  # rank-deficient: gelsd's minimum-norm solution
        b = rng.normal(size=m)
        assert np.array_equal(acceleration.least_squares(v, b),
                              np.linalg.lstsq(v, b, rcond=None)[0])
        a = rng.normal(size=(m, m)) + 3 * np.eye(m)
        assert np.array_equal(acceleration.solve(a, b), np.linalg.solve(a, b))
    with pytest.raises(np.linalg.LinAlgError):
        acceleration.solve(np.zeros((m, m)), np.ones(m))


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_assembled_jacobian_equals_the_full_computation(scheme):
    connections = [Connection("a", "y1", "b", "y1"), Connection("a", "y2", "b", "y2"),
                   Connection("b", "u1", "a", "u1"), Connection("b", "u2", "a", "u2")]
    master = Master(list(linear_pair()), connections, StepControl(max_step=0.01),
                    CouplingSettings(acceleration="newton", scheme=scheme))
    jacobian = master._jacobian
    rng = np.random.default_rng(3)
    for trial in range(30):
        values = [None if not jacobian.value_refs(j) else
                  list(rng.normal(size=len(jacobian.value_refs(j)))) for j in range(2)]
        if trial % 3 == 1:  # an exact zero and an unreadable (NaN) derivative
            values[0][0] = 0.0
            values[1][-1] = math.nan
        if trial % 3 == 2:
            values[0] = [math.inf] * len(values[0])
        fast, complete = jacobian.assemble(values)
        full, full_complete = jacobian.assemble_full(values)
        assert np.array_equal(fast, full) and complete == full_complete
    assert len(jacobian._complete) <= 4  # one entry per pattern


def _vehicle_slave():
    from railcosim_fmus.vehicle.railcosim_vehicle_fmu import RailcosimVehicle

    slave = RailcosimVehicle(instance_name="vehicle", resources=None, visible=False)
    return slave, {variable.name: vr for vr, variable in slave.vars.items()}


def _messages(slave) -> list[str]:
    messages = [str(message) for message in slave.log_queue]
    slave.log_queue.clear()
    return messages


def test_vectorised_adapter_calls_equal_the_per_variable_path():
    """A list of value references (as pythonfmu passes them) takes the vectorised path, any
    other sequence the per-variable one: same values, same state, same messages."""
    from railcosim_fmus.fmi_adapter import glue
    from railcosim_fmus.fmi_adapter.spec import VariableSpec

    slaves = [_vehicle_slave(), _vehicle_slave()]  # vectorised, per-variable
    inputs = [f"contact[{i}].{v}" for i in (1, 2) for v in ("rail_z", "rail_vz")]
    outputs = [f"contact[{i}].{v}" for i in (1, 2) for v in ("x", "force", "compression")]

    def both(call, names, *values):
        results = []
        for (slave, vr), as_list in zip(slaves, (True, False), strict=True):
            refs = [vr.get(name, 999) for name in names]
            results.append(call(slave, refs if as_list else tuple(refs), *values))
        return results, [_messages(slave) for slave, _ in slaves]

    def get(slave, refs):
        return glue._get(slave, "Real", "fmi2GetReal", refs)

    def set_(slave, refs, values):
        return glue._set(slave, "Real", "fmi2SetReal", refs, values)

    for slave, _ in slaves:
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
        _messages(slave)
    cases = [
        (set_, inputs, [1e-5, 2e-3, -3e-5, 4e-3]),
        (get, outputs),
        (set_, inputs, [1e-5, "not a number", math.nan, 4e-3]),
        (get, [*outputs, "speed"]),
        (set_, [*inputs[:2], "speed"], [1.0, 2.0, 3.0]),  # a fixed parameter: refused
        (get, [inputs[0], "wheelset_count", "no such variable"]),  # an Integer, unknown
        (set_, inputs, [1.0, 2.0]),  # too few values
    ]
    logged = 0
    for call, names, *values in cases:
        (fast, slow), (fast_log, slow_log) = both(call, names, *values)
        logged += bool(fast_log)
        assert repr(fast) == repr(slow)  # NaN included
        assert fast_log == slow_log
        if call is set_:
            now = both(get, inputs)[0]
            assert repr(now[0]) == repr(now[1])
    assert logged == 4  # the four bad calls were refused with messages
    fast_glue = slaves[0][0].fmi
    assert any(fast_glue.readers.values()) and any(fast_glue.writers.values())  # vectorised
    assert not slaves[1][0].fmi.readers and not slaves[1][0].fmi.writers  # per variable
    # a getter that raises: the same fallback and message on both paths
    for slave, vr in slaves:
        slave.fmi.getters[vr["contact[1].force"]] = ("contact[1].force", lambda: 1 / 0)
        slave.vars[vr["contact[1].force"]].getter = glue._guarded_getter(
            slave.fmi, VariableSpec("contact[1].force", "output", "continuous", "N", ""),
            lambda: 1 / 0)
        slave.fmi.readers.clear()
    (fast, slow), (fast_log, slow_log) = both(get, outputs)
    assert math.isnan(fast[1]) and math.isnan(slow[1]) and fast_log == slow_log
    assert any("reading contact[1].force failed" in m for m in fast_log)
    for slave, _ in slaves:
        slave.terminate()
        _messages(slave)
    (fast, slow), (fast_log, slow_log) = both(set_, inputs, [1.0, 2.0, 3.0, 4.0])
    assert fast_log == slow_log and len(fast_log) == 4  # refused after fmi2Terminate


def test_step_rows_equal_astuple():
    stats = StepStats(3, 0.25, 1e-4, 2, 5, 0.5, 1, 1, math.nan, -1, 0)
    assert _row(stats) == dataclasses.astuple(stats)
    assert all(type(a) is type(b) for a, b in zip(_row(stats), dataclasses.astuple(stats),
                                                   strict=True))


def test_cached_output_times_equal_the_formula():
    from fractions import Fraction

    connections = [Connection("a", "y1", "b", "y1"), Connection("a", "y2", "b", "y2"),
                   Connection("b", "u1", "a", "u1"), Connection("b", "u2", "a", "u2")]
    master = Master(list(linear_pair()), connections, StepControl(max_step=0.01),
                    CouplingSettings(), start_time=0.1, stop_time=20.0, output_interval=0.03)
    start, interval = master.start_time, master.output_interval
    rng = np.random.default_rng(5)
    time, hits = start, 0
    for _ in range(400):
        # forward by 7.5 ms times 1..5 (output every 30 ms), sometimes back (a restore)
        time += Fraction(3 * int(rng.integers(1, 6)), 400) if rng.random() > 0.1 else \
            -Fraction(3 * int(rng.integers(0, 4)), 400)
        time = min(max(time, start), master.stop_time)
        master.time = time
        expected = (time - start) % interval == 0 or time == master.stop_time
        # first against the cache of the previous time (as after a step), then anew
        assert master.at_output_time() == expected
        hits += expected and time < master.stop_time
        k = (time - start) // interval + 1
        assert master._next_output() == start + k * interval
        assert master.at_output_time() == ((time - start) % interval == 0 or
                                           time == master.stop_time)
    assert hits > 10  # output times were hit


def test_quick_filter_keeps_the_columns_numpy_keeps():
    """IQN-ILS's filter decisions in Python floats equal numpy's or defer to them (None)."""
    accelerator = acceleration.IQNILS()
    rng = np.random.default_rng(11)
    deferred = 0
    for trial in range(400):
        m, n = int(rng.integers(1, 9)), int(rng.integers(1, 9))
        v = rng.normal(size=(m, n)) * 10.0 ** rng.integers(-8, 8)
        if n > 1 and trial % 2:  # a column dependent on the others up to a relative 1e-8
            ratio = 1e-8 * (1.0 + rng.choice([0.0, 1e-12, 1e-3, -1e-3, 1.0, -0.5]))
            mix = v[:, :-1] @ rng.normal(size=n - 1)
            noise = rng.normal(size=m)
            v[:, -1] = mix + ratio * np.linalg.norm(mix) * noise / np.linalg.norm(noise)
        if trial % 13 == 0:
            v[:, 0] = 0.0
        quick = accelerator._kept_quickly(v)
        deferred += quick is None
        assert quick is None or quick == accelerator._kept(v), trial
    assert 0 < deferred < 100  # the ratios within the band deferred to numpy
    assert accelerator._kept_quickly(np.array([[np.nan, 1.0]])) is None
    assert accelerator._kept_quickly(np.array([[1e-200, 1.0]])) is None
