"""FMI variable description and time tolerance shared by the FMU cores (no FMI import here).

Part of the versioned adapter package: see :mod:`railcosim_fmus.fmi_adapter`.
"""

from __future__ import annotations

from dataclasses import dataclass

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
