"""FMI variable description, grouped getters and time tolerance shared by the FMU cores (no FMI
import here).

Part of the versioned adapter package: see :mod:`railcosim_fmus.fmi_adapter`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

TIME_TOLERANCE = 1e-9
"""Relative tolerance on the communication point handed to fmi2DoStep (masters that sum step
sizes and masters that multiply a step counter differ by a few ulps)."""


@dataclass(frozen=True)
class VariableSpec:
    """One FMI variable of a project FMU."""

    name: str
    causality: str
    """FMI causality: parameter, calculatedParameter, input, output or local."""
    variability: str
    """FMI variability: constant, fixed, tunable or continuous."""
    unit: str | None
    description: str
    type: str = "Real"
    """FMI type: Real, Integer, Boolean or String."""


def grouped(source: Callable[[], Sequence[Any]], index: int) -> Callable[[], Any]:
    """A getter returning ``source()[index]`` that the FMI adapter reads by group.

    ``source`` is a zero-argument callable returning the values of several variables at once
    (a list of floats, computed once per call of it). The getter carries ``group_source`` and
    ``group_index``: the adapter's vectorised get path (:mod:`.glue`) calls each distinct
    source once per fmi2Get call and indexes it, so the value read is the getter's, bit for
    bit; called alone, the getter calls the source itself.
    """
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise ValueError(f"grouped: index = {index!r} must be an integer >= 0")
    if not callable(source):
        raise ValueError(f"grouped: source = {source!r} must be a zero-argument callable")

    def getter() -> Any:
        return source()[index]

    getter.group_source = source  # type: ignore[attr-defined]
    getter.group_index = index  # type: ignore[attr-defined]
    return getter
