"""What the master needs from a co-simulation slave.

The master talks to slaves only through the `Slave` protocol below, which mirrors the FMI 2.0
co-simulation calls one to one (value references, doStep, get/set/free state). `FmuSlave` in
`railcosim_orchestrator.fmu` implements it on top of fmpy for any FMI 2.0 CS FMU (pythonfmu or C);
tests implement it with small pure-Python fakes that record the calls made to them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable


@dataclass(frozen=True)
class VariableInfo:
    """One scalar variable of a slave, as declared in its model description."""

    name: str
    value_reference: int
    type: str
    """FMI type name: 'Real', 'Integer', 'Boolean', 'String' or 'Enumeration'."""
    causality: str
    """'input', 'output', 'parameter', 'calculatedParameter', 'local' or 'independent'."""
    variability: str = "continuous"
    unit: str | None = None
    """Declared unit (directly or through the declared type), None if not declared."""
    start: str | None = None
    nominal: float | None = None


@dataclass(frozen=True)
class Capabilities:
    """The co-simulation capability flags the master relies on."""

    can_get_and_set_state: bool = False
    can_handle_variable_step: bool = False
    can_interpolate_inputs: bool = False
    input_convention: str | None = None
    """How the FMU uses the inputs over a step, as its model description declares it
    (vendor annotation, see `railcosim_orchestrator.fmu`): one of `settings.INPUT_MODES`, or None if
    it declares nothing, as standard FMUs do."""


def input_mode_for(capabilities: Capabilities, override: str | None = None,
                   input_derivatives: bool = False) -> str:
    """The input mode of a slave (`settings.INPUT_MODES`): the case's override, else
    'derivatives' if `input_derivatives` is on, else what the FMU declares, else the FMI 2.0
    default reading: an FMU that can interpolate its inputs gets derivatives, any other
    FMU holds its inputs over the step and gets the step mean."""
    if override is not None:
        return override
    if input_derivatives:
        return "derivatives"
    if capabilities.input_convention is not None:
        return capabilities.input_convention
    return "derivatives" if capabilities.can_interpolate_inputs else "step-mean"


@runtime_checkable
class Slave(Protocol):
    """A co-simulation slave: one instantiated FMU (or a fake with the same calls)."""

    name: str
    variables: Mapping[str, VariableInfo]
    capabilities: Capabilities

    def setup_experiment(self, start_time: float, stop_time: float | None) -> None: ...

    def enter_initialization_mode(self) -> None: ...

    def exit_initialization_mode(self) -> None: ...

    def set_real(self, vrs: Sequence[int], values: Sequence[float]) -> None: ...

    def get_real(self, vrs: Sequence[int]) -> list[float]: ...

    def set_value(self, variable: VariableInfo, value: Any) -> None:
        """Set one start value or parameter of any FMI type."""
        ...

    def set_real_input_derivatives(self, vrs: Sequence[int], orders: Sequence[int],
                                   values: Sequence[float]) -> None: ...

    def do_step(self, current_time: float, step_size: float) -> bool:
        """Advance from `current_time` by `step_size`; False means fmi2Discard (retry)."""
        ...

    def get_state(self) -> Any: ...

    def set_state(self, state: Any) -> None: ...

    def free_state(self, state: Any) -> None: ...

    def terminate(self) -> None: ...

    def free(self) -> None: ...
