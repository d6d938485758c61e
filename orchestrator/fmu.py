"""Thin wrapper around fmpy's FMU2Slave implementing the `Slave` protocol.

Nothing here knows how an FMU was made: pythonfmu and C FMUs are handled the same way. The
model description is parsed once (by fmpy) into `VariableInfo` records.
"""

from __future__ import annotations

import functools
import logging
import os
import shutil
import tempfile
import zipfile
from collections.abc import Mapping, Sequence
from ctypes import addressof, byref, c_char, c_int, c_size_t, c_void_p
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

from fmpy import calloc, free, read_model_description
from fmpy.fmi1 import FMICallException, printLogMessage
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Discard,
    fmi2FMUstate,
    fmi2Real,
    fmi2True,
    fmi2ValueReference,
    fmi2Warning,
)

from . import (
    interrupts,
    teardown,  # noqa: F401  (registers the pythonfmu teardown workaround)
)
from .errors import CouplingError, FmuCallError
from .interrupts import enter_call, leave_call
from .settings import INPUT_MODES
from .slave import Capabilities, VariableInfo

_STATUS_LEVEL = [logging.DEBUG, logging.WARNING, logging.WARNING, logging.ERROR, logging.CRITICAL,
                 logging.INFO]
fmu_log = logging.getLogger("railcosim_orchestrator.fmu")

_BUFFER_LIMIT = 256
"""Most value-reference lists per instance that get their own preallocated ctypes arrays (the
master uses a few fixed lists; a host calling with ever new lists takes fmpy's path)."""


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


def declared_step_jacobian(path: str | Path, variables: Mapping[str, VariableInfo]):
    """The step Jacobian the FMU at `path` declares (`railcosim_orchestrator.jacobian`), or
    None; a malformed declaration is a CouplingError naming the FMU and what is wrong."""
    from .jacobian import parse_step_jacobian

    with zipfile.ZipFile(path) as archive:
        root = ElementTree.fromstring(archive.read("modelDescription.xml"))
    for tool in root.iterfind("VendorAnnotations/Tool"):
        if tool.get("name") == ANNOTATION_TOOL:
            try:
                return parse_step_jacobian(tool, variables, f"FMU {path}")
            except ValueError as error:
                raise CouplingError([str(error)]) from None
    return None


def _unsafe_member(member: str) -> str | None:
    """Why a zip member name is refused (None if it is not): an absolute path, a drive letter
    or a backslash could place a file outside the extraction folder on some system, so such an
    FMU is refused whole rather than extracted in part (``..`` components are harmless: zipfile
    drops them and keeps the file inside)."""
    if "\\" in member:
        return "a backslash (the zip standard allows forward slashes only)"
    if member.startswith("/"):
        return "an absolute path"
    if ":" in member.split("/", 1)[0]:
        return "a drive letter or device name"
    return None


