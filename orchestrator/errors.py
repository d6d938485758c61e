"""Exceptions raised by the master. Library code raises; the CLI reports.

All derive from the project's root :class:`railcosim_fmus.common.errors.RailcosimError` (a plain
exception class with no railway content; see that module for the whole hierarchy).
"""

from __future__ import annotations

from collections.abc import Sequence

from railcosim_fmus.common.errors import RailcosimError


class CouplingError(RailcosimError, ValueError):
    """Problems found while checking a coupled system or a case, before anything runs.

    All problems are collected first and reported together, one per line, so that a user
    fixes a mismatched pair of FMUs in one go instead of one error at a time.
    """

    def __init__(self, problems: Sequence[str], heading: str = "the coupled system is invalid"):
        self.problems = list(problems)
        lines = [f"{heading} ({len(self.problems)} problem(s)):"]
        lines += [f"  {k}. {text}" for k, text in enumerate(self.problems, start=1)]
        super().__init__("\n".join(lines))


class CaseError(CouplingError):
    """Problems in a TOML case file (unknown keys, wrong types, missing files)."""

    def __init__(self, problems: Sequence[str], path: str = "case"):
        super().__init__(problems, heading=f"invalid case {path}")


class SettingsError(RailcosimError, ValueError):
    """An invalid setting of the master or its outputs (step sizes, tolerances, file names);
    the message names the setting, the value and what is allowed."""


class FmuCallError(RailcosimError, RuntimeError):
    """An FMU returned fmi2Error or fmi2Fatal (or an FMI call failed otherwise)."""


class StepSizeTooSmallError(RailcosimError, RuntimeError):
    """The master could not complete a communication step with a step size >= min_step.

    Attributes give the time of the failed step, the smallest step tried, the scaled interface
    residual of the last attempt (<= 1 means converged) and the reason of the last rejection.
    """

    def __init__(self, time: float, step_size: float, residual: float, reason: str,
                 results_path: str | None = None):
        self.time = time
        self.step_size = step_size
        self.residual = residual
        self.reason = reason
        self.results_path = results_path
        super().__init__(time, step_size, residual, reason)

    def __str__(self) -> str:
        where = (f"; results up to t = {self.time:.9g} s are in {self.results_path}"
                 if self.results_path else "")
        return (
            f"co-simulation stopped at t = {self.time:.9g} s: the step fails with step size "
            f"{self.step_size:.3e} s and a smaller one would be below the minimum step size "
            f"({self.reason}; scaled interface residual {self.residual:.3e}, converged means "
            f"<= 1){where}"
        )
