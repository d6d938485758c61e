"""FMI 2.0 glue of the project's pythonfmu scripts (both FMUs run this code).

A project FMU script is a pythonfmu slave class that builds an FMI-free *core* and hands it to
:func:`attach`; :func:`fmi_callbacks` installs every FMI callback of this module on the class::

    @adapter.fmi_callbacks
    class RailcosimTrack(Fmi2Slave):   # literal: pythonfmu's C layer finds the class by this line
        do_step = adapter.do_step      # abstract in Fmi2Slave, so named in the class body

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            adapter.attach(self, TrackFmuCore(...))

The core provides ``variables()`` (``(VariableSpec, getter, setter or None)`` triples),
``setup_experiment(t0)``, ``exit_initialisation() -> reason | None``,
``do_step(t, h) -> reason | None``, ``snapshot()`` and ``restore(snapshot)``. A getter made
with :func:`railcosim_fmus.fmi_adapter.spec.grouped` (attributes ``group_source``,
``group_index``) is read by group: an fmi2Get call of a list of value references calls each
distinct source once and indexes it (same value as the getter; a failing source gives each of
its variables the fallback and its own logged message, as their getters would).

Per call (pythonfmu 0.7's C layer looks each callback up by name, ``PyObject_CallMethod``,
then converts a list of Python ints in, a list of Python floats out): the class's callbacks
are this module's plain functions; the checked plan of a value-reference list is found by
list equality among the plans of that type and length; values of exactly the FMI type skip
the conversion call.

FMI 2.0 state machine (standard, section 4.2.4), tracked here once for both FMUs:
instantiated -> (fmi2SetupExperiment) -> fmi2EnterInitializationMode -> initialization mode ->
fmi2ExitInitializationMode -> stepping -> fmi2Terminate -> terminated. A call outside it is
refused with a logged reason (category logStatusError) and changes nothing: a second
fmi2SetupExperiment or fmi2EnterInitializationMode after initialisation, fmi2DoStep before
initialisation or after fmi2Terminate, a set of a variable its causality and variability do not
allow in the current state (fixed parameters only before fmi2ExitInitializationMode, inputs and
tunable parameters also while stepping, nothing after fmi2Terminate; outputs, calculated
parameters and constants never). fmi2Get* is answered in every state (it changes nothing).
fmi2Reset is pythonfmu's: it creates the Python slave anew, so the machine starts again at
instantiated with default values.

A set or get with an unknown value reference or through the setter/getter of another type
(fmi2SetReal on an Integer variable, as masters that set every start value with fmi2SetReal
do) is refused the same way, element by element; the valid elements of the call are applied.
Non-finite Real parameter values are refused; non-finite inputs are accepted and the next
fmi2DoStep returns fmi2Discard naming them (the state stays where it was), so a master sees
them. After any refusal the instance stays usable.

What status the host sees (measured with pythonfmu 0.7.0 and fmpy's FMU2Slave): pythonfmu's C
layer returns fmi2OK from every set, get, setup and mode call whatever the Python method
returns, and fmi2Fatal (instance dead) if it raises; it has no path to fmi2Error. This module
therefore refuses by logging with status fmi2Error (and only for a refusal or a failure: the
adapter's version line is logged with status fmi2OK), and the linux64 status shim that
``railcosim.build.fmubuild`` puts in front of pythonfmu's library
(``railcosim/build/shim/fmi2_status_shim.c``) returns fmi2Error for a call during which such a
message was logged. On linux64 the refusals above are fmi2Error with the reason logged; with
pythonfmu's binary alone (win64, or an FMU built with ``status_shim=False``) they are fmi2OK
with the same message. fmi2DoStep returns fmi2Discard (``do_step`` returning False;
pythonfmu's fmi2Terminated flag then stays true, which a master must ignore for these FMUs),
with the reason logged with status fmi2Discard so that the shim leaves it a discard. No
exception ever leaves a callback of this module.

fmi2GetFMUstate saves the mode with the core's snapshot, fmi2SetFMUstate restores both (a state
saved while stepping can be restored after fmi2Terminate and stepping goes on); restoring
something that is not a state of this FMU is refused and changes nothing.

Versioning: ``railcosim.build.fmubuild`` packs this package under
``railcosim_fmus.fmi_adapter_<fingerprint>`` (a hash of its source) and points the packed imports
there, so two FMUs built from different versions of the glue each run their own in one process;
the first FMI call of an instance logs the module name (through per-instance stand-ins that
:func:`attach` installs and the first call removes).
"""

