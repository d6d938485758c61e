"""Thin wrapper around fmpy's FMU2Slave implementing the `Slave` protocol.

Nothing here knows how an FMU was made: pythonfmu and C FMUs are handled the same way. The
model description is parsed once (by fmpy) into `VariableInfo` records.
"""

from __future__ import annotations

import functools
import logging
import shutil
import zipfile
from collections.abc import Mapping, Sequence
from ctypes import addressof, byref, c_char
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException, printLogMessage
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Discard,
)

from . import teardown  # noqa: F401  (registers the pythonfmu teardown workaround)
from .errors import CouplingError, FmuCallError
from .settings import INPUT_MODES
from .slave import Capabilities, VariableInfo

_STATUS_LEVEL = [logging.DEBUG, logging.WARNING, logging.WARNING, logging.ERROR, logging.CRITICAL,
                 logging.INFO]
fmu_log = logging.getLogger("railcosim_orchestrator.fmu")


def _log_message(environment, instance_name, status, category, message) -> None:
    if environment != _ENVIRONMENT:
        # a message from an FMU instantiated with fmpy's own (proxied) default callbacks:
        # the shared proxy pointer brings it here, so do what fmpy would have done
        printLogMessage(environment, instance_name, status, category, message)
        return
    level = _STATUS_LEVEL[status] if 0 <= status < len(_STATUS_LEVEL) else logging.ERROR
    fmu_log.log(level, "[%s] %s", instance_name.decode("utf-8", "replace"),
                message.decode("utf-8", "replace"))


# fmpy's addLoggerProxy (native code in fmpy/logging) keeps ONE process-wide pointer to the
# Python logger it wraps and points the proxied struct at its printf-formatting wrapper, which
# calls that pointer: proxying a set of callbacks redirects the messages of every set proxied
# before (fmpy's own default callbacks included) to the newest logger. Callbacks made and
# proxied per instance left that pointer on the logger of the last instance; once its wrapper
# was garbage-collected the next message through any proxied set called freed memory. So the
# orchestrator proxies exactly one set, made on first use and referenced here for the life of
# the process. Its componentEnvironment tags our instances' messages (FMUs pass it back to the
# logger); the other messages reaching our logger are printed as fmpy's default would.
_ENVIRONMENT_TAG = c_char(b"o")
_ENVIRONMENT = addressof(_ENVIRONMENT_TAG)
_LOGGER = fmi2CallbackLoggerTYPE(_log_message)
_ALLOCATE = fmi2CallbackAllocateMemoryTYPE(calloc)
_FREE = fmi2CallbackFreeMemoryTYPE(free)


@functools.cache  # one set for the process: the cache keeps it referenced
def _make_callbacks() -> fmi2CallbackFunctions:
    """The process-wide FMI callbacks that route FMU log messages to `logging` (not stdout)."""
    callbacks = fmi2CallbackFunctions(logger=_LOGGER, allocateMemory=_ALLOCATE,
                                      freeMemory=_FREE, componentEnvironment=_ENVIRONMENT)
    try:  # fmpy's proxy formats the variadic C logger arguments
        from fmpy.logging import addLoggerProxy

        addLoggerProxy(byref(callbacks))
    except Exception:  # pragma: no cover - the proxy is optional
        pass
    return callbacks


ANNOTATION_TOOL = "railcosim"
"""Name of the VendorAnnotations tool under which an FMU declares how it uses its inputs:
``<Tool name="railcosim"><Inputs convention="end-of-step"/></Tool>`` (a value of
`settings.INPUT_MODES`). FMI 2.0 itself cannot say that an FMU interpolates from the value of
the previous step, so an FMU that does must declare it; one that declares nothing is read as a
standard FMU (see `slave.input_mode_for`)."""


def declared_input_convention(path: str | Path, model_description) -> str | None:
    """The input convention the FMU at `path` declares (vendor annotation), or None.

    fmpy does not parse VendorAnnotations, so this reads that one element of the zipped
    modelDescription.xml. An unknown convention is an error naming the allowed ones.
    """
    with zipfile.ZipFile(path) as archive:
        root = ElementTree.fromstring(archive.read("modelDescription.xml"))
    for tool in root.iterfind("VendorAnnotations/Tool"):
        if tool.get("name") != ANNOTATION_TOOL:
            continue
        inputs = tool.find("Inputs")
        convention = inputs.get("convention") if inputs is not None else None
        if convention not in INPUT_MODES:
            raise CouplingError([f"FMU {path}: vendor annotation {ANNOTATION_TOOL} Inputs "
                                 f"convention = {convention!r}: must be one of "
                                 f"{', '.join(INPUT_MODES)}"])
        return convention
    return None


def _variable_info(variable) -> VariableInfo:
    declared = variable.declaredType
    unit = variable.unit or (declared.unit if declared is not None else None)
    nominal = variable.nominal or (declared.nominal if declared is not None else None)
    return VariableInfo(
        name=variable.name,
        value_reference=int(variable.valueReference),
        type=variable.type,
        causality=variable.causality or "local",
        variability=variable.variability or "continuous",
        unit=unit or None,
        start=variable.start,
        nominal=float(nominal) if nominal not in (None, "") else None,
    )


