"""Pure-Python slaves that follow the `Slave` protocol and record every call (mosaik style).

A `FakeSlave` has one scalar state s per output and simple linear dynamics, so the tests can
compute the fixed point of a step by hand:

    over [t, t + h]:  s <- s + h * (gain * u_1 + drift)     (u_1: first input, 0 if none)
    output:           y = s + feedthrough * u_1 (+ noise, if switched on)

Calls are appended to a shared `log` as (slave name, call, detail) tuples.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from railcosim_orchestrator.slave import Capabilities, VariableInfo

# The fakes take their inputs as end-of-step values (the tests' hand computations do), and
# declare it as an FMU would in its model description.
FULL = Capabilities(can_get_and_set_state=True, can_handle_variable_step=True,
                    input_convention="end-of-step")


class FakeSlave:
    """A recording slave with linear dynamics (see module docstring)."""

    def __init__(
        self,
        name: str,
        inputs: Sequence[str],
        outputs: Sequence[str],
        log: list,
        gain: float = 1.0,
        feedthrough: float = 0.0,
        drift: float = 0.0,
        units: dict[str, str] | None = None,
        capabilities: Capabilities = FULL,
        discard: Callable[[float, float], bool] | None = None,
        noise_after: float | None = None,
        extra: Sequence[VariableInfo] = (),
    ):
        self.name = name
        self.log = log
        self.gain, self.feedthrough, self.drift = gain, feedthrough, drift
        self.capabilities = capabilities
        self.discard = discard
        self.noise_after = noise_after
        units = units or {}
        variables = {}
        for vr, var_name in enumerate(inputs):
            variables[var_name] = VariableInfo(var_name, vr, "Real", "input",
                                               unit=units.get(var_name))
        for vr, var_name in enumerate(outputs, start=len(inputs)):
            variables[var_name] = VariableInfo(var_name, vr, "Real", "output",
                                               unit=units.get(var_name))
        for var in extra:
            variables[var.name] = var
        self.variables = variables
        self._inputs = list(inputs)
        self._outputs = list(outputs)
        self.input_values = {n: 0.0 for n in inputs}
        self.states = {n: 0.0 for n in outputs}
        self.time = 0.0
        self.calls = 0
        self.freed_states = 0
        self.live_states = 0

    # -- recording helpers
    def _record(self, call: str, detail: Any = None) -> None:
        self.log.append((self.name, call, detail))

    def _name(self, vr: int) -> str:
        return next(v.name for v in self.variables.values() if v.value_reference == vr)

    # -- the protocol
    def setup_experiment(self, start_time: float, stop_time: float | None) -> None:
        self._record("setup_experiment", (start_time, stop_time))
        self.time = start_time

    def enter_initialization_mode(self) -> None:
        self._record("enter_initialization_mode")

    def exit_initialization_mode(self) -> None:
        self._record("exit_initialization_mode")

    def set_value(self, variable: VariableInfo, value: Any) -> None:
        self._record("set_value", (variable.name, value))

    def set_real(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        self._record("set_real", {self._name(vr): v for vr, v in zip(vrs, values, strict=True)})
        for vr, value in zip(vrs, values, strict=True):
            self.input_values[self._name(vr)] = value

    def set_real_input_derivatives(self, vrs, orders, values) -> None:
        self._record("set_real_input_derivatives",
                     {self._name(vr): v for vr, v in zip(vrs, values, strict=True)})

    def _output(self, name: str) -> float:
        u = self.input_values[self._inputs[0]] if self._inputs else 0.0
        value = self.states[name] + self.feedthrough * u
        if self.noise_after is not None and self.time > self.noise_after + 1e-9:
            value += math.sin(7.3 * self.calls)  # changes with every evaluation
        return value

    def get_real(self, vrs: Sequence[int]) -> list[float]:
        names = [self._name(vr) for vr in vrs]
        values = [self._output(n) if n in self.states else self.input_values[n] for n in names]
        self._record("get_real", dict(zip(names, values, strict=True)))
        return values

    def do_step(self, current_time: float, step_size: float) -> bool:
        self._record("do_step", (current_time, step_size))
        if not math.isclose(current_time, self.time, rel_tol=1e-12, abs_tol=1e-15):
            raise AssertionError(f"{self.name}: master stepped from {current_time}, slave is at "
                                 f"{self.time}")
        self.calls += 1
        if self.discard is not None and self.discard(current_time, step_size):
            return False
        u = self.input_values[self._inputs[0]] if self._inputs else 0.0
        for name in self.states:
            self.states[name] += step_size * (self.gain * u + self.drift)
        self.time = current_time + step_size
        return True

    def get_state(self) -> Any:
        self._record("get_state")
        self.live_states += 1
        return {"states": dict(self.states), "inputs": dict(self.input_values),
                "time": self.time}

    def set_state(self, state: Any) -> None:
        self._record("set_state")
        self.states = dict(state["states"])
        self.input_values = dict(state["inputs"])
        self.time = state["time"]

    def free_state(self, state: Any) -> None:
        self._record("free_state")
        self.live_states -= 1

    def terminate(self) -> None:
        self._record("terminate")

    def free(self) -> None:
        self._record("free")


def fake_pair(log: list, **options) -> tuple[FakeSlave, FakeSlave]:
    """Two fakes in a feedback loop: a ('u' -> 'y') and b ('y' -> 'u').

    a: s_a += h u,  y = s_a + 0.5 u;   b: s_b += h (1 - y),  u = s_b - 0.8 y (the drift 1 of
    b keeps the loop from staying at zero). Options go to both (e.g. capabilities), options
    prefixed 'a_' or 'b_' to one of them.
    """
    a_options = {k[2:]: v for k, v in options.items() if k.startswith("a_")}
    b_options = {k[2:]: v for k, v in options.items() if k.startswith("b_")}
    common = {k: v for k, v in options.items() if not k.startswith(("a_", "b_"))}
    a = FakeSlave("a", ["u"], ["y"], log, gain=1.0, feedthrough=0.5, **common, **a_options)
    b = FakeSlave("b", ["y"], ["u"], log, gain=-1.0, feedthrough=-0.8, drift=1.0, **common,
                  **b_options)
    return a, b
