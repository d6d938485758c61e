"""Connections between slaves, and the up-front check of a coupled system.

A connection feeds one output of one slave into one input of another. Connections come from
an explicit list or from interface names: every input whose name matches an interface pattern
is fed by the output of the same name on another slave. All problems (missing variables,
causality, type, unit, capability flags, dangling interface variables) are collected and raised
together as one `CouplingError` before anything runs.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from .errors import CouplingError
from .settings import INPUT_MODES, CouplingSettings, StepControl, name_matches
from .slave import Slave, VariableInfo


@dataclass(frozen=True)
class Connection:
    """Output `source_variable` of slave `source` feeds input `target_variable` of `target`."""

    source: str
    source_variable: str
    target: str
    target_variable: str

    @classmethod
    def parse(cls, source: str, target: str) -> Connection:
        """From 'slave.variable' strings (the slave name is the part before the first dot)."""
        src, _, src_var = source.partition(".")
        dst, _, dst_var = target.partition(".")
        if not (src and src_var and dst and dst_var):
            raise ValueError(f"connection {source!r} -> {target!r}: both ends must be "
                             "written 'slave.variable'")
        return cls(src, src_var, dst, dst_var)

    def __str__(self) -> str:
        return (f"{self.source}.{self.source_variable} -> "
                f"{self.target}.{self.target_variable}")


def _suggest(name: str, candidates: Iterable[str]) -> str:
    close = difflib.get_close_matches(name, list(candidates), n=2, cutoff=0.6)
    return f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else ""


class DescribedSlave(Protocol):
    """What `connect_by_name` reads of a slave: its name and variables (a `Slave` has them)."""

    @property
    def name(self) -> str: ...

    @property
    def variables(self) -> Mapping[str, VariableInfo]: ...


def connect_by_name(slaves: Sequence[DescribedSlave], patterns: Sequence[str] = ("*",)) -> (
        tuple[list[Connection], list[str]]):
    """Connections from interface names, and the problems found on the way.

    Every input matching one of `patterns` must be fed by exactly one output of the same name
    on another slave; otherwise the slaves do not follow the same interface and a problem is
    listed, together with the matching outputs that feed nothing (which alone are no problem:
    monitor outputs may share the interface's prefix).
    """
    problems: list[str] = []
    outputs: dict[str, list[str]] = {}
    for slave in slaves:
        for var in slave.variables.values():
            if var.causality == "output" and any(name_matches(p, var.name) for p in patterns):
                outputs.setdefault(var.name, []).append(slave.name)
    connections: list[Connection] = []
    consumed: set[tuple[str, str]] = set()
    for slave in slaves:
        for var in slave.variables.values():
            if var.causality != "input" or not any(name_matches(p, var.name) for p in patterns):
                continue
            sources = [s for s in outputs.get(var.name, []) if s != slave.name]
            if not sources:
                all_outputs = [n for n, owners in outputs.items()
                               if any(o != slave.name for o in owners)]
                problems.append(f"input {slave.name}.{var.name} has no output of the same "
                                f"name on another FMU{_suggest(var.name, all_outputs)}")
            elif len(sources) > 1:
                problems.append(f"input {slave.name}.{var.name} is offered by several FMUs "
                                f"({', '.join(sources)}); use an explicit connection list")
            else:
                connections.append(Connection(sources[0], var.name, slave.name, var.name))
                consumed.add((sources[0], var.name))
    if problems:
        # Outputs that feed nothing are normal (monitors such as contact[1].compression share
        # the interface's prefix); when the interface does not match they show what is
        # offered instead, so they are listed then, and only then.
        for name, owners in outputs.items():
            for owner in owners:
                if (owner, name) not in consumed:
                    problems.append(f"output {owner}.{name} matches the interface but no "
                                    "other FMU has an input of that name")
    return connections, problems


def _lookup(slaves: Mapping[str, Slave], slave_name: str, var_name: str, role: str,
            problems: list[str]) -> VariableInfo | None:
    slave = slaves.get(slave_name)
    if slave is None:
        problems.append(f"{role} {slave_name}.{var_name}: there is no FMU named "
                        f"'{slave_name}'{_suggest(slave_name, slaves)}")
        return None
    var = slave.variables.get(var_name)
    if var is None:
        problems.append(f"{role} {slave_name}.{var_name}: FMU '{slave_name}' has no variable "
                        f"'{var_name}'{_suggest(var_name, slave.variables)}")
    return var


def check_coupling(
    slaves: Sequence[Slave],
    connections: Sequence[Connection],
    settings: CouplingSettings,
    step_control: StepControl,
    start_time: float,
    stop_time: float,
    records: Sequence[tuple[str, str]] = (),
    start_values: Mapping[str, Mapping[str, object]] | None = None,
    problems: list[str] | None = None,
    input_modes: Mapping[str, str] | None = None,
) -> None:
    """Check the whole coupled system; raise one CouplingError listing every problem."""
    problems = list(problems or [])
    by_name: dict[str, Slave] = {}
    for slave in slaves:
        if slave.name in by_name:
            problems.append(f"two FMUs are named '{slave.name}': instance names must be unique")
        by_name[slave.name] = slave
    if not connections:
        problems.append("there are no connections between the FMUs")

    targets: dict[tuple[str, str], Connection] = {}
    for conn in connections:
        src = _lookup(by_name, conn.source, conn.source_variable, "connection source", problems)
        dst = _lookup(by_name, conn.target, conn.target_variable, "connection target", problems)
        if conn.source == conn.target:
            problems.append(f"connection {conn}: an FMU cannot feed itself")
        key = (conn.target, conn.target_variable)
        if key in targets:
            problems.append(f"input {conn.target}.{conn.target_variable} is fed twice "
                            f"({targets[key]} and {conn})")
        targets[key] = conn
        if src is not None and src.causality != "output":
            problems.append(f"connection {conn}: source has causality '{src.causality}', "
                            "must be 'output'")
        if dst is not None and dst.causality != "input":
            problems.append(f"connection {conn}: target has causality '{dst.causality}', "
                            "must be 'input'")
        for end, var in (("source", src), ("target", dst)):
            if var is not None and var.type != "Real":
                problems.append(f"connection {conn}: {end} is of type {var.type}; only Real "
                                "variables can be coupled")
        if src is not None and dst is not None and src.unit and dst.unit and (
            src.unit != dst.unit
        ):
            problems.append(f"connection {conn}: unit mismatch, output in '{src.unit}' but "
                            f"input in '{dst.unit}'")

    for slave in slaves:
        caps = slave.capabilities
        if settings.coupling == "iterative" and not caps.can_get_and_set_state:
            problems.append(f"FMU '{slave.name}' cannot get and set its state "
                            "(canGetAndSetFMUstate=false): iterative coupling needs rollback; "
                            "use coupling = 'explicit'")
        if not caps.can_handle_variable_step:
            if step_control.variable:
                problems.append(f"FMU '{slave.name}' cannot handle a variable communication "
                                "step (canHandleVariableCommunicationStepSize=false): set "
                                "min_step = max_step")
            else:
                steps = (stop_time - start_time) / step_control.max_step
                if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
                    problems.append(f"FMU '{slave.name}' needs a constant step, but the "
                                    f"duration {stop_time - start_time:g} s is not a multiple "
                                    f"of the step {step_control.max_step:g} s")
        has_inputs = any(conn.target == slave.name for conn in connections)
        override = (input_modes or {}).get(slave.name)
        if settings.input_derivatives and override is None and not (
            caps.can_interpolate_inputs
        ) and has_inputs:
            problems.append(f"FMU '{slave.name}' cannot interpolate inputs "
                            "(canInterpolateInputs=false) but input_derivatives is on")
        if override == "derivatives" and not caps.can_interpolate_inputs and has_inputs:
            problems.append(f"FMU '{slave.name}' cannot interpolate inputs "
                            "(canInterpolateInputs=false) but its inputs = 'derivatives'")

    for slave_name, mode in (input_modes or {}).items():
        if slave_name not in by_name:
            problems.append(f"input mode for '{slave_name}': there is no FMU of that name"
                            f"{_suggest(slave_name, by_name)}")
        if mode not in INPUT_MODES:
            problems.append(f"FMU '{slave_name}' inputs = {mode!r}: must be one of "
                            f"{', '.join(INPUT_MODES)}")

    for slave_name, var_name in records:
        _lookup(by_name, slave_name, var_name, "recorded variable", problems)
        var = by_name[slave_name].variables.get(var_name) if slave_name in by_name else None
        if var and var.type != "Real":
            problems.append(f"recorded variable {slave_name}.{var_name} is of type {var.type}; "
                            "only Real variables can be recorded")

    for slave_name, values in (start_values or {}).items():
        for var_name, value in values.items():
            var = _lookup(by_name, slave_name, var_name, "start value", problems)
            if var is None:
                continue
            if var.causality not in ("parameter", "input") or var.variability == "constant":
                problems.append(f"start value {slave_name}.{var_name}: causality "
                                f"'{var.causality}', variability '{var.variability}' cannot "
                                "be set (need a parameter or an input)")
            if (slave_name, var_name) in targets:
                problems.append(f"start value {slave_name}.{var_name}: this input is "
                                "connected, its value comes from the connection")
            problems.extend(_value_type_problem(slave_name, var, value))

    if stop_time <= start_time:
        problems.append(f"stop time {stop_time!r} must be after start time {start_time!r}")
    if problems:
        raise CouplingError(problems)


def _value_type_problem(slave_name: str, var: VariableInfo, value: object) -> list[str]:
    where = f"start value {slave_name}.{var.name}"
    ok = {
        "Real": isinstance(value, (int, float)) and not isinstance(value, bool),
        "Integer": isinstance(value, int) and not isinstance(value, bool),
        "Enumeration": isinstance(value, int) and not isinstance(value, bool),
        "Boolean": isinstance(value, bool),
        "String": isinstance(value, str),
    }.get(var.type, False)
    if ok:
        return []
    return [f"{where} = {value!r}: the variable is of type {var.type}"]