def check_fmu_file(path: str | Path, name: str | None = None):
    """Check that `path` is a readable FMU archive and return its parsed model description.

    Every problem is a CouplingError naming the FMU and what is wrong: not a file, not a zip,
    no modelDescription.xml, a model description that is not XML or lacks an attribute the
    master needs (fmiVersion, modelName, guid, the CoSimulation modelIdentifier, a variable's
    name and valueReference), a zip member with an absolute or backslash path.
    """
    path = Path(path)
    label = f"FMU '{name or path.stem}' ({path})"
    if path.is_dir():
        raise CouplingError([f"{label}: is a folder, not an FMU file (a zip archive)"])
    if not path.is_file():
        raise CouplingError([f"{label}: file does not exist"])
    try:
        with zipfile.ZipFile(path) as archive:
            members = archive.namelist()
            xml = archive.read("modelDescription.xml") if "modelDescription.xml" in members \
                else None
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError) as error:
        raise CouplingError([f"{label}: not a valid zip archive (an FMU is one): {error}"]
                            ) from None
    except OSError as error:
        raise CouplingError([f"{label}: cannot be read: {error.strerror or error}"]) from None
    problems = [f"{label}: zip member {member!r} has {why}; refused (not extracted)"
                for member in members if (why := _unsafe_member(member))]
    if xml is None:
        problems.append(f"{label}: the archive has no modelDescription.xml")
    if problems or xml is None:
        raise CouplingError(problems)
    try:
        root = ElementTree.fromstring(xml)
    except ElementTree.ParseError as error:
        raise CouplingError([f"{label}: modelDescription.xml is not well-formed XML: {error}"]
                            ) from None
    # the attributes the master needs, checked here: fmpy's parser fails on some of them with
    # a bare TypeError and lets others through as None
    missing = [attribute for attribute in ("fmiVersion", "modelName", "guid")
               if not root.get(attribute)]
    for element in root.iterfind("CoSimulation"):
        if not element.get("modelIdentifier"):
            missing.append("CoSimulation modelIdentifier")
    for k, variable in enumerate(root.iterfind("ModelVariables/ScalarVariable"), start=1):
        missing += [f"{attribute} (ScalarVariable {k}, {variable.get('name')!r})"
                    for attribute in ("name", "valueReference") if variable.get(attribute) is None]
    if missing:
        raise CouplingError([f"{label}: modelDescription.xml lacks the required attribute "
                             f"{attribute}" for attribute in missing])
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as error:  # fmpy's parser raises plain TypeError/KeyError/... on odd input
        raise CouplingError([f"{label}: modelDescription.xml cannot be read: "
                             f"{type(error).__name__}: {error}"]) from None
    return md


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
                 input_convention: str | None = None, step_jacobian=None):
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
        # the step Jacobian the FMU declares (vendor annotation), read by the master
        self.step_jacobian = step_jacobian
        self._callbacks = _make_callbacks()
        self._fmu = FMU2Slave(
            guid=model_description.guid,
            unzipDirectory=str(unzip_dir),
            modelIdentifier=cs.modelIdentifier,
            instanceName=name,
        )
        # loggingOn: pythonfmu FMUs send no message at all without it (not even the reason
        # of a discard); `logging` levels do the filtering instead
        self._freed = True  # nothing to free until instantiated
        interrupts.enter_call()
        try:
            self._fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        except Exception as error:
            raise FmuCallError(f"FMU '{name}': fmi2Instantiate failed: {error}") from error
        finally:
            # a stop signal held during instantiation is raised by the next call, once the
            # caller holds this instance and frees it
            interrupts.leave_call(raise_pending=False)
        self._freed = False
        self._component = self._fmu.component
        self._direct = self._direct_functions()
        self._bare = self._bare_functions() if self._direct is not None else None
        # value references -> (their ctypes array, count, a ctypes array for the values, the
        # count as a c_size_t)
        self._real_buffers: dict[tuple[int, ...], tuple[Any, int, Any, Any]] = {}

    def _direct_functions(self) -> dict[str, Any] | None:
        """fmpy's ctypes functions of the hot calls, for calling them directly with arrays
        kept per value-reference list (fmpy builds both arrays and goes through two Python
        layers at every call: about 1.5 us per call of the master's loop); None, so that
        every call goes through fmpy, if fmpy logs its calls (fmiCallLogger) or lacks one."""
        fmu = self._fmu
        functions = getattr(fmu, "_functions", None)
        names = ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep", "fmi2GetFMUstate",
                 "fmi2SetFMUstate", "fmi2FreeFMUstate")
        if getattr(fmu, "fmiCallLogger", None) is not None or not isinstance(functions, dict) \
                or not all(name in functions for name in names):
            return None
        return {name: functions[name] for name in names}

    def _bare_functions(self) -> tuple[Any, ...] | None:
        """(fmi2SetReal, fmi2GetReal, fmi2SetFMUstate, the component as a c_void_p,
        fmi2GetFMUstate, fmi2FreeFMUstate): ctypes
        pointers of their own to the library's functions, without argtypes (restype
        fmi2Status, a C int). Called only with arguments of exactly the C types (the
        component pointer, the buffers' value-reference and value arrays, a c_size_t count,
        an fmi2FMUstate or a reference to one), which ctypes then passes as they are
        instead of converting each through argtypes: about 0.5-0.7 us less per call. None
        (fmpy's functions) if the library cannot give them."""
        dll = getattr(self._fmu, "dll", None)
        if dll is None:
            return None
        try:
            functions = [dll[name] for name in ("fmi2SetReal", "fmi2GetReal", "fmi2SetFMUstate",
                                                "fmi2GetFMUstate", "fmi2FreeFMUstate")]
        except (AttributeError, TypeError):  # pragma: no cover - fmpy checked they exist
            return None
        for function in functions:  # new pointer objects: fmpy's own keep their argtypes
            function.argtypes = None
            function.restype = c_int
        return (functions[0], functions[1], functions[2], c_void_p(self._component),
                functions[3], functions[4])

    def _real_buffer(self, vrs: Sequence[int]) -> tuple[Any, int, Any, Any] | None:
        """The preallocated arrays for the value references `vrs`, or None (fmpy's path)."""
        key = tuple(vrs)
        buffer = self._real_buffers.get(key)
        if buffer is None:
            if len(self._real_buffers) >= _BUFFER_LIMIT:
                return None
            count = len(key)
            buffer = ((fmi2ValueReference * count)(*key), count, (fmi2Real * count)(),
                      c_size_t(count))
            self._real_buffers[key] = buffer
        return buffer

    def _direct_call(self, what: str, function: Any, *args: Any, component: Any = None) -> int:
        """`function`(component, *args) as fmpy calls it: a status above fmi2Warning is an
        FMICallException, and every error an FmuCallError worded as `_call` words it.
        `component`: the instance as the function takes it (default fmpy's, an int)."""
        interrupts.enter_call()
        try:
            status = function(self._component if component is None else component, *args)
            if status > fmi2Warning:
                raise FMICallException(function=what, status=status)
            return status
        except FMICallException as error:
            raise FmuCallError(f"FMU '{self.name}': {error}") from error
        except Exception as error:
            raise FmuCallError(f"FMU '{self.name}': {what} failed: {error}") from error
        finally:
            interrupts.leave_call()

    @classmethod
    def load(cls, path: str | Path, name: str | None = None) -> FmuSlave:
        """Read, extract and instantiate the FMU at `path` (instance name: file stem).

        A bad file is a CouplingError naming it (`check_fmu_file`); nothing is left behind
        when loading fails (the extraction folder is removed, the working folder restored).
        """
        path = Path(path)
        name = name or path.stem
        md = check_fmu_file(path, name)
        problems = []
        if not str(md.fmiVersion).startswith("2."):
            problems.append(f"FMU '{name}' ({path}): FMI version {md.fmiVersion}, need 2.0")
        if md.coSimulation is None:
            problems.append(f"FMU '{name}' ({path}): not a co-simulation FMU")
        if problems:
            raise CouplingError(problems)
        convention = declared_input_convention(path, md)
        step_jacobian = declared_step_jacobian(
            path, {v.name: _variable_info(v) for v in md.modelVariables})
        unzip_dir = Path(tempfile.mkdtemp(prefix="railcosim_fmu_"))
        working_folder = os.getcwd()
        try:
            with zipfile.ZipFile(path) as archive:
                archive.extractall(unzip_dir)
            return cls(path, name, md, unzip_dir, convention, step_jacobian)
        except BaseException as error:
            # fmpy changes the working folder to load the library and does not change back
            # when loading fails
            os.chdir(working_folder)
            shutil.rmtree(unzip_dir, ignore_errors=True)
            if isinstance(error, OSError):
                raise CouplingError([f"FMU '{name}' ({path}): cannot be extracted: "
                                     f"{error}"]) from None
            if isinstance(error, (FmuCallError, KeyboardInterrupt)) or \
                    not isinstance(error, Exception):
                raise
            # fmpy's plain Exception: no binary for this platform, a library that does not load
            raise CouplingError([f"FMU '{name}' ({path}): {error}"]) from None

    @staticmethod
    def variables_of(path: str | Path) -> dict[str, VariableInfo]:
        """The variables of the FMU at `path`, without instantiating it."""
        md = check_fmu_file(path)
        return {v.name: _variable_info(v) for v in md.modelVariables}

    # -- the FMI calls -------------------------------------------------------------------
    def _call(self, what: str, function, *args, raise_pending: bool = True, **kwargs):
        interrupts.enter_call()
        try:
            return function(*args, **kwargs)
        except FMICallException as error:
            raise FmuCallError(f"FMU '{self.name}': {error}") from error
        except Exception as error:
            raise FmuCallError(f"FMU '{self.name}': {what} failed: {error}") from error
        finally:
            # a stop signal that came during the call is raised now (or by the next call)
            interrupts.leave_call(raise_pending)

    def setup_experiment(self, start_time: float, stop_time: float | None) -> None:
        self._call("fmi2SetupExperiment", self._fmu.setupExperiment, startTime=start_time,
                   stopTime=stop_time)

    def enter_initialization_mode(self) -> None:
        self._call("fmi2EnterInitializationMode", self._fmu.enterInitializationMode)

    def exit_initialization_mode(self) -> None:
        self._call("fmi2ExitInitializationMode", self._fmu.exitInitializationMode)

    def set_real(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        direct = self._direct
        if direct is not None:
            try:
                # the master's lists are known: one dict look-up (`_real_buffer` makes them)
                buffer = self._real_buffers.get(tuple(vrs)) or self._real_buffer(vrs)
                refs, count, array, size = buffer  # type: ignore[misc]
                if len(values) != count:
                    raise ValueError("not one value per value reference")
                array[:] = values
            except Exception:  # noqa: S110 - fmpy's path raises (or not) as it always did
                pass
            else:
                # `_direct_call`, written out (the master's hottest calls: about 0.3 us each)
                enter_call()
                try:
                    bare = self._bare
                    if bare is None:
                        status = direct["fmi2SetReal"](self._component, refs, count, array)
                    else:
                        status = bare[0](bare[3], refs, size, array)
                    if status > fmi2Warning:
                        raise FMICallException(function="fmi2SetReal", status=status)
                except FMICallException as error:
                    raise FmuCallError(f"FMU '{self.name}': {error}") from error
                except Exception as error:
                    raise FmuCallError(f"FMU '{self.name}': fmi2SetReal failed: {error}"
                                       ) from error
                finally:
                    leave_call()
                return
        self._call("fmi2SetReal", self._fmu.setReal, vrs, values)

    def get_real(self, vrs: Sequence[int]) -> list[float]:
        direct = self._direct
        if direct is not None:
            try:
                buffer = self._real_buffers.get(tuple(vrs)) or self._real_buffer(vrs)
                refs, count, array, size = buffer  # type: ignore[misc]
            except Exception:  # noqa: S110 - fmpy's path raises as it always did
                pass
            else:
                enter_call()  # `_direct_call`, written out (see set_real)
                try:
                    bare = self._bare
                    if bare is None:
                        status = direct["fmi2GetReal"](self._component, refs, count, array)
                    else:
                        status = bare[1](bare[3], refs, size, array)
                    if status > fmi2Warning:
                        raise FMICallException(function="fmi2GetReal", status=status)
                except FMICallException as error:
                    raise FmuCallError(f"FMU '{self.name}': {error}") from error
                except Exception as error:
                    raise FmuCallError(f"FMU '{self.name}': fmi2GetReal failed: {error}"
                                       ) from error
                finally:
                    leave_call()
                return array[:]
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
        direct = self._direct
        enter_call()
        try:
            if direct is None:
                self._fmu.doStep(currentCommunicationPoint=current_time,
                                 communicationStepSize=step_size)
            else:
                status = direct["fmi2DoStep"](self._component, current_time, step_size,
                                              fmi2True)
                if status > fmi2Warning:
                    raise FMICallException(function="fmi2DoStep", status=status)
        except FMICallException as error:
            if error.status == fmi2Discard:
                # fmi2Terminated is not consulted: pythonfmu reports it true after every
                # discard (and keeps it set), so it carries no information; the master
                # restores the saved state and retries with a smaller step instead.
                return False
            raise FmuCallError(f"FMU '{self.name}' at t = {current_time:.9g} s, step "
                               f"{step_size:.3e} s: {error}") from error
        finally:
            leave_call()
        return True

    def get_state(self) -> Any:
        direct = self._direct
        if direct is None:
            return self._call("fmi2GetFMUstate", self._fmu.getFMUstate)
        state = fmi2FMUstate()  # NULL: a new state (FMI 2.0 allows passing an old one to be
        # overwritten, but pythonfmu 0.7 then drops the old one without freeing it)
        bare = self._bare
        if bare is None:
            self._direct_call("fmi2GetFMUstate", direct["fmi2GetFMUstate"], byref(state))
        else:
            self._direct_call("fmi2GetFMUstate", bare[4], byref(state), component=bare[3])
        return state

    def set_state(self, state: Any) -> None:
        direct = self._direct
        if direct is None:
            self._call("fmi2SetFMUstate", self._fmu.setFMUstate, state)
        else:
            bare = self._bare
            if bare is not None and type(state) is fmi2FMUstate:  # the C type bare needs
                self._direct_call("fmi2SetFMUstate", bare[2], state, component=bare[3])
            else:
                self._direct_call("fmi2SetFMUstate", direct["fmi2SetFMUstate"], state)

    def free_state(self, state: Any) -> None:
        direct = self._direct
        if direct is None:
            self._call("fmi2FreeFMUstate", self._fmu.freeFMUstate, state)
        else:
            bare = self._bare
            if bare is not None and type(state) is fmi2FMUstate:
                self._direct_call("fmi2FreeFMUstate", bare[5], byref(state), component=bare[3])
            else:
                self._direct_call("fmi2FreeFMUstate", direct["fmi2FreeFMUstate"], byref(state))

    def terminate(self) -> None:
        # a held signal waits: the master terminates and frees all slaves in one go
        self._call("fmi2Terminate", self._fmu.terminate, raise_pending=False)

    def free(self) -> None:
        """Free the instance and remove the extracted files (safe to call twice)."""
        if self._freed:
            return
        self._freed = True
        interrupts.enter_call()
        try:
            self._fmu.freeInstance()
        finally:
            # a held signal is raised by the next call, not here: the other slaves of the
            # run must still be freed
            interrupts.leave_call(raise_pending=False)
            shutil.rmtree(self._unzip_dir, ignore_errors=True)

    def __repr__(self) -> str:
        return f"FmuSlave({self.name!r}, {str(self.path)!r})"