class FmuSlave:
    """One instance of an FMI 2.0 co-simulation FMU, loaded with fmpy.

    Use `FmuSlave.load(path, name)`; the FMU is extracted to a temporary directory that is
    removed again by `free()`.
    """

    def __init__(self, path: Path, name: str, model_description, unzip_dir: Path,
                 input_convention: str | None = None):
        self.path = path
        self.name = name
        self.model_description = model_description
        self._unzip_dir = unzip_dir
        cs = model_description.coSimulation
        self.capabilities = Capabilities(
            can_get_and_set_state=bool(cs.canGetAndSetFMUstate),
            can_handle_variable_step=bool(cs.canHandleVariableCommunicationStepSize),
            can_interpolate_inputs=bool(cs.canInterpolateInputs),
            input_convention=input_convention,
        )
        self.variables: Mapping[str, VariableInfo] = {
            v.name: _variable_info(v) for v in model_description.modelVariables
        }
        self._callbacks = _make_callbacks()
        self._fmu = FMU2Slave(
            guid=model_description.guid,
            unzipDirectory=str(unzip_dir),
            modelIdentifier=cs.modelIdentifier,
            instanceName=name,
        )
        # loggingOn: pythonfmu FMUs send no message at all without it (not even the reason
        # of a discard); `logging` levels do the filtering instead
        self._call("fmi2Instantiate", self._fmu.instantiate, callbacks=self._callbacks,
                   loggingOn=True)
        self._freed = False

    @classmethod
    def load(cls, path: str | Path, name: str | None = None) -> FmuSlave:
        """Read, extract and instantiate the FMU at `path` (instance name: file stem)."""
        path = Path(path)
        name = name or path.stem
        if not path.is_file():
            raise CouplingError([f"FMU '{name}': file {path} does not exist"])
        md = read_model_description(str(path), validate=False)
        problems = []
        if not str(md.fmiVersion).startswith("2."):
            problems.append(f"FMU '{name}' ({path}): FMI version {md.fmiVersion}, need 2.0")
        if md.coSimulation is None:
            problems.append(f"FMU '{name}' ({path}): not a co-simulation FMU")
        if problems:
            raise CouplingError(problems)
        convention = declared_input_convention(path, md)
        unzip_dir = Path(extract(str(path)))
        try:
            return cls(path, name, md, unzip_dir, convention)
        except Exception:
            shutil.rmtree(unzip_dir, ignore_errors=True)
            raise

    @staticmethod
    def variables_of(path: str | Path) -> dict[str, VariableInfo]:
        """The variables of the FMU at `path`, without instantiating it."""
        md = read_model_description(str(path), validate=False)
        return {v.name: _variable_info(v) for v in md.modelVariables}

    # -- the FMI calls -------------------------------------------------------------------
    def _call(self, what: str, function, *args, **kwargs):
        try:
            return function(*args, **kwargs)
        except FMICallException as error:
            raise FmuCallError(f"FMU '{self.name}': {error}") from error
        except Exception as error:
            raise FmuCallError(f"FMU '{self.name}': {what} failed: {error}") from error

    def setup_experiment(self, start_time: float, stop_time: float | None) -> None:
        self._call("fmi2SetupExperiment", self._fmu.setupExperiment, startTime=start_time,
                   stopTime=stop_time)

    def enter_initialization_mode(self) -> None:
        self._call("fmi2EnterInitializationMode", self._fmu.enterInitializationMode)

    def exit_initialization_mode(self) -> None:
        self._call("fmi2ExitInitializationMode", self._fmu.exitInitializationMode)

    def set_real(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        self._call("fmi2SetReal", self._fmu.setReal, vrs, values)

    def get_real(self, vrs: Sequence[int]) -> list[float]:
        return self._call("fmi2GetReal", self._fmu.getReal, vrs)

    def set_value(self, variable: VariableInfo, value: Any) -> None:
        vr = [variable.value_reference]
        if variable.type == "Real":
            self._call("fmi2SetReal", self._fmu.setReal, vr, [float(value)])
        elif variable.type in ("Integer", "Enumeration"):
            self._call("fmi2SetInteger", self._fmu.setInteger, vr, [int(value)])
        elif variable.type == "Boolean":
            self._call("fmi2SetBoolean", self._fmu.setBoolean, vr, [bool(value)])
        elif variable.type == "String":
            self._call("fmi2SetString", self._fmu.setString, vr, [str(value)])
        else:
            raise FmuCallError(f"FMU '{self.name}': cannot set {variable.name} of type "
                               f"{variable.type}")

    def set_real_input_derivatives(self, vrs: Sequence[int], orders: Sequence[int],
                                   values: Sequence[float]) -> None:
        self._call("fmi2SetRealInputDerivatives", self._fmu.setRealInputDerivatives, vrs,
                   orders, values)

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            self._fmu.doStep(currentCommunicationPoint=current_time,
                             communicationStepSize=step_size)
        except FMICallException as error:
            if error.status == fmi2Discard:
                # fmi2Terminated is not consulted: pythonfmu reports it true after every
                # discard (and keeps it set), so it carries no information; the master
                # restores the saved state and retries with a smaller step instead.
                return False
            raise FmuCallError(f"FMU '{self.name}' at t = {current_time:.9g} s, step "
                               f"{step_size:.3e} s: {error}") from error
        return True

    def get_state(self) -> Any:
        return self._call("fmi2GetFMUstate", self._fmu.getFMUstate)

    def set_state(self, state: Any) -> None:
        self._call("fmi2SetFMUstate", self._fmu.setFMUstate, state)

    def free_state(self, state: Any) -> None:
        self._call("fmi2FreeFMUstate", self._fmu.freeFMUstate, state)

    def terminate(self) -> None:
        self._call("fmi2Terminate", self._fmu.terminate)

    def free(self) -> None:
        """Free the instance and remove the extracted files (safe to call twice)."""
        if self._freed:
            return
        self._freed = True
        try:
            self._fmu.freeInstance()
        finally:
            shutil.rmtree(self._unzip_dir, ignore_errors=True)

    def __repr__(self) -> str:
        return f"FmuSlave({self.name!r}, {str(self.path)!r})"