from __future__ import annotations

import math
import operator
import sys
from collections.abc import Callable
from enum import Enum
from typing import Any

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from .spec import VariableSpec

ADAPTER_NAME = __name__.rpartition(".")[0]
"""Module name of this adapter copy: ``railcosim_fmus.fmi_adapter`` in the source tree,
``railcosim_fmus.fmi_adapter_<fingerprint>`` inside a built FMU."""


class Mode(Enum):
    """States of the FMI 2.0 co-simulation state machine that the adapter distinguishes."""

    INSTANTIATED = "instantiated"
    INITIALIZATION = "initialization mode"
    STEPPING = "stepping (slave initialised)"
    TERMINATED = "terminated"


_TYPES: dict[str, type] = {"Real": Real, "Integer": Integer, "Boolean": Boolean,
                           "String": String}
_NOT_READABLE: dict[str, Any] = {"Real": math.nan, "Integer": 0, "Boolean": False,
                                 "String": ""}
_CONVERT: dict[str, Callable[[Any], Any]] = {"Real": float, "Integer": int, "Boolean": bool,
                                              "String": str}


class _State:
    """What fmi2GetFMUstate hands out: the mode and the core's snapshot (never changed; a
    slotted class, not a frozen dataclass: the master saves a state every step)."""

    __slots__ = ("adapter", "mode", "core")

    def __init__(self, adapter: str, mode: Mode, core: Any) -> None:
        self.adapter = adapter
        self.mode = mode
        self.core = core


class _Glue:
    """Per-instance adapter data kept on the slave as ``slave.fmi``."""

    def __init__(self, slave: Fmi2Slave, core: Any) -> None:
        self.slave = slave
        self.core = core
        self.mode = Mode.INSTANTIATED
        self.init_failure: str | None = None
        self.types: dict[int, str] = {}
        self.announced = False
        # the core's own getters and setters by value reference (with the variable's name),
        # and per type, list length and value-reference list the checked plan of the
        # vectorised path (_checked)
        self.getters: dict[int, tuple[str, Callable[[], Any]]] = {}
        self.setters: dict[int, tuple[str, Callable[[Any], None]]] = {}
        self.readers: dict[str, dict[int, list[tuple[list[Any], Any]]]] = {}
        self.writers: dict[str, dict[int, list[tuple[list[Any], Any]]]] = {}

    def log(self, message: str, status: Fmi2Status) -> None:
        # The FMI logger takes a printf-style format string: escape '%' in our text.
        self.slave.log(message.replace("%", "%%"), status)

    def error(self, message: str) -> None:
        self.log(message, Fmi2Status.error)

    def info(self, message: str) -> None:
        self.log(message, Fmi2Status.ok)


def attach(slave: Fmi2Slave, core: Any) -> None:
    """Register the core's variables on ``slave`` behind guarded getters and setters."""
    glue = _Glue(slave, core)
    slave.fmi = glue
    slave.core = core
    # Read by railcosim.build.fmubuild to write units into modelDescription.xml.
    slave.variable_units = {}
    for spec, getter, setter in core.variables():
        variable = _TYPES[spec.type](
            spec.name,
            causality=Fmi2Causality[spec.causality],
            variability=Fmi2Variability[spec.variability],
            description=spec.description,
            getter=_guarded_getter(glue, spec, getter),
            setter=None if setter is None else _guarded_setter(glue, spec.name, setter),
        )
        slave.register_variable(variable)
        glue.types[variable.value_reference] = spec.type
        glue.getters[variable.value_reference] = (spec.name, getter)
        if setter is not None and spec.causality == "input":
            glue.setters[variable.value_reference] = (spec.name, setter)
        if spec.unit is not None:
            slave.variable_units[spec.name] = spec.unit
    for name in _CALLBACK_NAMES:
        setattr(slave, name, _Announcing(slave, name))


