"""Settings of the master: step control, interface tolerances, iteration.

Frozen dataclasses validated on construction; every error names the field, the value and
what is allowed. The master is railway-agnostic: tolerances are keyed by variable-name
patterns or by declared units, never by railway quantities.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from functools import lru_cache

SCHEMES = ("gauss-seidel", "jacobi")
COUPLINGS = ("iterative", "explicit")
ACCELERATIONS = ("iqn-ils", "newton", "auto", "aitken", "constant")
INPUT_MODES = ("end-of-step", "step-mean", "derivatives")
STEP_CONTROLS = ("fixed", "error")
"""How the master feeds an FMU's inputs over a step [t, t + h] (see `input_mode_for`):

- 'end-of-step': the value at t + h; for FMUs that keep the value at t in their state and
  interpolate between the two within the step (the railcosim convention);
- 'step-mean': (u(t) + u(t + h)) / 2, held by the FMU over the step, then the value at t + h
  is set again before the outputs are read; for standard FMUs that hold their inputs;
- 'derivatives': the value at t and the slope (u(t + h) - u(t)) / h through
  fmi2SetRealInputDerivatives; for FMUs that declare canInterpolateInputs.
"""


def _positive(owner: str, name: str, value: float | None, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not (
        math.isfinite(value) and value > 0
    ):
        raise ValueError(f"{owner}.{name} = {value!r}: must be a finite number > 0")


def _choice(owner: str, name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{owner}.{name} = {value!r}: must be one of {', '.join(allowed)}")


@lru_cache(maxsize=256)
def _glob_regex(pattern: str) -> re.Pattern:
    # Only '*' and '?' are wildcards; brackets are literal, since FMI names such as
    # 'contact[1].force' use them for array indices.
    body = "".join(".*" if c == "*" else "." if c == "?" else re.escape(c) for c in pattern)
    return re.compile(body + r"\Z")


def name_matches(pattern: str, name: str) -> bool:
    """True if `name` matches `pattern` ('*' any run, '?' one character, rest literal)."""
    return _glob_regex(pattern).match(name) is not None


@dataclass(frozen=True)
class ToleranceRule:
    """Convergence tolerance for interface variables selected by name pattern and/or unit.

    A variable converges when |G(x) - x| <= atol + rtol * scale, where scale is the larger of
    |x| at the start of the step and |x| predicted for its end.
    """

    pattern: str = "*"
    """Glob on the variable name ('*' and '?' wildcards, brackets literal), e.g. '*.force'.
    The name is the output's name in its FMU; 'fmu_name.variable' also matches."""
    unit: str | None = None
    """Declared unit the rule applies to (e.g. 'N'); None: any unit."""
    atol: float = 1e-10
    """Absolute tolerance, in the variable's own unit."""
    rtol: float = 1e-6
    """Relative tolerance (dimensionless)."""
    error_atol: float | None = None
    """Absolute part of the local error tolerance of the step control, in the variable's own
    unit (`StepControl.error_tolerance` is the relative part); None: `atol`. A variable that
    starts from zero needs one: relative to its own magnitude it has no accuracy there."""

    def __post_init__(self) -> None:
        if not isinstance(self.pattern, str) or not self.pattern:
            raise ValueError(f"ToleranceRule.pattern = {self.pattern!r}: must be a non-empty "
                             "string")
        if self.unit is not None and not isinstance(self.unit, str):
            raise ValueError(f"ToleranceRule.unit = {self.unit!r}: must be a string or None")
        for name in ("atol", "rtol"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(value) and value >= 0
            ):
                raise ValueError(f"ToleranceRule.{name} = {value!r}: must be a finite number "
                                 ">= 0")
        if self.error_atol is not None and (
            isinstance(self.error_atol, bool) or not isinstance(self.error_atol, (int, float))
            or not (math.isfinite(self.error_atol) and self.error_atol >= 0)
        ):
            raise ValueError(f"ToleranceRule.error_atol = {self.error_atol!r}: must be a finite "
                             "number >= 0")
        if self.atol == 0 and self.rtol == 0:
            raise ValueError("ToleranceRule atol = rtol = 0: at least one must be > 0")

    def applies_to(self, qualified_name: str, name: str, unit: str | None) -> bool:
        if self.unit is not None and self.unit != unit:
            return False
        return name_matches(self.pattern, name) or name_matches(self.pattern, qualified_name)


DEFAULT_TOLERANCE = ToleranceRule()


