"""FMI-independent runtime of the vehicle FMU: variables, modes, steps and snapshots.

The pythonfmu script (``railcosim_vehicle_fmu.py``) is a thin adapter that registers the
variables listed by :meth:`VehicleFmuCore.variables` and forwards the FMI calls here, so the
behaviour of the FMU (initialisation, step, discard, rollback) is testable without FMI.

The vehicle is a :class:`VehicleVariant`: :class:`BogieVariant` (the default, the paper's bogie
with n = 1 or 2 wheels) or the car of :mod:`railcosim_fmus.vehicle.car_fmu_core` (n = 4). A
variant gives the parameters, the model, the wheel spacing and the monitored bodies; all the
rest below is common.

Interface (project contract; z positive downward, SI units, force positive in compression),
for wheel i = 1..n, wheel 1 leading:

* inputs ``contact[i].rail_z`` (m) and ``contact[i].rail_vz`` (m/s): position and velocity of
  the rail surface under wheel i at the END of the coming communication step, t + H (the
  project master's convention: inputs are set to end-of-step values). Within the step the rail
  follows the cubic Hermite curve from the values at t (the previous step's inputs, kept in
  the state) to these (see :mod:`railcosim_fmus.vehicle.model`);
* outputs ``contact[i].x`` (m) and ``contact[i].force`` (N) plus monitors (compression, wheel
  and frame displacement, velocity, acceleration, frame pitch);
* parameters: ``speed``, ``first_wheel_position`` and the model parameters.

Outputs refer to the FMU's current time, with the rail where it is at that time (the inputs of
the last completed step). Setting inputs after initialisation therefore changes no output
before the next fmi2DoStep: the FMU has no direct feedthrough in co-simulation.

In initialisation mode the inputs are the rail at the start time: the outputs describe the
static equilibrium on the rail positions set so far, and leaving initialisation mode fixes
that equilibrium (and those rail values, as the start of the first step) as the initial state.
If no rail input is set before fmi2ExitInitializationMode, the first fmi2DoStep instead takes
its rail inputs as the rail at the start time too (held over that step) and starts from the
static equilibrium on them: a host that does not initialise the coupling starts from statics.

A step that cannot be completed (non-finite inputs, wrong communication point, integration
failure) leaves the state untouched at the start of the step and returns a reason, which the
FMU reports as fmi2Discard. Snapshots for fmi2Get/SetFMUstate are independent copies, taken on
save and again on restore (the vehicle state, whose arrays are read-only, is shared), so one
saved state can be restored any number of times.
"""

from __future__ import annotations

import copy
import functools
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, Protocol

import numpy as np
from railcosim_fmus.fmi_adapter.spec import TIME_TOLERANCE, VariableSpec, grouped

from ..common.errors import ParameterError
from ..common.jit import numba_wanted
from ..common.schema import schema_fields
from .jacobian import StepJacobianRecord, step_jacobian
from .kernels import compiled_rk4, compiled_vehicle_kernels
from .model import (
    RailMotion,
    VehicleModel,
    VehicleOutputs,
    VehicleState,
    VehicleStepError,
    build_model,
    evaluate,
    reference_step,
    static_equilibrium,
)
from .parameters import VehicleParameters, x2000_parameters
from .stepper import StepPlan, plan_for, stage_fractions
from .wheel_defects import OutOfRound, WheelDefects, WheelFlat, WheelTread

DEFAULT_SPEED = 200.0 / 3.6
"""Train speed of the paper's simulations, 200 km/h (m/s)."""

DEFAULT_FIRST_WHEEL_POSITION = 9.0023
"""x of wheel 1 at the start time in the paper case (m; cases/paper_*.toml): with the X2
wheelbase wheel 2 starts at 6.1023 m, both on the default 100-bay track. The track FMU's
default contact inputs are the same positions, so the two FMUs' defaults form a working pair."""

# Model parameters exposed by the FMU: field name -> (unit, description), generated from the
# field metadata of VehicleParameters (unit, meaning, source; railcosim_fmus.common.schema).
_MODEL_PARAMETERS: dict[str, tuple[str | None, str]] = {
    f.name: (f.unit, f.description) for f in schema_fields(VehicleParameters)}

# Tread parameters of each wheel, wheel[i].<name>: name -> (FMI type, unit, default,
# description); the physics and the checks are in railcosim_fmus.vehicle.wheel_defects.
_WHEEL_PARAMETERS: dict[str, tuple[str, str | None, Any, str]] = {
    "radius": ("Real", "m", WheelTread().radius,
               "Wheel rolling radius R (X2 power car: 1.1 m diameter); the wheel turns by "
               "x/R (rolling without slip)"),
    "flat.length": ("Real", "m", 0.0, "Wheel flat length along the tread (0: no flat)"),
    "flat.depth": ("Real", "m", 0.0,
                   "Depth of a rounded flat (shape 'new': 0, the depth is l^2/(8R))"),
    "flat.angle": ("Real", "rad", 0.0,
                   "Angle the wheel turns from the start time until the flat's centre is on "
                   "the rail"),
    "flat.shape": ("String", None, "rounded",
                   "'rounded' (Nielsen and Igeland's worn flat) or 'new' (sharp edges)"),
    "out_of_round.order": ("Integer", None, 0,
                           "Harmonic order n of an out-of-round wheel (0: round)"),
    "out_of_round.amplitude": ("Real", "m", 0.0, "Amplitude of the radius deviation"),
    "out_of_round.phase": ("Real", "rad", 0.0, "Phase of the radius deviation at the start"),
}