class _Announcing:
    """The instance's ``name`` callback until its first FMI call: it logs which adapter copy
    runs, once per Python slave, and removes every such instance attribute, so that later
    calls find the class's callbacks directly (pythonfmu's C layer looks the method up by
    name at every call: ``PyObject_CallMethod``).

    Logged from inside the first FMI call rather than at instantiation: pythonfmu 0.7 passes a
    message on only at the end of a call, and one still queued at fmi2FreeInstance (right after
    fmi2Instantiate or fmi2Reset) is passed to a logger already deleted, which crashes the
    process (docs/hosts.md, "Known pythonfmu 0.7 limitations").
    """

    __slots__ = ("slave", "name")

    def __init__(self, slave: Fmi2Slave, name: str) -> None:
        self.slave = slave
        self.name = name

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        slave = self.slave
        instance = vars(slave)
        for name in _CALLBACK_NAMES:
            if type(instance.get(name)) is _Announcing:
                del instance[name]
        glue: _Glue = slave.fmi
        if not glue.announced:
            glue.announced = True
            glue.info(f"railcosim FMI adapter {ADAPTER_NAME}")
        return getattr(slave, self.name)(*args, **kwargs)


def _read_failed(name: str, fallback: Any, error: Exception) -> str:
    return f"reading {name} failed, {fallback!r} returned: {error}"


def _set_failed(name: str, value: Any, error: Exception) -> str:
    return f"setting {name} = {value!r} ignored: {error}"


def _guarded_getter(glue: _Glue, spec: VariableSpec, getter: Callable[[], Any]):
    fallback = _NOT_READABLE[spec.type]

    def get() -> Any:
        try:
            return getter()
        except Exception as error:  # never raise into pythonfmu (fmi2Fatal)
            glue.error(_read_failed(spec.name, fallback, error))
            return fallback

    return get


def _guarded_setter(glue: _Glue, name: str, setter: Callable[[Any], None]):
    def set_value(value: Any) -> None:
        try:
            setter(value)
        except Exception as error:  # never raise into pythonfmu (fmi2Fatal)
            glue.error(_set_failed(name, value, error))

    return set_value


def _set_refusal(glue: _Glue, variable: Any, value: Any) -> str | None:
    """None if ``variable`` may be set to ``value`` now, else why not (FMI 2.0 4.2.4)."""
    causality, variability = variable.causality, variable.variability
    if variable.setter is None or causality not in (Fmi2Causality.parameter,
                                                    Fmi2Causality.input):
        return f"{variable.name} has causality {causality.name}: it cannot be set"
    if glue.mode is Mode.TERMINATED:
        return "no variable can be set after fmi2Terminate"
    if glue.mode is Mode.STEPPING and causality is Fmi2Causality.parameter and \
            variability is not Fmi2Variability.tunable:
        return (f"{variable.name} is a {variability.name} parameter: it cannot change after "
                "fmi2ExitInitializationMode")
    if causality is Fmi2Causality.parameter and glue.types[variable.value_reference] == "Real" \
            and not math.isfinite(value):
        return f"{variable.name} = {value!r}: a parameter must be finite"
    return None


_CACHE_LIMIT = 64
"""Most value-reference lists per instance and direction that the vectorised path keeps
checked plans for (a host that calls with ever new lists takes the per-variable path)."""

_EXACT: dict[str, type] = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
"""The type that ``_CONVERT[kind]`` returns unchanged (in value and type): a value of exactly
this type skips the conversion call."""
_EXACT_SET: dict[str, set[type]] = {kind: {exact} for kind, exact in _EXACT.items()}


_PENDING = object()
"""A group source not called yet in this fmi2Get call."""


class _Failure:
    """A group source's exception, kept for the variables read from it in the same call."""

    __slots__ = ("error",)

    def __init__(self, error: Exception) -> None:
        self.error = error