@dataclass(frozen=True)
class StepControl:
    """Communication step control (seconds).

    With ``control = "fixed"`` (the default) the step is not error-controlled: `max_step` is
    the step the user wants for accuracy; the master shrinks the step only to get the
    interface iteration to converge or to get past an fmi2Discard, and grows it back by
    `growth_factor` after `growth_after` clean steps. The local error estimate
    (`railcosim_orchestrator.schedule`) is computed and reported all the same.

    With ``control = "error"`` the step follows the local error estimate of the interface:
    a step whose estimate exceeds `error_tolerance` is rolled back and retried smaller, an
    accepted step grows by up to `max_ratio`; `max_step` is then only the upper bound.
    """

    max_step: float
    """Largest (and initial) communication step, s."""
    min_step: float | None = None
    """Smallest step tried before the run stops with an error, s (default max_step / 1024)."""
    initial_step: float | None = None
    """First step, s (default max_step)."""
    shrink_factor: float = 0.5
    """Factor applied to the step after a rejection (0 < f < 1)."""
    growth_factor: float = 2.0
    """Factor applied after `growth_after` consecutive clean steps (> 1)."""
    growth_after: int = 4
    """Number of consecutive accepted steps without rejection before growing (fixed)."""
    control: str = "fixed"
    """'fixed' (max_step is the accuracy step) or 'error' (step from the local error
    estimate, bounded by max_step and min_step)."""
    error_tolerance: float = 1.0e-2
    """Tolerance of the local error estimate (the largest deviation of the interface signal
    from its linear course over the step), relative to the largest magnitude each interface
    variable has had in the run; the absolute part is its ToleranceRule's error_atol. The
    default keeps the paper's 1e-4 s runs within it (largest estimates 0.41-0.44)."""
    safety_factor: float = 0.8
    """'error': the proposed step is safety_factor * h / sqrt(estimate) (0 < f <= 1)."""
    min_ratio: float = 0.2
    """'error': smallest factor a rejected step is cut by (0 < r < 1)."""
    max_ratio: float = 2.0
    """'error': largest factor an accepted step grows by (> 1)."""

    def __post_init__(self) -> None:
        _choice("StepControl", "control", self.control, STEP_CONTROLS)
        _positive("StepControl", "error_tolerance", self.error_tolerance)
        _positive("StepControl", "max_step", self.max_step)
        for name, low, high in (("safety_factor", 0.0, 1.0), ("min_ratio", 0.0, 1.0)):
            value = getattr(self, name)
            _positive("StepControl", name, value)
            if not (low < value <= high) or (name == "min_ratio" and value == high):
                raise ValueError(f"StepControl.{name} = {value!r}: must be in ({low:g}, "
                                 f"{high:g}{')' if name == 'min_ratio' else ']'}")
        _positive("StepControl", "max_ratio", self.max_ratio)
        if not self.max_ratio > 1:
            raise ValueError(f"StepControl.max_ratio = {self.max_ratio!r}: must be > 1")
        _positive("StepControl", "min_step", self.min_step, allow_none=True)
        _positive("StepControl", "initial_step", self.initial_step, allow_none=True)
        if self.min_step is not None and self.min_step > self.max_step:
            raise ValueError(f"StepControl.min_step = {self.min_step!r}: must be <= max_step "
                             f"= {self.max_step!r}")
        if self.initial_step is not None and self.initial_step > self.max_step:
            raise ValueError(f"StepControl.initial_step = {self.initial_step!r}: must be <= "
                             f"max_step = {self.max_step!r}")
        if not (0 < self.shrink_factor < 1):
            raise ValueError(f"StepControl.shrink_factor = {self.shrink_factor!r}: must be in "
                             "(0, 1)")
        if not (self.growth_factor >= 1):
            raise ValueError(f"StepControl.growth_factor = {self.growth_factor!r}: must be >= 1")
        if isinstance(self.growth_after, bool) or not isinstance(self.growth_after, int) or (
            self.growth_after < 1
        ):
            raise ValueError(f"StepControl.growth_after = {self.growth_after!r}: must be an "
                             "integer >= 1")

    @property
    def error_controlled(self) -> bool:
        return self.control == "error"

    @property
    def smallest_step(self) -> float:
        """min_step; default max_step / 1024 (fixed) or max_step / 2**20 (error: max_step is
        only a bound there and may be far above the step accuracy needs)."""
        if self.min_step is not None:
            return self.min_step
        return self.max_step / (2**20 if self.error_controlled else 1024)

    @property
    def first_step(self) -> float:
        """initial_step; default max_step (fixed) or 16 min_step (error: the first step has
        no error estimate, two accepted points are needed for one)."""
        if self.initial_step is not None:
            return self.initial_step
        return min(self.max_step, 16 * self.smallest_step) if self.error_controlled else \
            self.max_step

    @property
    def variable(self) -> bool:
        """True if the step may change (shrink/grow) during the run."""
        return self.smallest_step < self.max_step


