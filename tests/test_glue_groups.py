"""Grouped getters and the per-call path of the FMI adapter glue (issue 15, speed).

A getter made by ``spec.grouped(source, index)`` reads ``source()[index]``; the glue's
vectorised get path calls each distinct source once per fmi2Get call and indexes it. These
tests hold that path to the per-variable one (a tuple of value references, which calls every
guarded getter by itself): the same values (compared by repr, NaN included), the same logged
messages; and the vehicle cores' grouped outputs to the quantities they name.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pythonfmu import Fmi2Slave
from railcosim_fmus.fmi_adapter import glue
from railcosim_fmus.fmi_adapter.spec import VariableSpec, grouped


class _CountedCore:
    """A minimal core: two groups of three Real outputs, one plain output, one input."""

    def __init__(self) -> None:
        self.calls = {"a": 0, "b": 0}
        self.fail: dict[str, Exception] = {}
        self.values = {"a": [1.5, -2.25, 1e-300], "b": [3.0, float("nan"), 7]}
        self.u = 0.0

    def _source(self, which: str):
        def source() -> list[float]:
            self.calls[which] += 1
            if which in self.fail:
                raise self.fail[which]
            return self.values[which]

        return source

    def variables(self):
        table = []
        for which in ("a", "b"):
            source = self._source(which)
            for k in range(4):  # index 3 is past the end: an IndexError of its own
                table.append((VariableSpec(f"{which}{k}", "output", "continuous", None, ""),
                              grouped(source, k), None))
        odd = lambda: self.values["a"][1]  # noqa: E731 - attributes set by hand, as a core may
        odd.group_source, odd.group_index = self._source("a"), np.int64(1)
        table.append((VariableSpec("a1_numpy_index", "output", "continuous", None, ""), odd,
                      None))
        table.append((VariableSpec("plain", "output", "continuous", None, ""),
                      lambda: self.u * 2.0, None))
        table.append((VariableSpec("u", "input", "continuous", None, ""),
                      lambda: self.u, self._set_u))
        return table

    def _set_u(self, value: float) -> None:
        self.u = value

    def setup_experiment(self, start_time: float) -> None:
        pass

    def exit_initialisation(self) -> None:
        return None

    def do_step(self, t: float, h: float) -> None:
        return None

    def snapshot(self) -> float:
        return self.u

    def restore(self, snapshot: float) -> None:
        self.u = snapshot


@glue.fmi_callbacks
class _Slave(Fmi2Slave):
    do_step = glue.do_step

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        glue.attach(self, _CountedCore())


def _slave() -> tuple[_Slave, dict[str, int]]:
    slave = _Slave(instance_name="counted", resources=None, visible=False)
    return slave, {variable.name: vr for vr, variable in slave.vars.items()}


def _messages(slave: Fmi2Slave) -> list[str]:
    messages = [str(message) for message in slave.log_queue]
    slave.log_queue.clear()
    return messages


def test_grouped_getter_reads_its_source_and_refuses_bad_arguments():
    values = [0.1, 0.2, 0.3]
    getter = grouped(lambda: values, 2)
    assert getter() == 0.3 and getter.group_index == 2 and getter.group_source() is values
    with pytest.raises(ValueError, match=r"index = -1 must be an integer >= 0"):
        grouped(lambda: values, -1)
    with pytest.raises(ValueError, match=r"index = True must be an integer >= 0"):
        grouped(lambda: values, True)
    with pytest.raises(ValueError, match=r"source = 3 must be a zero-argument callable"):
        grouped(3, 0)  # type: ignore[arg-type]


def test_each_group_source_is_called_once_per_get_and_gives_the_per_variable_values():
    """Vectorised (list) and per-variable (tuple) reads of the same references: same values
    and messages; the vectorised read calls each source once, the per-variable read once per
    variable. A failing source gives each of its variables the fallback and its own message;
    an index past the source's end fails for that variable only."""
    fast, vr = _slave()
    slow, _ = _slave()
    for slave in (fast, slow):
        slave.set_real([vr["u"]], [0.75])
        _messages(slave)  # the adapter's version line
    names = ["b1", "a0", "plain", "a2", "b0", "a1", "b2"]
    refs = [vr[name] for name in names]  # with a plain getter: the loop, sources lazily

    def read():
        got = fast.get_real(list(refs)), slow.get_real(tuple(refs))
        return got, _messages(fast), _messages(slow)

    (a, b), fast_log, slow_log = read()
    assert repr(a) == repr(b) == repr([float("nan"), 1.5, 1.5, 1e-300, 3.0, -2.25, 7.0])
    assert type(a[-1]) is float and fast_log == slow_log == []
    assert fast.core.calls == {"a": 1, "b": 1} and slow.core.calls == {"a": 3, "b": 3}
    fast.get_real(list(refs))
    assert fast.core.calls == {"a": 2, "b": 2}  # again once each, from the cached plan
    assert fast.get_real([vr["a1_numpy_index"], vr["b0"]]) == [-2.25, 3.0]  # by group too
    assert fast.core.calls == {"a": 3, "b": 3}

    for slave in (fast, slow):
        slave.core.fail["a"] = ZeroDivisionError("no a today")
    (a, b), fast_log, slow_log = read()
    assert repr(a) == repr(b) and [math.isnan(x) for x in a[1:4:2]] == [True, True]
    assert fast_log == slow_log and len(fast_log) == 3  # a0, a2, a1: each its own message
    assert all("reading a" in m and "failed, nan returned: no a today" in m for m in fast_log)
    assert fast.core.calls["a"] == 4  # once for the three variables
    refs = [vr["a0"], vr["b0"], vr["a1"]]  # every element grouped: the comprehension first
    (a, b), fast_log, slow_log = read()
    assert repr(a) == repr(b) == repr([float("nan"), 3.0, float("nan")])
    assert fast_log == slow_log and len(fast_log) == 2 and fast.core.calls["a"] == 5

    for slave in (fast, slow):
        slave.core.fail.clear()
    refs = [vr["a3"], vr["a0"], vr["b3"]]  # a3, b3: past the end of their sources
    (a, b), fast_log, slow_log = read()
    assert repr(a) == repr(b) == repr([float("nan"), 1.5, float("nan")])
    assert fast_log == slow_log and len(fast_log) == 2
    assert "reading a3 failed, nan returned: list index out of range" in fast_log[0]