def _checked(cache: dict, kind: str, vrs: Any, build: Callable[[_Glue, str, list[Any]], Any],
             glue: _Glue) -> Any:
    """The cached plan of the value references `vrs` (a list, as pythonfmu passes them) for
    the vectorised path, or None if one of them needs the per-variable path's checks
    (unknown, of another type, not an input: the path that words the error). The plans are
    kept per type and list length and found by list equality (no key built per call)."""
    if type(vrs) is not list:
        return None
    by_length = cache.get(kind)
    try:
        if by_length is not None:
            known = by_length.get(len(vrs))
            if known is not None:
                for references, plan in known:
                    if references == vrs:
                        return plan
        plan = build(glue, kind, vrs)
    except Exception:  # an unhashable or uncomparable value reference: checked one by one
        return None
    if sum(len(known) for lengths in cache.values() for known in lengths.values()) < \
            _CACHE_LIMIT:
        cache.setdefault(kind, {}).setdefault(len(vrs), []).append((list(vrs), plan))
    return plan


def _writer_plan(glue: _Glue, kind: str, vrs: list[Any]) -> tuple[Any, ...] | None:
    """(value reference, name, setter) of each element if all are inputs of this type."""
    entries = []
    for vr in vrs:
        found = glue.setters.get(vr) if (
            glue.types.get(vr) == kind and vr in glue.slave.vars) else None
        if found is None:
            return None
        entries.append((vr, *found))
    return tuple(entries)


def _reader_plan(glue: _Glue, kind: str, vrs: list[Any]) -> tuple[Any, ...] | None:
    """The entries (value reference, name, getter, group slot or -1, group index) of each
    element if all are variables of this type, the distinct group sources the slots number
    (grouped getters, :func:`railcosim_fmus.fmi_adapter.spec.grouped`) and, if every
    element is grouped, its (slot, index) pairs (else None)."""
    entries = []
    slots: dict[Any, int] = {}
    for vr in vrs:
        found = glue.getters.get(vr) if (
            glue.types.get(vr) == kind and vr in glue.slave.vars) else None
        if found is None:
            return None
        name, getter = found
        source = getattr(getter, "group_source", None)
        given: Any = getattr(getter, "group_index", None)
        slot = -1
        if source is not None:
            try:  # an integer index (numpy's too) and a hashable source, else read it alone
                index = operator.index(given)
                slot = slots.setdefault(source, len(slots))
            except TypeError:
                slot = -1
        entries.append((vr, name, getter, slot, index if slot >= 0 else 0))
    picks = None if any(entry[3] < 0 for entry in entries) else tuple(
        (entry[3], entry[4]) for entry in entries)
    return tuple(entries), tuple(slots), picks


def _set(slave: Fmi2Slave, kind: str, function: str, vrs: Any, values: Any) -> None:
    glue: _Glue = slave.fmi
    if glue.mode is not Mode.TERMINATED and type(values) is list:
        # inputs of this type only, checked once per list: no refusal applies before
        # fmi2Terminate (FMI 2.0 4.2.4), so the values go straight to the core's setters
        entries = _checked(glue.writers, kind, vrs, _writer_plan, glue)
        if entries is not None and len(entries) == len(values):
            convert, exact = _CONVERT[kind], _EXACT[kind]
            for (vr, name, setter), value in zip(entries, values):  # noqa: B905 - same lengths
                try:
                    if type(value) is not exact:
                        value = convert(value)
                    try:
                        setter(value)
                    except Exception as error:  # never raise into pythonfmu (fmi2Fatal)
                        glue.error(_set_failed(name, value, error))
                except Exception as error:  # never raise into pythonfmu
                    glue.error(f"{function}: value reference {vr!r} = {value!r} ignored: "
                               f"{error}")
            return
    try:
        pairs = list(zip(vrs, values, strict=True))
    except Exception as error:  # never raise into pythonfmu
        glue.error(f"{function}: unreadable arguments ignored: {error}")
        return
    for vr, value in pairs:
        try:
            variable = slave.vars.get(vr)
            if variable is None:
                glue.error(f"{function}: value reference {vr!r} ignored: no such variable "
                           f"(0..{len(slave.vars) - 1})")
                continue
            actual = glue.types[vr]
            if actual != kind:
                glue.error(f"{function}: {variable.name} (value reference {vr}) is of type "
                           f"{actual}: set it with fmi2Set{actual}; value {value!r} ignored")
                continue
            value = _CONVERT[kind](value)
            reason = _set_refusal(glue, variable, value)
            if reason is not None:
                glue.error(f"{function}: {reason} ({glue.mode.value}); value {value!r} ignored")
                continue
            variable.setter(value)
        except Exception as error:  # never raise into pythonfmu
            glue.error(f"{function}: value reference {vr!r} = {value!r} ignored: {error}")