@dataclass(frozen=True)
class CouplingSettings:
    """How the master couples the slaves.

    Defaults: iterative Gauss-Seidel in the order the slaves are given, accelerated by the
    interface Jacobian where the FMUs declare step Jacobians ('auto': Newton, then IQN-ILS)
    and by IQN-ILS alone where none do, reusing the secant information of the last 2 accepted
    steps, quadratic extrapolation of the interface as the predictor, at most 25 iterations
    per step.
    """

    coupling: str = "iterative"
    """'iterative' (save state, iterate with rollback) or 'explicit' (one pass, no rollback)."""
    scheme: str = "gauss-seidel"
    """'gauss-seidel' (slaves stepped in order, later slaves see fresh outputs) or 'jacobi'."""
    acceleration: str = "auto"
    """'iqn-ils' (interface quasi-Newton, least squares), 'newton' (IQN-ILS on top of the
    interface Jacobian assembled from the step Jacobians the FMUs declare: Newton where they
    are complete, IQN-ILS where none are; docs/orchestrator.md, "Interface Jacobian"), 'auto'
    ('newton' if any FMU declares a step Jacobian, else 'iqn-ils'; the default since issue
    15: the project's pair takes 2.24 passes per step instead of 3.25, a 16-wheel train 2.89
    instead of 5.33, at the same accuracy), 'aitken' (dynamic
    relaxation) or 'constant' (fixed relaxation `initial_relaxation`; 1.0 is plain
    fixed-point iteration).
    Aitken suits Gauss-Seidel; with Jacobi on a force/displacement split it may not converge
    (the iteration operator is strongly non-normal), use IQN-ILS there."""
    max_iterations: int = 25
    """Interface iterations per step attempt before the step is rejected."""
    initial_relaxation: float = 0.5
    """Relaxation of the first iteration (Aitken, IQN-ILS without history) or constant."""
    reuse_steps: int = 2
    """IQN-ILS: number of previous accepted steps whose secant pairs are reused (0: none)."""
    jacobian_interval: int = 1
    """'newton': the FMUs' step Jacobians are read in the first pass of every this many
    steps (and whenever the step size changed); between reads the master keeps the one it
    read (the secant pairs of each step correct it). 1: every step."""
    extrapolation_order: int = 2
    """Polynomial order of the interface predictor from previous accepted steps (0, 1, 2)."""
    input_derivatives: bool = False
    """Also set first input derivatives (fmi2SetRealInputDerivatives) so that FMUs with
    canInterpolateInputs ramp the input linearly over the step."""
    tolerances: tuple[ToleranceRule, ...] = field(default_factory=tuple)
    """Rules tried in order; the first that applies wins; DEFAULT_TOLERANCE otherwise."""

    def __post_init__(self) -> None:
        _choice("CouplingSettings", "coupling", self.coupling, COUPLINGS)
        _choice("CouplingSettings", "scheme", self.scheme, SCHEMES)
        _choice("CouplingSettings", "acceleration", self.acceleration, ACCELERATIONS)
        for name, low in (("max_iterations", 1), ("reuse_steps", 0), ("jacobian_interval", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"CouplingSettings.{name} = {value!r}: must be an integer "
                                 f">= {low}")
        if self.extrapolation_order not in (0, 1, 2):
            raise ValueError(f"CouplingSettings.extrapolation_order = "
                             f"{self.extrapolation_order!r}: must be 0, 1 or 2")
        value = self.initial_relaxation
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
            0 < value <= 2
        ):
            raise ValueError(f"CouplingSettings.initial_relaxation = {value!r}: must be in "
                             "(0, 2]")
        if not isinstance(self.input_derivatives, bool):
            raise ValueError(f"CouplingSettings.input_derivatives = {self.input_derivatives!r}"
                             ": must be true or false")
        rules = tuple(self.tolerances)
        if not all(isinstance(rule, ToleranceRule) for rule in rules):
            raise ValueError("CouplingSettings.tolerances: must be ToleranceRule objects")
        object.__setattr__(self, "tolerances", rules)

    def tolerance_for(self, qualified_name: str, name: str, unit: str | None) -> ToleranceRule:
        for rule in self.tolerances:
            if rule.applies_to(qualified_name, name, unit):
                return rule
        return DEFAULT_TOLERANCE