@dataclass(frozen=True)
class BodyOutputs:
    """Monitor outputs of one rigid body of the vehicle: ``<prefix>.z``, ``.vz``, ``.az`` and,
    if it pitches, ``.pitch``, ``.pitch_rate``, ``.pitch_acceleration``."""

    prefix: str
    """Variable name prefix, e.g. ``frame`` or ``carbody``."""
    noun: str
    """The body in the descriptions, e.g. ``frame`` or ``bogie 1 frame``."""
    bounce_dof: int
    """Index of the body's vertical displacement in q."""
    pitch_dof: int | None = None
    """Index of its pitch angle in q, or None."""


class VehicleVariant(Protocol):
    """What differs between the vehicles one FMU core can run (the bogie, a car)."""

    @property
    def defaults(self) -> Any:
        """Default parameters: a frozen dataclass whose fields include the FMU parameters."""
        ...

    @property
    def parameter_table(self) -> Mapping[str, tuple[str | None, str]]:
        """FMU model parameters: field name -> (unit, description)."""
        ...

    def build_model(self, parameters: Any) -> VehicleModel:
        """The assembled model for a parameter set."""
        ...

    def wheel_lag(self, values: Mapping[str, float], index: int) -> float:
        """Distance of wheel ``index`` (0-based) behind wheel 1 (m) for the parameter values."""
        ...

    def calculated_parameters(self) -> list[tuple[VariableSpec, Callable[[Any], float]]]:
        """calculatedParameter variables with their value as a function of the parameters."""
        ...

    def bodies(self) -> list[BodyOutputs]:
        """The rigid bodies above the wheels whose motion the FMU outputs."""
        ...


class BogieVariant:
    """The paper's bogie (or one wheel) of :mod:`railcosim_fmus.vehicle.model`."""

    def __init__(self, wheelset_count: int) -> None:
        self.defaults = x2000_parameters(wheelset_count)
        self.parameter_table = {
            name: spec for name, spec in _MODEL_PARAMETERS.items()
            if self.defaults.has_pitch or name != "frame_pitch_inertia"
        }

    def build_model(self, parameters: Any) -> VehicleModel:
        return build_model(parameters)

    def wheel_lag(self, values: Mapping[str, float], index: int) -> float:
        return index * values["wheelbase"]

    def calculated_parameters(self) -> list[tuple[VariableSpec, Callable[[Any], float]]]:
        return [(
            VariableSpec(
                "carbody_force", "calculatedParameter", "fixed", "N",
                "Carbody weight share acting on the frame (F_ext of Eq. 1)",
            ),
            lambda parameters: parameters.carbody_force,
        )]

    def bodies(self) -> list[BodyOutputs]:
        return [BodyOutputs("frame", "frame", 0, 1 if self.defaults.has_pitch else None)]


def wheel_defects(values: Mapping[str, Any], wheelset_count: int) -> WheelDefects:
    """The validated tread defects of ``wheelset_count`` wheels from the ``wheel[i].<name>``
    parameter values (missing names take their defaults)."""

    def value(i: int, name: str) -> Any:
        return values.get(f"wheel[{i + 1}].{name}", _WHEEL_PARAMETERS[name][2])

    def tread(i: int) -> WheelTread:
        return WheelTread(
            radius=value(i, "radius"),
            flat=WheelFlat(value(i, "flat.length"), value(i, "flat.depth"),
                           value(i, "flat.angle"), value(i, "flat.shape")),
            out_of_round=OutOfRound(value(i, "out_of_round.order"),
                                    value(i, "out_of_round.amplitude"),
                                    value(i, "out_of_round.phase")))

    return WheelDefects(tuple(tread(i) for i in range(wheelset_count)))