def _read(glue: _Glue, kind: str, function: str, plan: tuple[Any, ...]) -> list[Any]:
    """The values of a checked plan (:func:`_reader_plan`): each group source called once,
    when its first variable is read; each variable's value, fallback and message as its own
    getter would give them."""
    entries, sources, picks = plan
    groups: list[Any]
    if picks is not None:
        # every element grouped: the sources in order, then one comprehension; any failure
        # (a source's exception, an index, a value to convert) takes the loop below, which
        # reads the same groups again element by element and words the messages
        groups = []
        for source in sources:
            try:
                groups.append(source())
            except Exception as error:  # each of its variables logs it below
                groups.append(_Failure(error))
        result = []
        try:
            for slot, index in picks:  # (a loop: cheaper than a comprehension in 3.11)
                result.append(groups[slot][index])
        except Exception:  # noqa: S110 - the loop below words it per variable
            pass
        else:
            if set(map(type, result)) <= _EXACT_SET[kind]:
                return result
    else:
        groups = [_PENDING] * len(sources)
    fallback = _NOT_READABLE[kind]
    convert, exact = _CONVERT[kind], _EXACT[kind]
    result = []
    for vr, name, getter, slot, index in entries:
        try:
            if slot < 0:
                try:
                    value = getter()
                except Exception as error:  # never raise into pythonfmu (fmi2Fatal)
                    glue.error(_read_failed(name, fallback, error))
                    value = fallback
            else:
                group = groups[slot]
                if group is _PENDING:
                    try:
                        group = sources[slot]()
                    except Exception as error:  # each of its variables logs it below
                        group = _Failure(error)
                    groups[slot] = group
                if type(group) is _Failure:
                    glue.error(_read_failed(name, fallback, group.error))
                    value = fallback
                else:
                    try:
                        value = group[index]
                    except Exception as error:  # never raise into pythonfmu (fmi2Fatal)
                        glue.error(_read_failed(name, fallback, error))
                        value = fallback
            result.append(value if type(value) is exact else convert(value))
        except Exception as error:  # never raise into pythonfmu
            glue.error(f"{function}: value reference {vr!r} unreadable, {fallback!r} "
                       f"returned: {error}")
            result.append(fallback)
    return result


def _get(slave: Fmi2Slave, kind: str, function: str, vrs: Any) -> list[Any]:
    glue: _Glue = slave.fmi
    # variables of this type only, checked once per list: the core's getters directly
    plan = _checked(glue.readers, kind, vrs, _reader_plan, glue)
    if plan is not None:
        return _read(glue, kind, function, plan)
    fallback = _NOT_READABLE[kind]
    result: list[Any] = []
    try:
        references = list(vrs)
    except Exception as error:  # never raise into pythonfmu
        glue.error(f"{function}: unreadable value references: {error}")
        return result
    for vr in references:
        try:
            variable = slave.vars.get(vr)
            if variable is None:
                glue.error(f"{function}: value reference {vr!r}: no such variable "
                           f"(0..{len(slave.vars) - 1}); {fallback!r} returned")
            elif glue.types[vr] != kind:
                glue.error(f"{function}: {variable.name} (value reference {vr}) is of type "
                           f"{glue.types[vr]}: read it with fmi2Get{glue.types[vr]}; "
                           f"{fallback!r} returned")
            else:
                result.append(_CONVERT[kind](variable.getter()))
                continue
        except Exception as error:  # never raise into pythonfmu
            glue.error(f"{function}: value reference {vr!r} unreadable, {fallback!r} "
                       f"returned: {error}")
        result.append(fallback)
    return result


def set_real(self: Fmi2Slave, vrs: Any, values: Any) -> None:
    _set(self, "Real", "fmi2SetReal", vrs, values)


