"""The step loop: strong (iterative) or explicit coupling of co-simulation slaves.

One communication step [t, t + h] of the iterative master:

1. save the state of every slave (fmi2GetFMUstate) at t;
2. predict the coupling (tear) variables at t + h by polynomial extrapolation of the
   accepted steps;
3. pass over the slaves: set each slave's connected inputs to their values at t + h (the
   current iterate for tear variables, fresh outputs for the others), doStep(t, h), read its
   outputs; this maps the iterate x to its image G(x);
4. converged when |G(x) - x| <= atol + rtol * scale for every tear variable; otherwise restore
   every slave to t (fmi2SetFMUstate), accelerate (IQN-ILS, Aitken or constant relaxation)
   and repeat from 3;
5. no convergence within max_iterations, fmi2Discard or non-finite values: reject, restore,
   retry with a smaller step; below min_step stop with StepSizeTooSmallError;
6. the local error estimate of the converged step (`schedule`: the chord deviation of the
   tear variables from the last three accepted values); with step control 'error' a step over
   the tolerance is rejected and retried smaller, and the next step is proposed from it.

Which variables are iterated (the tear set): with Jacobi all connected outputs, since every
slave steps with the iterate; with Gauss-Seidel only the outputs that feed a slave stepped
earlier in the order (for two slaves A, B: the inputs of A), since every later slave reads
fresh outputs. How the inputs are fed is chosen per slave (`slave.input_mode_for`): the
value at t + h to a slave that interpolates between it and the value it received for the
previous step ('end-of-step'); the step mean (u(t) + u(t + h)) / 2 to a slave that holds
its inputs over the step ('step-mean'; the value at t + h is set again after doStep, so
that outputs with direct feedthrough refer to t + h); or the value at t and the slope
through fmi2SetRealInputDerivatives ('derivatives'). u(t) is the accepted value at t and
u(t + h) the iterate or the fresh output.

Time is a `fractions.Fraction` sum of exact step sizes (no drift); the end time and output
times are hit exactly by clipping the step.
"""

from __future__ import annotations

import logging
import math
import warnings
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from fractions import Fraction
from typing import Any

import numpy as np

from .acceleration import extrapolate, make_accelerator
from .connections import Connection, check_coupling
from .errors import FmuCallError, StepSizeTooSmallError
from .jacobian import InterfaceJacobian
from .schedule import GROWTH_THRESHOLD, chord_deviation, error_report, proposed_ratio, scaled
from .settings import CouplingSettings, StepControl
from .slave import Slave, input_mode_for

log = logging.getLogger("orchestrator")


def _as_slice(indices: np.ndarray) -> np.ndarray | slice:
    """`indices` as the slice of the same elements if they are consecutive and ascending."""
    if len(indices) and np.array_equal(indices, np.arange(indices[0], indices[0] + len(indices))):
        return slice(int(indices[0]), int(indices[0]) + len(indices))
    return indices


class ExplicitCouplingWarning(UserWarning):
    """Explicit coupling: no iteration and no rollback, accuracy and stability unchecked."""


def _rounded(h: Fraction) -> Fraction:
    """A proposed step size rounded down to two significant digits (exact decimals: the
    times stay short fractions, and the steps read well in steps.csv)."""
    exponent = math.floor(math.log10(float(h))) - 1
    unit = Fraction(10) ** exponent
    return math.floor(h / unit) * unit


def exact(value: float | Fraction) -> Fraction:
    """A float given by a user as the exact decimal it was written as (0.001 -> 1/1000)."""
    if isinstance(value, Fraction):
        return value
    return Fraction(repr(float(value)))


@dataclass(frozen=True)
class StepStats:
    """Statistics of one accepted communication step."""

    step: int
    """Index of the accepted step (1 for the first)."""
    time: float
    """End time of the step, s."""
    step_size: float
    """Accepted step size, s."""
    iterations: int
    """Passes over the slaves in the accepted attempt (1 = converged on the prediction)."""
    total_iterations: int
    """Passes including rejected attempts."""
    residual: float
    """Scaled interface residual max_i |r_i| / tol_i of the accepted iterate (<= 1)."""
    rejections: int
    """Rejected attempts before this step was accepted."""
    discards: int
    """How many of the rejections were caused by fmi2Discard."""
    error_estimate: float = math.nan
    """Scaled local error estimate of the interface over the step (1 = the step control's
    error tolerance; `railcosim_orchestrator.schedule`); NaN for the first step (iterative)."""
    error_variable: int = -1
    """Index (in `Master.interface_names`) of the variable with the largest estimate."""
    error_rejections: int = 0
    """How many of the rejections were for an error estimate above the tolerance."""


_STEP_FIELDS = tuple(field.name for field in fields(StepStats))


def _step_stats(*values: Any) -> StepStats:
    """StepStats(*values), all fields given: the same frozen object (its fields are what
    eq, hash and repr read), made without the frozen __init__'s object.__setattr__ per field
    (1.6 -> 0.7 us per step)."""
    stats = object.__new__(StepStats)
    stats.__dict__.update(zip(_STEP_FIELDS, values, strict=True))
    return stats


@dataclass
class _Attempt:
    converged: bool
    iterations: int
    residual: float
    reason: str = ""
    discarded: bool = False
    values: np.ndarray | None = None
    end: float = math.nan
    """float(t + h) of the attempt (computed once: Fraction sums cost microseconds)."""


@dataclass
class MasterSnapshot:
    """Everything needed to continue a run from a saved point (see Master.save_state)."""

    slave_states: list[Any]
    time: Fraction
    step_size: Fraction
    step_index: int
    clean_steps: int
    previous_step: Fraction | None
    history: list[tuple[float, np.ndarray]]
    values: np.ndarray
    magnitude: np.ndarray
    accelerator: object
    realign: bool = False
    error_magnitude: np.ndarray | None = None
    last_estimate: float = math.nan