def test_a_source_returning_non_floats_converts_per_variable_as_before():
    fast, vr = _slave()
    slow, _ = _slave()
    for slave in (fast, slow):
        slave.core.values["b"] = [np.float64(0.1) * 3, True, "not a number"]
    refs = [vr["b0"], vr["b1"], vr["b2"]]
    a, b = fast.get_real(list(refs)), slow.get_real(tuple(refs))
    fast_log, slow_log = _messages(fast)[1:], _messages(slow)[1:]
    assert repr(a) == repr(b) == repr([0.30000000000000004, 1.0, float("nan")])
    assert all(type(x) is float for x in a)
    assert len(fast_log) == 1 and "unreadable, nan returned" in fast_log[0]
    assert fast_log == slow_log


def test_the_adapter_announces_itself_in_the_first_call_then_steps_aside():
    """Each Python slave logs its adapter once, in its first FMI call (whichever it is);
    afterwards the callbacks are the class's plain functions (no wrapper per call)."""
    for first in ("get_real", "do_step", "_get_fmu_state"):
        slave, vr = _slave()
        assert slave.log_queue == []
        assert "get_real" in vars(slave)  # the announcing stand-in
        if first == "get_real":
            slave.get_real([vr["plain"]])
        elif first == "do_step":
            assert slave.do_step(0.0, 0.1) is False  # refused before initialisation
        else:
            assert slave._get_fmu_state() is not None
        logged = _messages(slave)
        assert logged[0].endswith(f"railcosim FMI adapter {glue.ADAPTER_NAME}")
        assert not any(name in vars(slave) for name in glue._CALLBACK_NAMES)
        assert type(slave).get_real is glue.get_real and type(slave).do_step is glue.do_step
        slave.get_real([vr["plain"]])
        slave.enter_initialization_mode()
        assert not any("railcosim FMI adapter" in m for m in _messages(slave))


def _outputs(slave: Fmi2Slave) -> dict[str, float]:
    names = {v.name: vr for vr, v in slave.vars.items()
             if v.causality.name == "output" and glue_type(slave, vr) == "Real"}
    values = slave.get_real(list(names.values()))
    return dict(zip(names, values, strict=True))


def glue_type(slave: Fmi2Slave, vr: int) -> str:
    return slave.fmi.types[vr]


@pytest.mark.parametrize("vehicle", ["bogie", "car"])
def test_vehicle_grouped_outputs_equal_the_quantities_they_name(vehicle):
    """Every Real output of the bogie and car cores read in one vectorised call, after a few
    steps, equals bit for bit the core's arrays it names (the previous getters' formulas:
    contact_position(i), the plan's output list, the step Jacobian's matrices, q and q'), and
    the per-variable reads."""
    from railcosim_fmus.vehicle.car_fmu_core import car_fmu_core
    from railcosim_fmus.vehicle.fmu_core import VehicleFmuCore

    class Vehicle(Fmi2Slave):
        do_step = glue.do_step

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            glue.attach(self, car_fmu_core() if vehicle == "car" else VehicleFmuCore(2))

    slave = glue.fmi_callbacks(Vehicle)(instance_name="v", resources=None, visible=False)
    core = slave.core
    n = core.wheelset_count
    vr = {v.name: k for k, v in slave.vars.items()}
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    for k in range(3):
        slave.set_real([vr[f"contact[{i + 1}].rail_z"] for i in range(n)],
                       [1e-5 * math.sin(k + i) for i in range(n)])
        assert slave.do_step(k * 1e-4, 1e-4)
    got = _outputs(slave)
    state = core._current_state()
    out = core._current_outputs()
    d_z, d_vz = core._step_jacobian.matrices()
    model = core.model()
    for i in range(n):
        assert got[f"contact[{i + 1}].x"] == core.contact_position(i)
        assert got[f"contact[{i + 1}].force"] == float(out.contact_force[i])
        assert got[f"contact[{i + 1}].compression"] == float(out.compression[i])
        dof = int(model.wheel_index[i])
        assert got[f"wheel[{i + 1}].z"] == float(state.positions[dof])
        assert got[f"wheel[{i + 1}].vz"] == float(state.velocities[dof])
        assert got[f"wheel[{i + 1}].az"] == float(out.accelerations[dof])
        for j in range(n):
            assert got[f"jacobian.force_rail_z[{i + 1},{j + 1}]"] == float(d_z[i, j])
            assert got[f"jacobian.force_rail_vz[{i + 1},{j + 1}]"] == float(d_vz[i, j])
    for body in core._variant.bodies():
        assert got[f"{body.prefix}.z"] == float(state.positions[body.bounce_dof])
        assert got[f"{body.prefix}.az"] == float(out.accelerations[body.bounce_dof])
        if body.pitch_dof is not None:
            assert got[f"{body.prefix}.pitch_rate"] == float(state.velocities[body.pitch_dof])
    assert d_z[0, 0] != 0.0 and got[f"contact[{n}].force"] > 0.0  # a real step, loaded
    per_variable = slave.get_real(tuple(vr[name] for name in got))
    assert repr(per_variable) == repr(list(got.values()))
    assert not [m for m in _messages(slave) if "adapter" not in m]