def set_integer(self: Fmi2Slave, vrs: Any, values: Any) -> None:
    _set(self, "Integer", "fmi2SetInteger", vrs, values)


def set_boolean(self: Fmi2Slave, vrs: Any, values: Any) -> None:
    _set(self, "Boolean", "fmi2SetBoolean", vrs, values)


def set_string(self: Fmi2Slave, vrs: Any, values: Any) -> None:
    _set(self, "String", "fmi2SetString", vrs, values)


def get_real(self: Fmi2Slave, vrs: Any) -> list[float]:
    return _get(self, "Real", "fmi2GetReal", vrs)


def get_integer(self: Fmi2Slave, vrs: Any) -> list[int]:
    return _get(self, "Integer", "fmi2GetInteger", vrs)


def get_boolean(self: Fmi2Slave, vrs: Any) -> list[bool]:
    return _get(self, "Boolean", "fmi2GetBoolean", vrs)


def get_string(self: Fmi2Slave, vrs: Any) -> list[str]:
    return _get(self, "String", "fmi2GetString", vrs)


def _refuse(glue: _Glue, function: str, allowed: str) -> None:
    glue.error(f"{function} refused in {glue.mode.value} (allowed only in {allowed}, FMI 2.0 "
               "section 4.2.4); nothing changed")


def setup_experiment(self: Fmi2Slave, start_time: float, stop_time: float | None = None,
                     tolerance: float | None = None) -> None:
    glue: _Glue = self.fmi
    if glue.mode is not Mode.INSTANTIATED:
        _refuse(glue, "fmi2SetupExperiment", Mode.INSTANTIATED.value)
        return
    try:
        start = float(start_time)
        if not math.isfinite(start):
            glue.error(f"fmi2SetupExperiment: start time {start_time!r} s must be finite; "
                       "nothing changed")
            return
        glue.core.setup_experiment(start)
    except Exception as error:  # never raise into pythonfmu
        glue.error(f"fmi2SetupExperiment failed: {error}")


def enter_initialization_mode(self: Fmi2Slave) -> None:
    glue: _Glue = self.fmi
    if glue.mode is not Mode.INSTANTIATED:
        _refuse(glue, "fmi2EnterInitializationMode", Mode.INSTANTIATED.value)
        return
    glue.mode = Mode.INITIALIZATION


def exit_initialization_mode(self: Fmi2Slave) -> None:
    glue: _Glue = self.fmi
    if glue.mode is not Mode.INITIALIZATION:
        _refuse(glue, "fmi2ExitInitializationMode", Mode.INITIALIZATION.value)
        return
    try:
        reason = glue.core.exit_initialisation()
    except Exception as error:  # never raise into pythonfmu
        reason = f"initialisation failed: {error}"
    glue.init_failure = reason
    if reason is not None:
        # Stay in initialisation mode: the host may correct the values and try again.
        glue.error(reason)
        return
    glue.mode = Mode.STEPPING


def do_step(self: Fmi2Slave, current_time: float, step_size: float) -> bool:
    """One communication step; False (fmi2Discard) with the reason logged if refused."""
    glue: _Glue = self.fmi
    if glue.mode is not Mode.STEPPING:
        reason = (f"fmi2DoStep refused in {glue.mode.value} (allowed only in "
                  f"{Mode.STEPPING.value}); nothing changed")
        if glue.init_failure is not None:
            reason += f"; {glue.init_failure}"
    else:
        try:
            reason = glue.core.do_step(current_time, step_size)
        except Exception as error:  # never raise into pythonfmu
            reason = f"step from t = {current_time!r} s failed unexpectedly: {error!r}"
    if reason is None:
        return True
    glue.log(reason, Fmi2Status.discard)
    return False


def terminate(self: Fmi2Slave) -> None:
    glue: _Glue = self.fmi
    if glue.mode is not Mode.STEPPING:
        _refuse(glue, "fmi2Terminate", Mode.STEPPING.value)
        return
    glue.mode = Mode.TERMINATED