class Master:
    """Couples slaves through connections; `advance()` does one accepted step.

    Parameters
    ----------
    slaves:
        The slaves, in Gauss-Seidel order (the first is stepped first).
    connections:
        Output -> input connections (see `connect_by_name` for interface names).
    step_control, settings:
        Step sizes and the coupling method.
    start_time, stop_time:
        Simulated interval, s (passed to fmi2SetupExperiment).
    start_values:
        {slave: {variable: value}} set before initialization (parameters, unconnected inputs).
    records:
        Extra (slave, variable) Real outputs recorded besides the interface variables.
    output_interval:
        If given, values are reported only at start_time + k * output_interval; steps are
        clipped to land on those times exactly (no interpolation).
    known_problems:
        Problems found before (e.g. by `connect_by_name`), reported with the others.
    input_modes:
        {slave: mode} overriding the input mode a slave's model description implies
        (`settings.INPUT_MODES`, chosen by `slave.input_mode_for`).
    """

    _merge_reads = True
    """Read the step-Jacobian values in the same fmi2GetReal call as the outputs (False: in a
    call of their own after it, as before; the tests compare the two)."""
    _integer_clock = True
    """Work out the steps of fixed step control in integer ticks (`_grid_step`; False: with
    Fractions only, as before; the tests compare the two)."""
    _float_paths = True
    """Work the convergence test and the error estimate out in Python floats over the few
    tear variables (the same IEEE operations in the same order as on arrays; False: with
    numpy, as before; the tests compare the two). Only up to `_FLOAT_PATH_LIMIT` tear
    variables: beyond, numpy's vectorised code is the faster."""
    _FLOAT_PATH_LIMIT = 8
    """Most tear variables for the float paths: the paper's bogie has 4; at a 16-wheel train's
    32 the float convergence test costs 24 us per pass against ~9-13 us for the numpy
    expression at any of these sizes (micro-benchmarks, integrator, session 8)."""

    def __init__(
        self,
        slaves: Sequence[Slave],
        connections: Sequence[Connection],
        step_control: StepControl,
        settings: CouplingSettings | None = None,
        start_time: float = 0.0,
        stop_time: float = 1.0,
        start_values: Mapping[str, Mapping[str, object]] | None = None,
        records: Sequence[tuple[str, str]] = (),
        output_interval: float | None = None,
        known_problems: Sequence[str] = (),
        input_modes: Mapping[str, str] | None = None,
    ):
        self.settings = settings or CouplingSettings()
        self.step_control = step_control
        self.slaves = list(slaves)
        self.connections = list(connections)
        self.start_values = {k: dict(v) for k, v in (start_values or {}).items()}
        problems = list(known_problems)
        if output_interval is not None and not (output_interval > 0):
            problems.append(f"output_interval = {output_interval!r}: must be > 0")
        elif output_interval is not None and exact(output_interval) % exact(
                step_control.max_step) != 0:
            problems.extend(
                f"FMU '{slave.name}' needs a constant step, but the output interval "
                f"{output_interval:g} s is not a multiple of the step {step_control.max_step:g} s"
                for slave in slaves if not slave.capabilities.can_handle_variable_step)
        if self.settings.coupling == "explicit" and step_control.error_controlled:
            problems.append("step control = 'error' needs coupling = 'iterative': a step of "
                            "explicit coupling cannot be rolled back and retried (its error "
                            "estimate is reported all the same)")
        self.input_overrides = dict(input_modes or {})
        check_coupling(self.slaves, self.connections, self.settings, step_control, start_time,
                       stop_time, records, self.start_values, problems, self.input_overrides)
        self.input_modes = {
            slave.name: input_mode_for(slave.capabilities, self.input_overrides.get(slave.name),
                                       self.settings.input_derivatives)
            for slave in self.slaves}
        if self.settings.coupling == "explicit":
            warnings.warn(
                "explicit coupling: the interface is not iterated and steps are never "
                "rejected; a stiff interface may give inaccurate or unstable results",
                ExplicitCouplingWarning, stacklevel=2)

        self.start_time = exact(start_time)
        self.stop_time = exact(stop_time)
        self.output_interval = exact(output_interval) if output_interval else None
        # (t, the first output time after t): valid for every time in [t, that output time)
        self._output_cache: tuple[Fraction, Fraction] | None = None
        self._max_step = exact(step_control.max_step)
        self._min_step = exact(step_control.smallest_step)
        self._shrink = exact(step_control.shrink_factor)
        self._growth = exact(step_control.growth_factor)
        self._tick = self._tick_denominator(exact(step_control.first_step))
        """The clock's tick is 1 / _tick s: `time` is kept as an integer count of ticks while
        it lies on them (`_grid_step`)."""
        self._start_ticks = self._on_grid(self.start_time)
        self._stop_ticks = self._on_grid(self.stop_time)
        self._interval_ticks = (None if self.output_interval is None else
                                self._on_grid(self.output_interval))
        # (a step size or an `until`, its ticks): worked out again when the object changes
        self._step_memo: tuple[Fraction | None, int | None] = (None, None)
        self._until_memo: tuple[Fraction | None, int | None] = (None, None)
        self._build_index(records)
        self._modes = [self.input_modes[slave.name] for slave in self.slaves]
        self._jacobian = InterfaceJacobian.build(
            self.slaves, self._input_names, [(idx, guess) for _, idx, guess in self._inputs],
            self._sources, [ks for _, ks in self._outputs], self._tear, self._modes)
        self._jacobian_available = self._jacobian.available
        # per slave, what one pass does with it (`_evaluate`), worked out once
        self._passes = [self._pass_plan(j) for j in range(len(self.slaves))]
        acceleration = self.settings.acceleration
        if acceleration == "auto":
            acceleration = "newton" if self._jacobian_available else "iqn-ils"
        self.acceleration = acceleration
        """The accelerator in use ('auto' resolved)."""
        # newton: the last assembled interface Jacobian (unscaled), whether it is complete,
        # the step size it is for and how many step attempts have used it
        self._jacobian_memo: tuple[np.ndarray, bool, float] | None = None
        self._jacobian_age = 0
        self.jacobian_reads = 0
        """How many times the FMUs' step Jacobians were read ('newton')."""
        self.accelerator = make_accelerator(acceleration, self.settings.initial_relaxation,
                                            self.settings.reuse_steps)
        self._time: Fraction | None = self.start_time
        self._ticks: int | None = self._start_ticks
        self.step_size = exact(step_control.first_step)
        if self.step_size == self._max_step:
            self.step_size = self._max_step  # the same object: `_accept` tells it by identity
        self.step_index = 0
        self._clean_steps = 0
        self._realign = False  # a grown step waits to end on its own grid (see _align)
        self._previous_step: Fraction | None = None
        self._history: deque[tuple[float, np.ndarray]] = deque(maxlen=3)
        self.values = np.zeros(len(self._sources))
        self._magnitude = np.zeros(len(self._tear))
        # largest |value| of every connected output so far: the scale of the error tolerance
        self._error_magnitude = np.zeros(len(self._sources))
        self._last_estimate = math.nan  # of the last accepted step (error control)
        # unscaled estimates of the tear variables per accepted step, for the run's report
        self._error_log: list[tuple[int, float, np.ndarray]] = []
        self._pending_error: np.ndarray | None = None
        self.initialized = False

    # -- exact time, in integer ticks where it can be -------------------------------------
    def _tick_denominator(self, first_step: Fraction) -> int:
        """The denominator of the clock's tick: a multiple of the denominators of the start,
        stop and output times and the step sizes given, times the sixth power of (the shrink
        factor's and 2): steps shortened by a few rejections, or halved by `_clip`, stay
        whole numbers of ticks."""
        denominator = 1
        for value in (self.start_time, self.stop_time, self.output_interval, self._max_step,
                      self._min_step, first_step):
            if value is not None:
                denominator = math.lcm(denominator, value.denominator)
        return denominator * math.lcm(2, self._shrink.denominator) ** 6

    def _on_grid(self, value: Fraction) -> int | None:
        """`value` in ticks, or None if it is not a whole number of them."""
        whole, rest = divmod(self._tick, value.denominator)
        return None if rest else value.numerator * whole

    @property
    def time(self) -> Fraction:
        """The current (communication) time, s, exact."""
        if self._time is None:
            assert self._ticks is not None  # one of the two is always known
            self._time = Fraction(self._ticks, self._tick)
        return self._time

    @time.setter
    def time(self, value: Fraction) -> None:
        self._time = value = exact(value)
        self._ticks = self._on_grid(value)

    def _grid_step(self, until: Fraction) -> tuple[int, int] | None:
        """(current time, next step) in ticks, as `advance` works them out with Fractions for
        fixed step control (the stop at `until` or the next output time, `_clip`), or None
        (a value off the ticks, a grown step that waits to realign, an `until` that
        `advance` refuses): then the Fractions decide. Integer arithmetic on one tick gives
        the same exact numbers (and float(n / d) of ints is correctly rounded, as float(Fraction)
        is), several times faster."""
        now = self._ticks
        if now is None or self._realign:
            return None
        step = self.step_size
        if step is not self._step_memo[0]:
            self._step_memo = (step, self._on_grid(step) if isinstance(step, Fraction) else None)
        if until is not self._until_memo[0]:
            self._until_memo = (until, self._on_grid(until))
        h = self._step_memo[1]
        stop = self._until_memo[1]
        if h is None or stop is None or not now < stop <= self._stop_ticks:  # type: ignore[operator]
            return None
        if self._interval_ticks is not None:
            start, interval = self._start_ticks, self._interval_ticks
            assert start is not None  # on the grid by construction
            stop = min(stop, start + ((now - start) // interval + 1) * interval)
        remaining = stop - now
        if remaining <= h:
            return now, remaining
        if 4 * (remaining - h) < h:  # `_clip`: remaining - h < h / 4
            return (now, remaining // 2) if remaining % 2 == 0 else None
        return now, h

    # -- structure -----------------------------------------------------------------------
    def _build_index(self, records: Sequence[tuple[str, str]]) -> None:
        order = {slave.name: j for j, slave in enumerate(self.slaves)}
        self._slave_by_name = {slave.name: slave for slave in self.slaves}
        sources: dict[tuple[str, str], int] = {}
        for conn in self.connections:
            sources.setdefault((conn.source, conn.source_variable), len(sources))
        self._sources = list(sources)
        gauss_seidel = self.settings.scheme == "gauss-seidel"
        tear = np.zeros(len(sources), dtype=bool)
        # per slave: input value references, source index, and whether the input reads the
        # iterate (guess) or the fresh output of a slave stepped earlier in this pass
        self._inputs: list[tuple[list[int], np.ndarray, np.ndarray]] = []
        self._input_names: list[list[str]] = []
        for j, slave in enumerate(self.slaves):
            vrs, idx, guess, names = [], [], [], []
            for conn in self.connections:
                if conn.target != slave.name:
                    continue
                k = sources[(conn.source, conn.source_variable)]
                reads_guess = not (gauss_seidel and order[conn.source] < j)
                tear[k] |= reads_guess
                vrs.append(slave.variables[conn.target_variable].value_reference)
                idx.append(k)
                guess.append(reads_guess)
                names.append(conn.target_variable)
            self._inputs.append((vrs, np.array(idx, dtype=int), np.array(guess, dtype=bool)))
            self._input_names.append(names)
        self._outputs: list[tuple[list[int], np.ndarray]] = []
        for slave in self.slaves:
            ks = [k for k, (s, _) in enumerate(self._sources) if s == slave.name]
            vrs = [slave.variables[self._sources[k][1]].value_reference for k in ks]
            self._outputs.append((vrs, np.array(ks, dtype=int)))
        self._tear = np.flatnonzero(tear)
        # the coupling tolerance of every connected output; the iteration uses the tear ones
        self._source_atol = np.empty(len(self._sources))
        self._source_rtol = np.empty(len(self._sources))
        error_atol = np.empty(len(self._sources))  # absolute part of the error tolerance
        for k, (slave_name, var_name) in enumerate(self._sources):
            var = self._slave_by_name[slave_name].variables[var_name]
            rule = self.settings.tolerance_for(f"{slave_name}.{var_name}", var_name, var.unit)
            self._source_atol[k], self._source_rtol[k] = rule.atol, rule.rtol
            error_atol[k] = rule.atol if rule.error_atol is None else rule.error_atol
        self._atol = self._source_atol[self._tear]
        self._rtol = self._source_rtol[self._tear]
        self._error_atol = error_atol[self._tear]
        # the same as Python lists, for the float paths (`_float_paths`)
        self._tear_list = self._tear.tolist()
        self._atol_list = self._atol.tolist()
        self._rtol_list = self._rtol.tolist()
        self._error_atol_list = self._error_atol.tolist()
        grouped: dict[str, list[tuple[str, int]]] = {}
        for slave_name, var_name in records:
            vr = self._slave_by_name[slave_name].variables[var_name].value_reference
            grouped.setdefault(slave_name, []).append((var_name, vr))
        # read slave by slave (one get_real call each); names follow the same order
        self._records: list[tuple[Slave, list[int]]] = [
            (self._slave_by_name[s], [vr for _, vr in items]) for s, items in grouped.items()]
        self._record_names = [f"{s}.{v}" for s, items in grouped.items() for v, _ in items]

    def _pass_plan(self, j: int) -> tuple:
        """(slave, input vrs, their source indices, which read the iterate, 'guess' / 'fresh' /
        'mixed', input mode, output vrs, their source indices, step-Jacobian vrs, the output
        and step-Jacobian vrs read together or None) of slave j."""
        vrs, idx, reads_guess = self._inputs[j]
        source = "guess" if reads_guess.all() else "fresh" if not reads_guess.any() else "mixed"
        out_vrs, ks = self._outputs[j]
        jac_vrs = self._jacobian.value_refs(j)
        # the first pass reads the step-Jacobian values in the same fmi2GetReal call as the
        # outputs (one FMI call fewer per slave and step; values read after the same doStep)
        merged = out_vrs + jac_vrs if out_vrs and jac_vrs and self._merge_reads else None
        # consecutive indices as slices: a[k0:k1] reads and assigns what a[ks] does, faster
        return (self.slaves[j], vrs, idx if source == "mixed" else _as_slice(idx), reads_guess,
                source, self._modes[j], out_vrs, _as_slice(ks), jac_vrs, merged)

    @property
    def interface_names(self) -> list[str]:
        """'slave.variable' of every connected output, in the order of `values`."""
        return [f"{s}.{v}" for s, v in self._sources]

    @property
    def tear_names(self) -> list[str]:
        """The iterated (fixed-point) variables of the chosen scheme."""
        return [self.interface_names[k] for k in self._tear]

    @property
    def record_names(self) -> list[str]:
        return list(self._record_names)

    # -- initialization ------------------------------------------------------------------
    def initialize(self, max_sweeps: int = 10) -> None:
        """Set up, set start values, make the interface consistent at the start time."""
        t0, t1 = float(self.start_time), float(self.stop_time)
        for slave in self.slaves:
            slave.setup_experiment(t0, t1)
            for var_name, value in self.start_values.get(slave.name, {}).items():
                slave.set_value(slave.variables[var_name], value)
        for slave in self.slaves:
            slave.enter_initialization_mode()
        # fixed-point sweeps over the initial values: outputs may depend on inputs. An FMU
        # may refuse to give outputs for its own start inputs (e.g. a track whose default
        # wheel positions lie beyond a short track): its first values are then unknown (NaN)
        # until the sweep has set its inputs, and unknown values are not passed on.
        values = self._read_outputs(tolerate_errors=True)
        for _sweep in range(max_sweeps):
            before = values.copy()
            for j, slave in enumerate(self.slaves):
                vrs, idx, _ = self._inputs[j]
                known = [k for k, i in enumerate(idx) if np.isfinite(values[i])]
                if known:
                    slave.set_real([vrs[k] for k in known], values[idx[known]].tolist())
                out_vrs, ks = self._outputs[j]
                if out_vrs:
                    values[ks] = slave.get_real(out_vrs)
            values = self._read_outputs()
            # settled when a whole sweep changes no value by more than its coupling
            # tolerance: iterated values may keep flipping in the last bits
            change = np.abs(values - before)
            if np.all(change <= self._source_atol + self._source_rtol * np.maximum(
                    np.abs(values), np.abs(before))):
                break
        else:
            log.warning("initial interface values did not settle in %d sweeps", max_sweeps)
        for slave in self.slaves:
            slave.exit_initialization_mode()
        self.values = self._read_outputs()
        self._error_magnitude = np.abs(self.values)
        self._history.clear()
        self._history.append((t0, self.values.copy()))
        self.initialized = True

    def _read_outputs(self, tolerate_errors: bool = False) -> np.ndarray:
        """Every connected output; with ``tolerate_errors`` an FMU that refuses (FmuCallError)
        gives NaN for its outputs instead (the first read of the initialisation)."""
        values = np.zeros(len(self._sources))
        for j, slave in enumerate(self.slaves):
            vrs, ks = self._outputs[j]
            if vrs:
                try:
                    values[ks] = slave.get_real(vrs)
                except FmuCallError as error:
                    if not tolerate_errors:
                        raise
                    log.info("initial outputs of '%s' not available yet: %s", slave.name, error)
                    values[ks] = np.nan
        return values

    def read_records(self) -> np.ndarray:
        """Current values of the recorded (non-interface) variables."""
        row: list[float] = []
        for slave, vrs in self._records:
            row += slave.get_real(vrs)  # one list, one array (not one per slave)
        return np.array(row, dtype=float)

    # -- one pass over the slaves -------------------------------------------------------
    def _evaluate(self, t: float, h: float, guess: np.ndarray,
                  jacobian: list[list[float] | None] | None = None
                  ) -> tuple[np.ndarray | None, str]:
        """Step every slave once with the iterate `guess` (all sources); fresh outputs.

        Returns (values, '') or (None, name of the slave that returned fmi2Discard). With a
        list `jacobian`, the values of each slave's declared step-Jacobian variables are
        appended to it (None for a slave that declares none).
        """
        fresh = guess.copy()
        for (slave, vrs, idx, reads_guess, source, mode, out_vrs, ks, jac_vrs,
             merged) in self._passes:
            if vrs:
                # np.where(reads_guess, guess[idx], fresh[idx]), without the where when every
                # input reads the same array (the same values)
                if source == "guess":
                    values = guess[idx]
                elif source == "fresh":
                    values = fresh[idx]
                    if isinstance(idx, slice):
                        values = values.copy()  # not a view: fresh changes below
                else:
                    values = np.where(reads_guess, guess[idx], fresh[idx])
                if mode == "end-of-step":
                    slave.set_real(vrs, values.tolist())
                elif mode == "step-mean":
                    # held over the step: the mean of the linear course integrates it to
                    # O(h^3) per step (the end value would lag by h/2, first order)
                    slave.set_real(vrs, (0.5 * (self.values[idx] + values)).tolist())
                else:
                    start = self.values[idx]
                    slave.set_real(vrs, start.tolist())
                    slave.set_real_input_derivatives(vrs, [1] * len(vrs),
                                                     ((values - start) / h).tolist())
            if not slave.do_step(t, h):
                return None, slave.name
            if vrs and mode == "step-mean":
                slave.set_real(vrs, values.tolist())  # outputs at t + h see the inputs there
            if jacobian is not None and merged is not None:
                read = slave.get_real(merged)
                count = len(out_vrs)
                fresh[ks] = read[:count]
                jacobian.append(read[count:])
                continue
            if out_vrs:
                fresh[ks] = slave.get_real(out_vrs)
            if jacobian is not None:
                jacobian.append(slave.get_real(jac_vrs) if jac_vrs else None)
        return fresh, ""

    def _save_states(self) -> list[Any]:
        return [slave.get_state() for slave in self.slaves]

    def _restore_states(self, states: Sequence[Any]) -> None:
        for slave, state in zip(self.slaves, states, strict=True):
            slave.set_state(state)

    def _free_states(self, states: Sequence[Any]) -> None:
        for slave, state in zip(self.slaves, states, strict=True):
            slave.free_state(state)

    def _predict(self, t_end: float) -> np.ndarray:
        times = [t for t, _ in self._history]
        values = [v for _, v in self._history]
        return extrapolate(times, values, t_end, self.settings.extrapolation_order)

    def _iterate(self, tf: float, hf: float, end: float, states: Sequence[Any],
                 at_start: bool) -> _Attempt:
        """One attempt of the step from tf to end = tf + hf (floats of the exact times)."""
        guess = self._predict(end)
        tear = self._tear
        x = guess[tear]
        start = np.abs(self.values[tear])
        first_size = np.abs(x)
        self._magnitude = np.maximum(self._magnitude, np.maximum(start, first_size))
        x_size: np.ndarray | None = first_size  # |x| of the first pass, then None: anew
        image_size: np.ndarray | None
        # |x(t)| as floats for `_residual_in_floats` (None: the arrays' test)
        start_list = (start.tolist() if self._float_paths and
                      0 < len(tear) <= self._FLOAT_PATH_LIMIT else None)
        weights = None
        acc = self.accelerator
        acc.start_step()
        residual = math.inf
        # the FMUs' step Jacobians are read in the first pass of an attempt (newton), every
        # jacobian_interval steps of the same size
        wants_jacobian = hasattr(acc, "set_jacobian") and self._jacobian_available
        memo = self._jacobian_memo
        if wants_jacobian and memo is not None and memo[2] == hf and (
                self._jacobian_age < self.settings.jacobian_interval):
            wants_jacobian = False
            self._jacobian_age += 1
        elif not wants_jacobian:
            memo = None
        for iteration in range(1, self.settings.max_iterations + 1):
            if not at_start:
                self._restore_states(states)
            at_start = False
            guess[tear] = x
            jacobian_values: list[list[float] | None] | None = (
                [] if wants_jacobian and iteration == 1 else None)
            fresh, discarded_by = self._evaluate(tf, hf, guess, jacobian_values)
            if fresh is None:
                return _Attempt(False, iteration, residual,
                                f"FMU '{discarded_by}' returned fmi2Discard", discarded=True)
            image = fresh[tear]
            quick = self._residual_in_floats(fresh, x, start_list) if start_list else None
            if quick is None:
                if not np.isfinite(fresh).all():
                    return _Attempt(False, iteration, residual, "non-finite interface values")
                # convergence test: |G(x) - x| <= atol + rtol * max(|x(t)|, |x|, |G(x)|)
                if x_size is None:
                    x_size = np.abs(x)
                image_size = np.abs(image)
                tolerance = self._atol + self._rtol * np.maximum(start, np.maximum(
                    x_size, image_size))
                residual = float((np.abs(image - x) / tolerance).max()) if len(tear) else 0.0
            else:
                residual = quick
                image_size = None
            x_size = None
            if residual <= 1.0:
                return _Attempt(True, iteration, residual, values=fresh, end=end)
            if weights is None:
                if image_size is None:
                    image_size = np.abs(image)
                # scaling of the accelerator's variables, fixed over the step so that the
                # secant information stays consistent: the tolerance at the largest magnitude
                # the variable has had in the run, this first image included (a variable
                # passing through zero keeps a sensible scale)
                self._magnitude = np.maximum(self._magnitude, image_size)
                weights = self._atol + self._rtol * self._magnitude
            if jacobian_values is not None:
                jac, complete = self._jacobian.assemble(jacobian_values)
                memo = self._jacobian_memo = (jac, complete, hf)
                self._jacobian_age = 1
                self.jacobian_reads += 1
                jacobian_values = None
            if memo is not None and iteration == 1:
                # in the accelerator's scaled variables x / weights
                acc.set_jacobian(memo[0] * weights[None, :] / weights[:, None], memo[1])
            x = acc.update(x / weights, image / weights) * weights
        return _Attempt(False, self.settings.max_iterations, residual,
                        f"no convergence in {self.settings.max_iterations} iterations")

    def _residual_in_floats(self, fresh: np.ndarray, x: np.ndarray, start: list[float]
                            ) -> float | None:
        """`_iterate`'s finiteness check of `fresh` and its scaled residual
        max |G(x) - x| / (atol + rtol max(|x(t)|, |x|, |G(x)|)) over the tear variables, in
        Python floats: the same IEEE operations in the same order as on the arrays, so the
        same number bit for bit. None (the arrays decide, with their warnings) for a value
        that is not finite, a scale that is zero or not finite, or a residual that is not
        finite."""
        values = fresh.tolist()
        if not math.isfinite(sum(values)):
            return None  # a non-finite value (or an overflowing sum): the arrays' check
        worst = 0.0
        for g, guess, s, atol, rtol in zip([values[k] for k in self._tear_list], x.tolist(),
                                           start, self._atol_list, self._rtol_list,
                                           strict=True):
            scale = atol + rtol * max(s, max(abs(guess), abs(g)))
            if not 0.0 < scale < math.inf:
                return None
            ratio = abs(g - guess) / scale
            if ratio > worst:
                worst = ratio
            elif ratio != ratio:
                return None  # NaN (x not finite)
        return worst if worst < math.inf else None

    # -- the step loop -------------------------------------------------------------------
    def _next_stop(self, until: Fraction) -> Fraction:
        stop = until
        if self.output_interval is not None:
            stop = min(stop, self._next_output())
        return stop

    def _next_output(self) -> Fraction:
        """The first output time after the current time (start + k output_interval).

        Worked out again only when the time has left the interval it was worked out for (no
        output time lies in between): Fraction division costs microseconds per step."""
        assert self.output_interval is not None
        cached = self._output_cache
        if cached is not None and cached[0] <= self.time < cached[1]:
            return cached[1]
        k = (self.time - self.start_time) // self.output_interval + 1
        following = self.start_time + k * self.output_interval
        self._output_cache = (self.time, following)
        return following

    def _align(self, h: Fraction) -> Fraction:
        """h, shortened so that the step ends on the grid of multiples of the current step
        size from the last output time (the start time without an output interval): after a
        rejection has halved the step and it has grown back, the communication points return
        to the nominal grid instead of staying shifted by the smaller step (a shifted grid
        samples every later output at other times than a run without the rejection)."""
        origin = self.start_time
        if self.output_interval is not None:
            origin += (self.time - self.start_time) // self.output_interval * self.output_interval
        offset = (self.time - origin) % self.step_size
        if not offset:
            self._realign = False
            return h
        return min(h, self.step_size - offset)

    def _clip(self, h: Fraction, stop: Fraction) -> Fraction:
        remaining = stop - self.time
        if remaining <= h:
            return remaining
        if remaining - h < h / 4:  # avoid a sliver of a step: two equal steps instead
            return remaining / 2
        return h

    def advance(self, until: float | Fraction | None = None) -> StepStats:
        """Do one accepted communication step (not past `until`, default the stop time)."""
        if not self.initialized:
            self.initialize()
        until = self.stop_time if until is None else exact(until)
        controlled = self.step_control.error_controlled
        plan = None
        if self._integer_clock and not controlled and self.settings.coupling != "explicit":
            plan = self._grid_step(until)
        ticks: int | None = None  # the end of the step in ticks (None: from the Fractions)
        if plan is not None:
            now, step = plan
            h = self.step_size if step == self._step_memo[1] else Fraction(step, self._tick)
            ticks = now + step
            tf, hf, end = now / self._tick, step / self._tick, ticks / self._tick
        else:
            if until > self.stop_time or until <= self.time:
                raise ValueError(f"cannot advance from t = {float(self.time)} s to "
                                 f"{float(until)} s (stop time {float(self.stop_time)} s)")
            stop = self._next_stop(until)
            t = self.time
            if controlled:
                h = self._even(self.step_size, stop)
            else:
                h = self._align(self.step_size) if self._realign else self.step_size
            if self.settings.coupling == "explicit":
                return self._advance_explicit(t, self._clip(h, stop))
            if not controlled:
                h = self._clip(h, stop)
            tf, hf, end = float(t), float(h), float(t + h)
        previous = self._previous_step
        if previous is not None and h is not previous and h != previous:
            self.accelerator.forget()  # the interface Jacobian depends on the step size
        states = self._save_states()
        rejections = discards = error_rejections = total = 0
        try:
            at_start = True
            while True:
                attempt = self._iterate(tf, hf, end, states, at_start)
                at_start = False
                total += attempt.iterations
                if attempt.converged:
                    assert attempt.values is not None  # a converged attempt has its values
                    estimate, variable = self._estimate(attempt.end, attempt.values)
                    if not (controlled and estimate > 1.0):
                        break
                    # converged, but the interface is not resolved by this step
                    error_rejections += 1
                    attempt.reason = (f"converged, but the local error estimate is "
                                      f"{estimate:.3g} times the tolerance "
                                      f"({self.interface_names[variable]})")
                    ratio = proposed_ratio(estimate, self.step_control.safety_factor,
                                           self.step_control.min_ratio,
                                           self.step_control.max_ratio)
                    smaller = _rounded(h * exact(ratio))
                    if smaller < self._min_step < h:
                        smaller = self._min_step  # the smallest step is tried before giving up
                else:
                    smaller = h * self._shrink
                rejections += 1
                discards += attempt.discarded
                self.accelerator.discard_step()
                self.accelerator.forget()
                self._clean_steps = 0
                log.debug("t=%.9g: step %.3e rejected (%s)", tf, hf, attempt.reason)
                if smaller < self._min_step or smaller >= h:
                    self._restore_states(states)
                    raise StepSizeTooSmallError(tf, hf, attempt.residual, attempt.reason)
                h = smaller
                self.step_size = smaller
                hf, end, ticks = float(h), float(self.time + h), None
        finally:
            self._free_states(states)
        self.accelerator.accept_step()
        assert attempt.values is not None  # a converged attempt has its values
        stats = self._accept(self.time if ticks is None else None, h, attempt.values,
                             attempt.iterations, total, attempt.residual, rejections, discards,
                             estimate, variable, error_rejections, (ticks, end, hf))
        if controlled:
            self._propose_step(h, estimate, rejections)
        return stats

    def _even(self, h: Fraction, stop: Fraction) -> Fraction:
        """Error control: the remaining time to the next stop (output time, end) in equal
        steps no longer than h, so that the step stays constant between stops (IQN-ILS keeps
        its secant pairs while the step does not change) and no sliver is left."""
        remaining = stop - self.time
        count = math.ceil(remaining / h)
        return remaining / count

    def _propose_step(self, h: Fraction, estimate: float, rejections: int) -> None:
        """Error control: the next step size from the accepted step h and its estimate.

        The growth follows the larger of this estimate and the previous one: the estimate of
        an oscillating interface sampled at a few points per period varies from step to step,
        and growing on one low value is mostly rejected at once (measured on the oscillator:
        24 % rejected steps on single estimates)."""
        control = self.step_control
        previous, self._last_estimate = self._last_estimate, estimate
        if np.isfinite(previous) and np.isfinite(estimate):
            estimate = max(estimate, previous)
        ratio = proposed_ratio(estimate, control.safety_factor, control.min_ratio,
                               control.max_ratio)
        if rejections:
            ratio = min(ratio, 1.0)  # no growth right after a rejection
        if 1.0 <= ratio < GROWTH_THRESHOLD:
            proposal = h
        else:
            proposal = _rounded(h * exact(ratio))
        self.step_size = max(self._min_step, min(self._max_step, proposal))

    def _estimate(self, t_end: float, values: np.ndarray,
                  defect: np.ndarray | None = None) -> tuple[float, int]:
        """Scaled local error estimate of a step ending at t_end with the interface `values`
        (`railcosim_orchestrator.schedule`) over the tear variables, and the index (in
        `interface_names`) of the variable that sets it. NaN if there is neither a defect nor
        two accepted points before the step."""
        if defect is None and len(self._history) >= 2 and self._float_paths and \
                len(self._tear_list) <= self._FLOAT_PATH_LIMIT:
            quick = self._estimate_in_floats(t_end, values)
            if quick is not None:
                return quick
        error = None
        if len(self._history) >= 2:
            (t0, y0), (t1, y1) = self._history[-2], self._history[-1]
            error = chord_deviation((t0, t1, t_end), (y0, y1, values))
        if defect is not None:
            error = defect if error is None else np.maximum(error, defect)
        if error is None:
            return math.nan, -1
        # the tear variables: the inputs the master predicts and iterates (the others are
        # fresh outputs of an FMU stepped earlier in the same pass)
        tear = self._tear
        self._pending_error = tear_error = error[tear]
        magnitude = np.maximum(self._error_magnitude[tear], np.abs(values[tear]))
        estimate, k = scaled(tear_error, self._error_atol, magnitude,
                             self.step_control.error_tolerance)
        return estimate, int(tear[k]) if k >= 0 else -1

    def _estimate_in_floats(self, t_end: float, values: np.ndarray) -> tuple[float, int] | None:
        """`_estimate` without a defect, worked out in Python floats over the tear variables
        only: the same operations in the same order as `chord_deviation` and `scaled` on
        arrays (elementwise IEEE arithmetic, so the same numbers bit for bit), without a
        dozen numpy calls on a few elements. None (the arrays decide) for anything a float
        path could treat differently: equal times, a zero scale, a value that is not finite.
        """
        (t0, y0), (t1, y1) = self._history[-2], self._history[-1]
        t0, t1, t2 = float(t0), float(t1), float(t_end)
        late, early, span = t2 - t1, t1 - t0, t2 - t0
        if not (late and early and span):
            return None
        square = late ** 2
        first, middle, last = y0.tolist(), y1.tolist(), values.tolist()
        grown = self._error_magnitude.tolist()
        tolerance = self.step_control.error_tolerance
        errors, ratios = [], []
        for k, atol in zip(self._tear_list, self._error_atol_list, strict=True):
            b = middle[k]
            c = last[k]
            error = abs(((c - b) / late - (b - first[k]) / early) / span) * square / 4.0
            scale = atol + tolerance * max(grown[k], abs(c))
            if not scale:
                return None
            errors.append(error)
            ratios.append(abs(error) / scale)
        if not ratios:
            return None
        if not math.isfinite(sum(ratios)) or not math.isfinite(sum(grown)):
            return None  # NaN or inf somewhere: numpy's propagation decides
        estimate = max(ratios)
        self._pending_error = np.array(errors)
        return estimate, self._tear_list[ratios.index(estimate)]

    def _advance_explicit(self, t: Fraction, h: Fraction) -> StepStats:
        guess = self._predict(float(t + h))
        fresh, discarded_by = self._evaluate(float(t), float(h), guess)
        if fresh is None:
            raise FmuCallError(f"FMU '{discarded_by}' returned fmi2Discard at t = {float(t):.9g}"
                               f" s with step {float(h):.3e} s; explicit coupling cannot roll "
                               "back and retry (use coupling = 'iterative')")
        residual = float("nan")
        # the inputs of the pass were the prediction: their error is the interface defect
        defect = np.zeros(len(self._sources))
        defect[self._tear] = np.abs(fresh[self._tear] - guess[self._tear])
        estimate, variable = self._estimate(float(t + h), fresh, defect)
        return self._accept(t, h, fresh, 1, 1, residual, 0, 0, estimate, variable)

    def _accept(self, t: Fraction | None, h: Fraction, values: np.ndarray, iterations: int,
                total: int, residual: float, rejections: int, discards: int,
                estimate: float = math.nan, variable: int = -1, error_rejections: int = 0,
                clock: tuple[int | None, float, float] | None = None) -> StepStats:
        """Accept the step h from t; `clock` = (the end in ticks, its float, float(h)) where
        `advance` worked the step out in ticks (then t is None)."""
        if clock is not None and clock[0] is not None:
            self._ticks, self._time = clock[0], None
            end, step = clock[1], clock[2]
        else:
            assert t is not None  # given unless the end is in ticks
            self.time = t + h
            end, step = float(self.time), float(h)
        self.values = values
        self._error_magnitude = np.maximum(self._error_magnitude, np.abs(values))
        if self._pending_error is not None:
            self._error_log.append((self.step_index + 1, end, self._pending_error))
            self._pending_error = None
        self._history.append((end, values.copy()))
        self.step_index += 1
        self._previous_step = h
        if rejections == 0 and not self.step_control.error_controlled:
            self._clean_steps += 1
            if self._clean_steps >= self.step_control.growth_after and (
                self.step_size is not self._max_step and self.step_size < self._max_step
            ):
                self.step_size = min(self.step_size * self._growth, self._max_step)
                self._clean_steps = 0
                self._realign = True
        return _step_stats(self.step_index, end, step, iterations, total, residual, rejections,
                           discards, estimate, variable, error_rejections)

    def error_report(self) -> dict[str, Any]:
        """Statistics of the run's local error estimates (`schedule.error_report`), scaled
        with each tear variable's largest magnitude over the run so far."""
        log_ = self._error_log
        tear = self._tear
        errors = np.array([e for _, _, e in log_]).reshape(len(log_), len(tear))
        return error_report(np.array([k for k, _, _ in log_], dtype=int),
                            np.array([t for _, t, _ in log_]), errors, self._error_atol,
                            self._error_magnitude[tear], self.step_control.error_tolerance,
                            self.tear_names, self.settings.coupling, self.step_control.control)

    def at_output_time(self) -> bool:
        """True if the current time is a reporting time (every step without an interval)."""
        if self.output_interval is None:
            return True
        now, interval = self._ticks, self._interval_ticks
        if now is not None and interval is not None and self._integer_clock:
            assert self._start_ticks is not None  # on the grid by construction
            return (now - self._start_ticks) % interval == 0 or now == self._stop_ticks
        cached = self._output_cache
        if cached is not None and cached[0] < self.time <= cached[1]:
            # no output time lies between cached[0] and cached[1]
            return self.time == cached[1] or self.time == self.stop_time
        return (self.time - self.start_time) % self.output_interval == 0 or (
            self.time == self.stop_time)

    # -- pause and continue --------------------------------------------------------------
    def save_state(self) -> MasterSnapshot:
        """Snapshot of the whole coupled run (slave states and master memory)."""
        return MasterSnapshot(
            slave_states=self._save_states(), time=self.time, step_size=self.step_size,
            step_index=self.step_index, clean_steps=self._clean_steps,
            previous_step=self._previous_step,
            history=[(t, v.copy()) for t, v in self._history], values=self.values.copy(),
            magnitude=self._magnitude.copy(), accelerator=self.accelerator.snapshot(),
            realign=self._realign, error_magnitude=self._error_magnitude.copy(),
            last_estimate=self._last_estimate)

    def restore_state(self, snapshot: MasterSnapshot) -> None:
        """Go back to a snapshot (it stays valid and can be restored again)."""
        self._restore_states(snapshot.slave_states)
        self.time = snapshot.time
        self.step_size = snapshot.step_size
        self.step_index = snapshot.step_index
        self._clean_steps = snapshot.clean_steps
        self._previous_step = snapshot.previous_step
        self._realign = snapshot.realign
        self._history = deque(((t, v.copy()) for t, v in snapshot.history), maxlen=3)
        self.values = snapshot.values.copy()
        self._magnitude = snapshot.magnitude.copy()
        if snapshot.error_magnitude is not None:
            self._error_magnitude = snapshot.error_magnitude.copy()
        self._last_estimate = snapshot.last_estimate
        self._error_log = [entry for entry in self._error_log if entry[0] <= self.step_index]
        self._pending_error = None
        self.accelerator.restore(snapshot.accelerator)
        self._jacobian_memo = None  # read again at the next step

    def free_snapshot(self, snapshot: MasterSnapshot) -> None:
        self._free_states(snapshot.slave_states)
        snapshot.slave_states = []

    def close(self) -> None:
        """Terminate and free every slave (errors of one do not stop the others)."""
        first_error: Exception | None = None
        for slave in self.slaves:
            for call in (slave.terminate, slave.free):
                try:
                    call()
                except Exception as error:  # keep freeing the others
                    first_error = first_error or error
        if first_error is not None:
            raise first_error