def check_speed(value: Any) -> None:
    """ParameterError unless ``speed`` is a finite number >= 0 (m/s)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not (math.isfinite(value) and value >= 0.0):
        raise ParameterError(f"speed = {value!r} m/s: must be a finite number >= 0 (the "
                             "bogie travels towards +x)")


def parameter_problems(values: Mapping[str, Any], wheelset_count: int = 2
                       ) -> list[tuple[list[str], str]]:
    """Every problem of a set of bogie FMU parameter values at once, without an FMU core:
    (the parameter names concerned, message naming the value and what is allowed). Model
    parameters are checked one by one (the others at their defaults), the tread parameters of
    each wheel together (a flat's depth depends on its length), unknown names are left to the
    caller (the modelDescription lists the names)."""
    variant = BogieVariant(wheelset_count)
    problems: list[tuple[list[str], str]] = []
    wheels: dict[int, dict[str, Any]] = {}
    for name, value in values.items():
        try:
            if name == "speed":
                check_speed(value)
            elif name == "first_wheel_position":
                if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                        not math.isfinite(value):
                    raise ParameterError(f"first_wheel_position = {value!r} m: must be a "
                                         "finite number")
            elif name in variant.parameter_table:
                replace(variant.defaults, **{name: value})
            elif name.startswith("wheel[") and "]." in name:
                index = name[len("wheel["):name.index("]")]
                if index.isdigit() and 1 <= int(index) <= wheelset_count:
                    wheels.setdefault(int(index), {})[name] = value
        except (TypeError, ValueError) as error:
            problems.append(([name], str(error)))
    for tread_values in wheels.values():
        try:
            wheel_defects(tread_values, wheelset_count)
        except (TypeError, ValueError) as error:
            problems.append((list(tread_values), str(error)))
    return problems


@dataclass
class _Runtime:
    """Everything an FMU state snapshot must contain."""

    parameter_values: dict[str, float]
    speed: float
    first_wheel_position: float
    rail_z: np.ndarray
    """Inputs as last set: rail at the end of the coming step (at the start time in init)."""
    rail_vz: np.ndarray
    rail_now_z: np.ndarray
    """Rail under the wheels at the FMU's current time (start of the coming step)."""
    rail_now_vz: np.ndarray
    wheel_values: dict[str, Any] = field(default_factory=dict)
    """Tread parameters 'wheel[i].<name>' (see _WHEEL_PARAMETERS)."""
    start_time: float = 0.0
    time: float = 0.0
    initialised: bool = False
    state: VehicleState | None = None
    rail_set: bool = False
    """Whether a host set a rail input before the end of initialisation."""
    rail_from_first_step: bool = False
    """Initialised with no rail input set: the first fmi2DoStep takes its rail inputs as the
    rail at the start time and starts from the static equilibrium on them."""

    def copy(self) -> _Runtime:
        """Independent copy for a snapshot: the input arrays (changed in place by the setters)
        are copied; ``state`` is shared, since its arrays are read-only
        (:func:`_frozen_state`). The parameter dictionaries and the rail at the current time
        change in place only before initialisation (the parameter setters refuse after it, the
        steps assign new rail arrays): copied then, shared once initialised. Field by field,
        not ``dataclasses.replace`` (a few times cheaper again: the master takes a snapshot
        every step and restores it every pass)."""
        new = object.__new__(_Runtime)
        new.__dict__.update(self.__dict__)
        new.rail_z, new.rail_vz = self.rail_z.copy(), self.rail_vz.copy()
        if not self.initialised:
            new.parameter_values = dict(self.parameter_values)
            new.wheel_values = dict(self.wheel_values)
            new.rail_now_z, new.rail_now_vz = self.rail_now_z.copy(), self.rail_now_vz.copy()
        return new


def _frozen_state(state: VehicleState) -> VehicleState:
    """``state`` with read-only arrays (in place), so that snapshots can share it."""
    state.positions.flags.writeable = False
    state.velocities.flags.writeable = False
    return state


def _reuse_default() -> bool:
    """Snapshots share the read-only state unless RAILCOSIM_REUSE=0 (then deep copies, the
    previous path, for comparisons)."""
    return os.environ.get("RAILCOSIM_REUSE", "1").strip() != "0"


@dataclass(frozen=True)
class _StepSetup:
    """What every step of the current parameters needs, prepared once (issue 15)."""

    plan: StepPlan | None
    """The model's whole-step plan (railcosim_fmus.vehicle.stepper), None for a contact law
    it does not cover (then ``model.reference_step``)."""
    defects: WheelDefects | None
    """The wheel defects if any is active, else None (round wheels: no drop work at all)."""
    key: tuple[Any, ...]
    """The parameter values it was prepared for (``VehicleFmuCore._parameter_key``)."""


class VehicleFmuCore:
    """Runtime behind the vehicle FMU for ``wheelset_count`` wheels (fixed when built), or for
    another vehicle ``variant`` (a car: :mod:`railcosim_fmus.vehicle.car_fmu_core`).

    A step runs in one call of a :class:`~railcosim_fmus.vehicle.stepper.StepPlan` (the numba
    kernel, or its pure-Python fallback) and the getters read Python floats cached per step;
    ``whole_step = False`` runs the previous path instead (``model.reference_step`` on a
    ``RailMotion``, outputs from ``evaluate``, the Jacobian from ``jacobian.step_jacobian``),
    kept as the reference of the tests and the benchmarks."""

    def __init__(self, wheelset_count: int = 2, variant: VehicleVariant | None = None) -> None:
        variant = variant or BogieVariant(wheelset_count)
        defaults = variant.defaults
        wheelset_count = defaults.wheelset_count
        names = [f.name for f in fields(defaults) if f.name in variant.parameter_table]
        self._variant = variant
        self._wheelset_count = wheelset_count
        self._defaults = defaults
        zeros = np.zeros(wheelset_count)
        self._run = _Runtime(
            parameter_values={name: float(getattr(defaults, name)) for name in names},
            speed=DEFAULT_SPEED,
            first_wheel_position=DEFAULT_FIRST_WHEEL_POSITION,
            rail_z=zeros.copy(),
            rail_vz=zeros.copy(),
            rail_now_z=zeros.copy(),
            rail_now_vz=zeros.copy(),
            wheel_values={f"wheel[{i + 1}].{name}": default
                          for i in range(wheelset_count)
                          for name, (_, _, default, _) in _WHEEL_PARAMETERS.items()},
        )
        self._model_cache: tuple[tuple[Any, ...], VehicleModel] | None = None
        self._defects_cache: tuple[tuple[Any, ...], WheelDefects] | None = None
        self._outputs: VehicleOutputs | None = None
        self._values: list[float] | None = None
        """The outputs at the current time as floats: [q, q', force, compression, q'']."""
        self._setup: _StepSetup | None = None
        """Prepared for the current parameters (None: to prepare; reset by every setter)."""
        self._lags: tuple[dict[str, float], list[float]] | None = None
        """The wheel lags behind wheel 1 and the parameter values they are for."""
        self.whole_step = True
        """Step with the whole-step plan (False: the previous path, for comparisons)."""
        self._ndof_cache: int | None = None
        self._static_state: VehicleState | None = None
        self._init_failure: str | None = None
        self._share = _reuse_default()
        self._compiled = numba_wanted()
        """Use the optional compiled RK4 kernel (RAILCOSIM_NUMBA not 0 when made)."""
        # the last step, for the step-Jacobian outputs (fmus/vehicle/jacobian.py)
        self._step_jacobian = StepJacobianRecord(wheelset_count)

    # ----------------------------------------------------------------- parameters and model
    @property
    def wheelset_count(self) -> int:
        return self._wheelset_count

    def parameters(self) -> Any:
        """The validated model parameters from the current parameter values: the variant's
        dataclass (``VehicleParameters`` for the bogie)."""
        # the parameters dataclass validates the values in its __post_init__
        return replace(self._defaults, **self._run.parameter_values)

    def wheel_defects(self) -> WheelDefects:
        """The validated tread defects of all wheels from the current parameter values
        (cached: the FMU asks for them at every step)."""
        key = tuple(self._run.wheel_values.values())
        if self._defects_cache is None or self._defects_cache[0] != key:
            self._defects_cache = (key, self._build_wheel_defects())
        return self._defects_cache[1]

    def _build_wheel_defects(self) -> WheelDefects:
        return wheel_defects(self._run.wheel_values, self._wheelset_count)

    def model(self) -> VehicleModel:
        """The assembled model for the current parameter values (cached).

        With a wheel defect the internal substep is also bounded by the defect's passage time
        (:meth:`WheelDefects.max_substep`), so a flat is resolved at any speed."""
        key = self._parameter_key()
        if self._model_cache is None or self._model_cache[0] != key:
            model = self._variant.build_model(self.parameters())
            defects = self.wheel_defects()
            if defects.active:
                bound = defects.max_substep(self._run.speed)
                if bound < model.max_substep:
                    model = replace(model, max_substep=bound)
            self._model_cache = (key, model)
        return self._model_cache[1]

    def _parameter_key(self) -> tuple[Any, ...]:
        """Every value the model and the wheel defects depend on."""
        return (*self._run.parameter_values.values(), self._run.speed,
                *self._run.wheel_values.values())

    def _wheel_drop(self, time: float) -> np.ndarray | None:
        """Profile drop of the treads (m) at ``time`` (s), None for round wheels."""
        defects = self.wheel_defects()
        if not defects.active:
            return None
        return defects.drop(self._run.speed * (time - self._run.start_time))

    def _static_on(self, rail_z: np.ndarray, time: float) -> VehicleState:
        """Static equilibrium on the rail at ``rail_z`` with the treads as they are at
        ``time``: a tread drop acts on the compression like a lowered rail."""
        drop = self._wheel_drop(time)
        return static_equilibrium(self.model(), rail_z if drop is None else rail_z + drop)

    def _set_wheel_parameter(self, name: str, value: Any) -> None:
        self._require_not_initialised(name)
        self._run.wheel_values[name] = value
        self._model_cache = None
        self._setup = None
        self._invalidate()

    def _require_not_initialised(self, name: str) -> None:
        if self._run.initialised:
            raise ValueError(f"{name} is a fixed parameter: it cannot change after initialisation")

    def _set_parameter(self, name: str, value: float) -> None:
        self._require_not_initialised(name)
        self._run.parameter_values[name] = float(value)
        self._setup = None
        self._lags = None
        self._invalidate()

    def _set_speed(self, value: float) -> None:
        self._require_not_initialised("speed")
        check_speed(value)
        self._run.speed = float(value)
        self._setup = None

    def _set_first_wheel_position(self, value: float) -> None:
        self._require_not_initialised("first_wheel_position")
        self._run.first_wheel_position = float(value)

    # ----------------------------------------------------------------------------- inputs
    def _set_rail_z(self, index: int, value: float) -> None:
        self._run.rail_z[index] = value
        if not self._run.initialised:  # in initialisation the input is the rail at start
            self._run.rail_set = True
            self._run.rail_now_z[index] = value
            self._invalidate()

    def _set_rail_vz(self, index: int, value: float) -> None:
        self._run.rail_vz[index] = value
        if not self._run.initialised:
            self._run.rail_set = True
            self._run.rail_now_vz[index] = value

    def _invalidate(self) -> None:
        self._outputs = None
        self._values = None
        self._static_state = None

    # ---------------------------------------------------------------------------- outputs
    def _current_state(self) -> VehicleState:
        if self._run.initialised:
            assert self._run.state is not None
            return self._run.state
        if self._static_state is None:
            self._static_state = self._static_on(self._run.rail_now_z, self._run.time)
        return self._static_state

    def _current_outputs(self) -> VehicleOutputs:
        if self._outputs is None and self._values is not None:
            # after a whole step: the plan's outputs, as arrays
            n = self._wheelset_count
            values = np.array(self._values[2 * self._ndof:])
            self._outputs = VehicleOutputs(values[:n], values[n:2 * n], values[2 * n:])
        if self._outputs is None:
            state = self._current_state()
            try:
                self._outputs = evaluate(self.model(), state, self._run.rail_now_z,
                                         self._wheel_drop(self._run.time))
            except VehicleStepError:
                # Non-finite rail inputs: report NaN outputs rather than failing fmi2GetReal.
                nan = np.full(self._wheelset_count, math.nan)
                self._outputs = VehicleOutputs(nan, nan, np.full(state.positions.size, math.nan))
        return self._outputs

    def _value_list(self) -> list[float]:
        """The outputs at the current time as Python floats (cached until the state changes):
        [q, q', contact force, compression, q'']."""
        values = self._values
        if values is None:
            state = self._current_state()
            out = self._current_outputs()
            values = [*state.positions.tolist(), *state.velocities.tolist(),
                      *out.contact_force.tolist(), *out.compression.tolist(),
                      *out.accelerations.tolist()]
            self._values = values
        return values

    def contact_position(self, index: int) -> float:
        """x of wheel ``index`` (0-based) at the current time (m)."""
        run = self._run
        travelled = run.speed * (run.time - run.start_time)
        return run.first_wheel_position + travelled - self._variant.wheel_lag(
            self._run.parameter_values, index)

    def _contact_positions(self) -> list[float]:
        """x of every wheel at the current time (m): :meth:`contact_position` of each (the same
        operations), the group source of the ``contact[i].x`` getters. The wheel lags are kept
        with the parameter dictionary they were computed from (changed in place only by
        ``_set_parameter``, which forgets them)."""
        run = self._run
        lags = self._lags
        if lags is None or lags[0] is not run.parameter_values:
            values = run.parameter_values
            lags = self._lags = (values, [self._variant.wheel_lag(values, index)
                                          for index in range(self._wheelset_count)])
        start = run.first_wheel_position + run.speed * (run.time - run.start_time)
        positions = []
        for lag in lags[1]:  # a loop: cheaper than a comprehension in Python 3.11
            positions.append(start - lag)
        return positions

    def _jacobian_values(self) -> list[float]:
        """The step-Jacobian outputs, the group source of the ``jacobian.*`` getters."""
        return self._step_jacobian.values()

    @property
    def _ndof(self) -> int:
        """Number of degrees of freedom (fixed by the variant and the wheel count)."""
        if self._ndof_cache is None:
            self._ndof_cache = self.model().dof_count
        return self._ndof_cache

    # ------------------------------------------------------------------------------ modes
    def setup_experiment(self, start_time: float) -> None:
        self._run.start_time = float(start_time)
        self._run.time = float(start_time)

    def exit_initialisation(self) -> str | None:
        """Fix the static equilibrium on the current rail positions as the initial state.

        Returns None, or the reason why the parameters or rail inputs admit no initial state
        (the FMU then stays uninitialised and discards every step with that reason).
        """
        try:
            self.model()
            if self._compiled:  # load (or compile) the optional kernels now, not at a step
                if self.whole_step:
                    compiled_vehicle_kernels()
                else:
                    compiled_rk4()
            state = self._static_on(self._run.rail_now_z, self._run.start_time)
        except ValueError as error:  # includes VehicleStepError and ParameterError
            self._init_failure = f"initialisation failed: {error}"
            return self._init_failure
        self._init_failure = None
        self._run.state = _frozen_state(state)
        self._run.time = self._run.start_time
        self._run.initialised = True
        self._run.rail_from_first_step = not self._run.rail_set
        self._invalidate()
        return None

    def do_step(self, current_time: float, step_size: float) -> str | None:
        """Advance one communication step; return None on success or the reason of a discard.

        On a discard nothing changes: the FMU stays at ``current_time`` with its state there.
        """
        run = self._run
        if not run.initialised:
            return self._init_failure or "doStep called before the end of initialisation"
        tolerance = TIME_TOLERANCE * max(1.0, abs(run.time))
        if not (math.isfinite(current_time) and abs(current_time - run.time) <= tolerance):
            return (
                f"doStep at communication point {current_time!r} s but the FMU is at "
                f"{run.time!r} s (restore a state or step from the FMU's time)"
            )
        setup = self._setup or self._prepare_steps()
        plan = setup.plan
        if plan is None or not self.whole_step:
            return self._reference_step(current_time, step_size)
        if run.rail_from_first_step:
            first = self._first_step_runtime(run, current_time)
            if isinstance(first, str):
                return first
            run = first  # kept only if the step completes (a discard changes nothing)
        try:
            substeps = plan.substeps(step_size)
        except VehicleStepError as error:
            return f"step from t = {current_time!r} s over {step_size!r} s not completed: {error}"
        drops = None if setup.defects is None else self._stage_drops(
            setup.defects, current_time, step_size, substeps)
        state = run.state
        assert state is not None
        start_z, start_vz = run.rail_now_z, run.rail_now_vz
        end_z, end_vz = run.rail_z.copy(), run.rail_vz.copy()  # the setters change rail_z
        result = plan.step(state.positions, state.velocities, start_z, start_vz, end_z, end_vz,
                           step_size, substeps, drops)
        if result is None:  # not completed: the reference gives the reason (module docstring)
            return self._reference_step(current_time, step_size)
        positions, velocities, values = result
        jacobian = (plan, state, start_z, start_vz, end_z, end_vz, step_size, substeps, drops,
                    current_time)
        self._step_jacobian.record_lazy(lambda: self._jacobian_of(*jacobian))
        self._run = run
        run.state = VehicleState(positions, velocities)  # read-only arrays (plan.step)
        run.time = current_time + step_size
        run.rail_now_z, run.rail_now_vz = end_z, end_vz
        self._outputs = None
        self._values = values
        self._static_state = None
        return None

    def _prepare_steps(self) -> _StepSetup:
        """The plan and active defects of the current parameters (cached in ``_setup``)."""
        model = self.model()
        defects = self.wheel_defects()
        self._setup = _StepSetup(plan_for(model, compiled=self._compiled),
                                 defects if defects.active else None, self._parameter_key())
        return self._setup

    def _stage_drops(self, defects: WheelDefects, current_time: float, step_size: float,
                     substeps: int) -> np.ndarray:
        """Tread drop of each wheel at the step's RK4 stage times, (2 substeps + 1, n): the
        values ``_step_profile`` gives the reference at the same fractions."""
        profile = self._step_profile(current_time, step_size)
        assert profile is not None  # defects are active
        return np.array([profile(fraction) for fraction in stage_fractions(substeps)])

    def _jacobian_of(self, plan: StepPlan, state: VehicleState, start_z: np.ndarray,
                     start_vz: np.ndarray, end_z: np.ndarray, end_vz: np.ndarray,
                     step_size: float, substeps: int, drops: np.ndarray | None,
                     current_time: float) -> tuple[np.ndarray, np.ndarray]:
        """The step Jacobian of a whole step: the compiled tangent-linear, or without numba
        the numpy one of railcosim_fmus.vehicle.jacobian (the same derivative)."""
        matrices = plan.tangent(state.positions, state.velocities, start_z, start_vz, end_z,
                                end_vz, step_size, substeps, drops)
        if matrices is None:
            matrices = step_jacobian(plan.model, state,
                                     RailMotion(start_z, start_vz, end_z, end_vz), step_size,
                                     self._step_profile(current_time, step_size))
        return matrices

    def _first_step_runtime(self, run: _Runtime, current_time: float) -> _Runtime | str:
        """The runtime to take the first step from when no rail input came before
        fmi2ExitInitializationMode (a host that knows nothing of the initialisation sweeps):
        the statics on the first rail inputs, held over the first step, instead of dropping
        the wheels onto them; a copy (kept only if the step completes), or the reason."""
        if not (np.all(np.isfinite(run.rail_z)) and np.all(np.isfinite(run.rail_vz))):
            return f"step from t = {current_time!r} s not completed: rail inputs not finite"
        first = run.copy()
        first.rail_now_z = run.rail_z.copy()
        first.rail_now_vz = np.zeros_like(run.rail_vz)
        first.rail_vz = np.zeros_like(run.rail_vz)
        try:
            first.state = _frozen_state(self._static_on(first.rail_now_z, current_time))
        except ValueError as error:
            return f"step from t = {current_time!r} s not completed: {error}"
        first.rail_from_first_step = False
        return first

    def _reference_step(self, current_time: float, step_size: float) -> str | None:
        """The previous path of :meth:`do_step` (its checks done): ``model.reference_step``
        on a ``RailMotion`` (numpy, or the RK4 kernel of ``kernels.compiled_rk4``), the
        Jacobian from railcosim_fmus.vehicle.jacobian; also the path of contact laws without
        a plan and of steps the plan cannot complete (which give their reason here)."""
        run = self._run
        assert run.state is not None
        if run.rail_from_first_step:
            first = self._first_step_runtime(run, current_time)
            if isinstance(first, str):
                return first
            run = first  # kept only if the step completes (a discard changes nothing)
        assert run.state is not None  # as asserted above (the first-step branch rebinds run)
        try:
            rail = RailMotion(run.rail_now_z, run.rail_now_vz, run.rail_z, run.rail_vz)
            new_state, outputs = reference_step(self.model(), run.state, rail, step_size,
                                                self._step_profile(current_time, step_size),
                                                use_compiled=self._compiled)
        except VehicleStepError as error:
            return f"step from t = {current_time!r} s over {step_size!r} s not completed: {error}"
        self._step_jacobian.record(self.model(), run.state, rail, step_size,
                                   self._step_profile(current_time, step_size))
        self._run = run
        run.state = _frozen_state(new_state)
        run.time = current_time + step_size
        run.rail_now_z = run.rail_z.copy()
        run.rail_now_vz = run.rail_vz.copy()
        self._outputs = outputs
        self._values = None
        self._static_state = None
        return None

    def _step_profile(self, current_time: float, step_size: float
                      ) -> Callable[[float], np.ndarray] | None:
        """Tread drop as a function of the fraction of the step (None for round wheels)."""
        defects = self.wheel_defects()
        if not defects.active:
            return None
        speed = self._run.speed
        travelled = speed * (current_time - self._run.start_time)
        return lambda fraction: defects.drop(travelled + speed * step_size * fraction)

    # ---------------------------------------------------------------------- FMU snapshots
    def snapshot(self) -> dict[str, Any]:
        """Independent copy of the complete mutable state (for fmi2GetFMUstate), with the
        output floats and the step setup of that state (both never modified, so shared)."""
        run = self._run.copy() if self._share else copy.deepcopy(self._run)
        if self._values is None and self._outputs is not None:
            self._value_list()  # the outputs of a reference step, as the restore will read
        return {"runtime": run, "step_jacobian": self._step_jacobian.snapshot(),
                "values": self._values, "setup": self._setup}

    def restore(self, snapshot: dict[str, Any]) -> None:
        """Restore a snapshot, copying it again so it can be restored any number of times.
        The outputs are those read before the snapshot (not recomputed by another path)."""
        saved = snapshot["runtime"]
        self._run = saved.copy() if self._share else copy.deepcopy(saved)
        if not self._share and self._run.state is not None:
            _frozen_state(self._run.state)  # a deep copy is writable: the kernels' state type
        self._invalidate()
        self._values = snapshot.get("values")
        setup = snapshot.get("setup")
        if setup is None and self._setup is not None and \
                self._setup.key == self._parameter_key():
            setup = self._setup  # a snapshot from before the first step, same parameters
        self._setup = setup
        self._step_jacobian.restore(snapshot.get("step_jacobian"))

    # ------------------------------------------------------------------ step Jacobian
    def step_jacobian_declaration(self) -> tuple[list[tuple[str, str, str]], list[str]]:
        """What the FMU declares in its StepJacobian vendor annotation (docs/orchestrator.md,
        "Interface Jacobian"): (output, input, variable holding the derivative) triples and
        the outputs that depend on no input (the wheel positions)."""
        n = self._wheelset_count
        derivatives = [(f"contact[{i + 1}].force", f"contact[{j + 1}].{quantity}",
                        f"jacobian.force_{quantity}[{i + 1},{j + 1}]")
                       for quantity in ("rail_z", "rail_vz") for i in range(n) for j in range(n)]
        return derivatives, [f"contact[{i + 1}].x" for i in range(n)]

    # -------------------------------------------------------------------------- variables
    def variables(self) -> list[tuple[VariableSpec, Callable[[], float], Callable | None]]:
        """All FMU variables with their getter and setter (None for outputs)."""
        n = self._wheelset_count
        table: list[tuple[VariableSpec, Callable[[], float], Callable | None]] = []
        # the outputs read every step are grouped getters (spec.grouped): the adapter calls
        # each source once per fmi2GetReal; indices into _value_list's [q, q', F, delta, q'']
        values, ndof = self._value_list, self._ndof

        # getter: Callable[..., float] because mypy cannot infer the lambdas below, which bind
        # loop values as default arguments, against Callable[[], float]
        def add(spec: VariableSpec, getter: Callable[..., float], setter: Callable | None) -> None:
            table.append((spec, getter, setter))

        add(
            VariableSpec(
                "wheelset_count", "local", "constant", None,
                "Number of wheels on the modelled rail (fixed when the FMU is built)", "Integer",
            ),
            lambda: n,
            None,
        )
        add(
            VariableSpec("speed", "parameter", "fixed", "m/s", "Constant train speed"),
            lambda: self._run.speed,
            self._set_speed,
        )
        add(
            VariableSpec(
                "first_wheel_position", "parameter", "fixed", "m",
                "Position x of the leading wheel (contact[1]) at the start time",
            ),
            lambda: self._run.first_wheel_position,
            self._set_first_wheel_position,
        )
        for name, (unit, description) in self._variant.parameter_table.items():
            if name not in self._run.parameter_values:
                continue
            add(
                VariableSpec(name, "parameter", "fixed", unit, description),
                lambda name=name: self._run.parameter_values[name],
                lambda value, name=name: self._set_parameter(name, value),
            )
        for spec, value_of in self._variant.calculated_parameters():
            add(spec, lambda value_of=value_of: value_of(self.parameters()), None)
        add(
            VariableSpec(
                "max_internal_substep", "calculatedParameter", "fixed", "s",
                "Largest internal RK4 substep; a step H uses ceil(H/this) equal substeps",
            ),
            lambda: self.model().max_substep,
            None,
        )
        for i in range(n):
            for tread_name, (kind, tread_unit, _, text) in _WHEEL_PARAMETERS.items():
                full = f"wheel[{i + 1}].{tread_name}"
                add(
                    VariableSpec(full, "parameter", "fixed", tread_unit,
                                 f"{text} (wheel {i + 1})", kind),
                    lambda full=full: self._run.wheel_values[full],
                    lambda value, full=full: self._set_wheel_parameter(full, value),
                )
        for i in range(n):
            c = f"contact[{i + 1}]"
            add(
                VariableSpec(
                    f"{c}.rail_z", "input", "continuous", "m",
                    f"Rail surface z under wheel {i + 1} at the end of the coming step "
                    "(irregularity included, downward positive)",
                ),
                lambda i=i: float(self._run.rail_z[i]),
                functools.partial(self._set_rail_z, i),
            )
            add(
                VariableSpec(
                    f"{c}.rail_vz", "input", "continuous", "m/s",
                    f"Rail surface velocity under wheel {i + 1} at the end of the coming "
                    "step (cubic Hermite rail motion within the step)",
                ),
                lambda i=i: float(self._run.rail_vz[i]),
                functools.partial(self._set_rail_vz, i),
            )
        for i in range(n):
            c = f"contact[{i + 1}]"
            add(
                VariableSpec(
                    f"{c}.x", "output", "continuous", "m",
                    f"Longitudinal position of wheel {i + 1} on the track",
                ),
                grouped(self._contact_positions, i),
                None,
            )
            add(
                VariableSpec(
                    f"{c}.force", "output", "continuous", "N",
                    f"Wheel-rail contact force of wheel {i + 1}, positive in compression",
                ),
                grouped(values, 2 * ndof + i),
                None,
            )
            add(
                VariableSpec(
                    f"{c}.compression", "output", "continuous", "m",
                    f"Hertz compression wheel z - rail z of wheel {i + 1} (negative: no contact)",
                ),
                grouped(values, 2 * ndof + n + i),
                None,
            )
        for which, (quantity, unit) in enumerate((("rail_z", "N/m"), ("rail_vz", "N.s/m"))):
            for i in range(n):
                for j in range(n):
                    add(
                        VariableSpec(
                            f"jacobian.force_{quantity}[{i + 1},{j + 1}]", "output",
                            "continuous", unit,
                            f"d contact[{i + 1}].force / d contact[{j + 1}].{quantity} over "
                            "the last step (end-of-step values, the state at its start "
                            "fixed; fmus/vehicle/jacobian.py); 0 before the first step",
                        ),
                        grouped(self._jacobian_values, (which * n + i) * n + j),
                        None,
                    )
        wheel_dofs = [int(dof) for dof in self.model().wheel_index]
        acceleration = 2 * ndof + 2 * n  # offsets of q, q', q'' in _value_list: 0, ndof, this
        for i in range(n):
            w = f"wheel[{i + 1}]"
            dof = wheel_dofs[i]
            for suffix, unit, kind, offset in (
                ("z", "m", "displacement", 0),
                ("vz", "m/s", "velocity", ndof),
                ("az", "m/s2", "acceleration", acceleration),
            ):
                add(
                    VariableSpec(
                        f"{w}.{suffix}", "output", "continuous", unit,
                        f"Vertical {kind} of unsprung mass {i + 1} (downward positive)",
                    ),
                    grouped(values, offset + dof),
                    None,
                )
        for body in self._variant.bodies():
            noun, bounce = body.noun, body.bounce_dof
            outputs = [
                ("z", "m", f"Vertical displacement of the {noun} centre (downward positive)",
                 bounce, 0),
                ("vz", "m/s", f"Vertical velocity of the {noun} centre", bounce, ndof),
                ("az", "m/s2", f"Vertical acceleration of the {noun} centre", bounce,
                 acceleration),
            ]
            if body.pitch_dof is not None:
                pitch, capital = body.pitch_dof, noun[:1].upper() + noun[1:]
                outputs += [
                    ("pitch", "rad",
                     f"{capital} pitch angle, positive when the leading end moves down",
                     pitch, 0),
                    ("pitch_rate", "rad/s", f"{capital} pitch rate", pitch, ndof),
                    ("pitch_acceleration", "rad/s2", f"{capital} pitch acceleration", pitch,
                     acceleration),
                ]
            for suffix, unit, description, dof, offset in outputs:
                add(
                    VariableSpec(f"{body.prefix}.{suffix}", "output", "continuous", unit,
                                 description),
                    grouped(values, offset + dof),
                    None,
                )
        return table