def get_state(self: Fmi2Slave) -> _State | None:
    glue: _Glue = self.fmi
    try:
        return _State(ADAPTER_NAME, glue.mode, glue.core.snapshot())
    except Exception as error:  # never raise into pythonfmu
        glue.error(f"fmi2GetFMUstate: saving the FMU state failed: {error}")
        return None


def set_state(self: Fmi2Slave, state: Any) -> None:
    glue: _Glue = self.fmi
    if not isinstance(state, _State) or state.adapter != ADAPTER_NAME:
        glue.error(f"fmi2SetFMUstate: {type(state).__name__} is not a state saved by this "
                   "FMU; state unchanged")
        return
    try:
        glue.core.restore(state.core)
    except Exception as error:  # never raise into pythonfmu
        glue.error(f"fmi2SetFMUstate: restoring the FMU state failed, state unchanged: {error}")
        return
    glue.mode = state.mode


_INSTALLED: dict[str, Callable[..., Any]] = {
    "setup_experiment": setup_experiment,
    "enter_initialization_mode": enter_initialization_mode,
    "exit_initialization_mode": exit_initialization_mode,
    "terminate": terminate,
    "set_real": set_real,
    "set_integer": set_integer,
    "set_boolean": set_boolean,
    "set_string": set_string,
    "get_real": get_real,
    "get_integer": get_integer,
    "get_boolean": get_boolean,
    "get_string": get_string,
    "_get_fmu_state": get_state,
    "_set_fmu_state": set_state,
}


def fmi_callbacks(cls: type) -> type:
    """Class decorator: install this adapter's FMI callbacks on a pythonfmu slave class.

    ``do_step`` must already be this module's (assigned in the class body, where pythonfmu's
    abstract method is replaced). It is compared by module and name, not identity: pythonfmu
    0.7 executes the script again at every fmi2Instantiate, and there the class body sees the
    module's first ``adapter`` while this decorator may come from a later import of the same
    adapter version. An exception raised then is not cleared by pythonfmu and crashes the
    process (docs/hosts.md, "Known pythonfmu 0.7 limitations").
    """
    given = cls.__dict__.get("do_step")
    module = getattr(given, "__module__", None) or ""
    if (module, getattr(given, "__qualname__", None)) != (do_step.__module__,
                                                           do_step.__qualname__):
        other = module.rpartition(".")[0]
        if other != ADAPTER_NAME and other.startswith("railcosim_fmus.fmi_adapter"):
            # the script runs in the module of an FMU of the same kind built by another
            # railcosim version: pythonfmu 0.7 executes it in the first one's module and then
            # instantiates that module's class. Raising here would crash the process, and the
            # module's class is the other version's code: it is replaced by one that refuses
            # to be instantiated, saying why (a clean fmi2Instantiate failure; instances made
            # before go on)
            refusing = _refusing(cls, other)
            module = sys.modules.get(cls.__module__)
            if module is not None:
                setattr(module, cls.__name__, refusing)
            return refusing
        raise TypeError(f"{cls.__name__}: write 'do_step = adapter.do_step' in the class body")
    for name, function in {"do_step": do_step, **_INSTALLED}.items():
        setattr(cls, name, function)  # each instance announces itself first (_Announcing)
    return cls


_CALLBACK_NAMES = ("do_step", *_INSTALLED)
"""The FMI callbacks :func:`fmi_callbacks` installs (and :func:`attach` wraps per instance
until the first call)."""


def _refusing(cls: type, other: str) -> type:
    """``cls`` with an ``__init__`` that refuses to instantiate it, saying why (on stderr: the
    FMU has no logger yet), for :func:`fmi_callbacks` in another version's script module."""
    message = (f"railcosim FMU {cls.__name__} (FMI adapter {ADAPTER_NAME}) cannot be "
               f"instantiated: an FMU of the same kind built by another railcosim version "
               f"(adapter {other}) is already loaded in this process, and pythonfmu 0.7 runs "
               "both in that one's script module; load FMUs built by one railcosim version "
               "per process (docs/hosts.md, 'Known pythonfmu 0.7 limitations')")

    def __init__(self: Any, **kwargs: Any) -> None:
        sys.stderr.write(message + "\n")
        raise RuntimeError(message)

    cls.__init__ = __init__  # type: ignore[misc]
    return cls
