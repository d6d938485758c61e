"""FMI 2.0 conformance of both project FMUs through fmpy's low-level FMU2Slave (issue 20).

Each test drives a built FMU through its raw FMI calls and asserts the status code the host sees
and that a refused call changes nothing (outputs after it bit-identical to an instance that never
received it). A refused set, get or mode call returns fmi2Error with the reason logged (the
adapter logs it with status fmi2Error, and the linux64 status shim that ``build_fmu`` puts in
front of pythonfmu's library turns the call's fmi2OK into fmi2Error,
``railcosim/build/shim/fmi2_status_shim.c``); a refused fmi2DoStep returns fmi2Discard; never
fmi2Fatal, and the instance stays usable. The track is 10 bays on a rigid base (modal model
reduced once into a session folder).
"""

from __future__ import annotations

import importlib.util
import json
import math
import shutil
import subprocess
import sys
import zipfile
from ctypes import c_char_p, c_double, c_int
from pathlib import Path

import pytest
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi2 import fmi2ValueReference as fmpy_vr

from railcosim.build.fmubuild import (
    STATUS_SHIM_SUFFIX,
    adapter_fingerprint,
    package_directory,
    validate,
)

OK, DISCARD, ERROR = 0, 2, 3
LOG: list[tuple[int, str]] = []


def _record(environment, instance, status, category, message) -> None:
    LOG.append((status, message.decode("utf-8", "replace")))


_LOGGER = fmi2CallbackLoggerTYPE(_record)
_ALLOCATE = fmi2CallbackAllocateMemoryTYPE(calloc)
_FREE = fmi2CallbackFreeMemoryTYPE(free)
CALLBACKS = fmi2CallbackFunctions(logger=_LOGGER, allocateMemory=_ALLOCATE, freeMemory=_FREE)

H = 1e-4


def errors() -> str:
    return "\n".join(message for status, message in LOG if status == ERROR)


def status(call, *args) -> int:
    """Status code of an fmpy call (fmpy raises for statuses above fmi2Warning)."""
    try:
        call(*args)
    except FMICallException as error:
        return error.status
    return OK


_C_TYPES = {"Real": c_double, "Integer": c_int, "Boolean": c_int, "String": c_char_p}


def raw_get(fmu: FMU2Slave, kind: str, references: list[int]) -> tuple[int, list]:
    """Status and values of ``fmi2Get<kind>``: fmpy's getters raise on fmi2Error and drop the
    values the FMU wrote, so the C function is called with our own arrays."""
    values = (_C_TYPES[kind] * len(references))()
    vrs = (fmpy_vr * len(references))(*references)
    code = status(getattr(fmu, f"fmi2Get{kind}"), fmu.component, vrs, len(references), values)
    return code, list(values)


class Instance:
    """One instance of a built FMU with name-based access."""

    def __init__(self, path: Path, name: str) -> None:
        self.description = read_model_description(str(path))
        self.unzipped = extract(str(path))
        self.fmu = FMU2Slave(guid=self.description.guid, unzipDirectory=self.unzipped,
                             modelIdentifier=self.description.coSimulation.modelIdentifier,
                             instanceName=name)
        self.ref = {v.name: v.valueReference for v in self.description.modelVariables}
        self.type = {v.name: v.type for v in self.description.modelVariables}
        self.fmu.instantiate(callbacks=CALLBACKS, loggingOn=True)

    def outputs(self) -> list[float]:
        names = [v.name for v in self.description.modelVariables
                 if v.causality == "output"]
        return self.fmu.getReal([self.ref[n] for n in names])

    def real(self, name: str) -> float:
        return self.fmu.getReal([self.ref[name]])[0]

    def free(self) -> None:
        self.fmu.freeInstance()
        shutil.rmtree(self.unzipped, ignore_errors=True)


@pytest.fixture(scope="module")
def conformance_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("conformance_modal")


def _start(kind: str, path: Path, cache: Path, name: str = "i") -> Instance:
    """Instance in initialisation mode with the small test case's values set."""
    inst = Instance(path, name)
    _initialise(inst, kind, cache)
    return inst


def _initialise(inst: Instance, kind: str, cache: Path) -> None:
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    if kind == "track":
        inst.fmu.setString([inst.ref["subsoil"], inst.ref["cache_directory"]],
                           ["rigid", str(cache)])
        inst.fmu.setInteger([inst.ref["bays"], inst.ref["probe_sleeper"]], [10, 5])
        inst.fmu.setReal([inst.ref[n] for n in ("probe_rail_x", "probe_soil_x",
                                                "contact[1].x", "contact[2].x")],
                         [3.0, 3.0, 4.0, 1.1])
    else:
        inst.fmu.setReal([inst.ref["first_wheel_position"]], [4.0])


def _input_names(kind: str) -> tuple[str, str]:
    return ("contact[1].force", "contact[1].x") if kind == "track" else \
        ("contact[1].rail_z", "contact[1].rail_vz")


def _drive(inst: Instance, kind: str, t: float, steps: int) -> float:
    """``steps`` steps with inputs that change each step; returns the end time."""
    first, _ = _input_names(kind)
    for _ in range(steps):
        value = 9.0e4 * (1 + 0.1 * math.sin(500 * t)) if kind == "track" else 1e-5 * math.sin(
            500 * t)
        inst.fmu.setReal([inst.ref[first]], [value])
        if kind == "track":
            inst.fmu.setReal([inst.ref["contact[1].x"], inst.ref["contact[2].x"]],
                             [4.0 + 55.0 * (t + H), 1.1 + 55.0 * (t + H)])
        assert status(inst.fmu.doStep, t, H) == OK
        t += H
    return t


@pytest.fixture(scope="module")
def fmus(vehicle_fmu: Path, track_fmu: Path, car_fmu: Path) -> dict[str, Path]:
    return {"vehicle": vehicle_fmu, "track": track_fmu, "car": car_fmu}


KINDS = ("vehicle", "track", "car")  # the car FMU runs the vehicle FMU core with its variant
# the same with the car's run marked slow, for the tests that start a Python or fmpy validate
# in a subprocess (seconds each; the car's adapter and core are the vehicle's)
KINDS_CAR_SLOW = ("vehicle", "track", pytest.param("car", marks=pytest.mark.slow))


@pytest.mark.parametrize("kind", KINDS)
def test_illegal_mode_calls_are_refused_and_change_nothing(kind, fmus, conformance_cache):
    """A second setupExperiment / enterInitializationMode / exitInitializationMode after
    stepping (CoFmuPy's restart), a set and a second terminate after terminate return fmi2Error
    with the reason logged, doStep before initialisation or after terminate fmi2Discard; the run
    continues bit-identically to one without them."""
    reference = _start(kind, fmus[kind], conformance_cache, "ref")
    tested = _start(kind, fmus[kind], conformance_cache, "test")
    LOG.clear()
    assert status(tested.fmu.doStep, 0.0, H) == DISCARD  # still in initialisation mode
    for inst in (reference, tested):
        inst.fmu.exitInitializationMode()
    t = _drive(reference, kind, 0.0, 5)
    assert _drive(tested, kind, 0.0, 5) == t
    LOG.clear()
    assert status(tested.fmu.setupExperiment, None, 0.0) == ERROR
    assert status(tested.fmu.enterInitializationMode) == ERROR
    first, _ = _input_names(kind)
    tested.fmu.setReal([tested.ref[first]], [0.0])  # an input: still allowed while stepping
    assert status(tested.fmu.exitInitializationMode) == ERROR
    refusals = errors()
    for call in ("fmi2SetupExperiment", "fmi2EnterInitializationMode",
                 "fmi2ExitInitializationMode"):
        assert f"{call} refused in stepping" in refusals
    reference.fmu.setReal([reference.ref[first]], [0.0])
    assert tested.outputs() == reference.outputs()
    assert _drive(tested, kind, t, 3) == _drive(reference, kind, t, 3)
    assert tested.outputs() == reference.outputs()
    # after terminate: no step, no set
    tested.fmu.terminate()
    LOG.clear()
    assert status(tested.fmu.doStep, t + 3 * H, H) == DISCARD
    assert status(tested.fmu.setReal, [tested.ref[first]], [123.0]) == ERROR
    assert "after fmi2Terminate" in errors()
    assert tested.real(first) != 123.0
    assert status(tested.fmu.terminate) == ERROR and "fmi2Terminate refused" in errors()
    for inst in (reference, tested):
        inst.free()


@pytest.mark.parametrize("kind", KINDS)
def test_reset_after_stepping_gives_a_fresh_instance(kind, fmus, conformance_cache):
    """fmi2Reset after steps and terminate (pythonfmu 0.7 creates the Python slave anew): the
    instance initialises again and repeats a fresh instance's run bit for bit."""
    fresh = _start(kind, fmus[kind], conformance_cache, "fresh")
    used = _start(kind, fmus[kind], conformance_cache, "used")
    used.fmu.exitInitializationMode()
    _drive(used, kind, 0.0, 4)
    used.fmu.terminate()
    assert status(used.fmu.reset) == OK
    _initialise(used, kind, conformance_cache)
    for inst in (fresh, used):
        inst.fmu.exitInitializationMode()
    assert _drive(used, kind, 0.0, 3) == _drive(fresh, kind, 0.0, 3)
    assert used.outputs() == fresh.outputs()
    for inst in (fresh, used):
        inst.free()


def _variable(inst: Instance, **conditions: str) -> str:
    for v in inst.description.modelVariables:
        if all(getattr(v, key) == value for key, value in conditions.items()):
            return v.name
    raise LookupError(conditions)


@pytest.mark.parametrize("kind", KINDS)
def test_every_getter_and_setter_with_every_type_and_invalid_references(kind, fmus,
                                                                        conformance_cache):
    """Each fmi2Get/Set* on a variable of another type, on an unknown value reference, on an
    output and (while stepping) on a fixed parameter: fmi2Error, an error naming the variable
    and the setter to use, nothing set, instance still steps."""
    inst = _start(kind, fmus[kind], conformance_cache)
    fmu, ref = inst.fmu, inst.ref
    integer = _variable(inst, type="Integer", causality="parameter") if kind == "track" else \
        _variable(inst, type="Integer")
    real_parameter = _variable(inst, type="Real", causality="parameter")
    output = _variable(inst, type="Real", causality="output")
    before = {name: v for name, v in ((integer, fmu.getInteger([ref[integer]])[0]),
                                      (real_parameter, fmu.getReal([ref[real_parameter]])[0]))}
    LOG.clear()
    setters = {"Real": (fmu.setReal, 1.5), "Integer": (fmu.setInteger, 2),
               "Boolean": (fmu.setBoolean, True), "String": (fmu.setString, "x")}
    for setter_type, (setter, value) in setters.items():
        for name in (integer, real_parameter):
            if inst.type[name] != setter_type:
                assert status(setter, [ref[name]], [value]) == ERROR
                assert f"{name} (value reference {ref[name]}) is of type {inst.type[name]}: " \
                       f"set it with fmi2Set{inst.type[name]}" in errors()
        assert status(setter, [99999], [value]) == ERROR
        assert "value reference 99999 ignored: no such variable" in errors()
    assert fmu.getInteger([ref[integer]])[0] == before[integer]
    assert fmu.getReal([ref[real_parameter]])[0] == before[real_parameter]
    # getters: wrong type / unknown reference read a neutral value with an error logged
    LOG.clear()
    code, (real,) = raw_get(fmu, "Real", [ref[integer]])
    assert code == ERROR and math.isnan(real)
    assert raw_get(fmu, "Integer", [ref[real_parameter]]) == (ERROR, [0])
    assert raw_get(fmu, "Boolean", [99999]) == (ERROR, [0])
    assert raw_get(fmu, "String", [ref[real_parameter]]) == (ERROR, [b""])
    assert errors().count("read it with fmi2Get") == 3
    # the valid elements of a mixed call are read (and the call is still an error)
    code, values = raw_get(fmu, "Real", [ref[real_parameter], 99999])
    assert code == ERROR and values[0] == before[real_parameter] and math.isnan(values[1])
    # an output and a NaN parameter are refused
    LOG.clear()
    assert status(fmu.setReal, [ref[output]], [1.0]) == ERROR
    assert status(fmu.setReal, [ref[real_parameter]], [math.nan]) == ERROR
    assert f"{output} has causality output: it cannot be set" in errors()
    assert f"{real_parameter} = nan: a parameter must be finite" in errors()
    assert fmu.getReal([ref[real_parameter]])[0] == before[real_parameter]
    if kind == "track":  # a String parameter through fmi2SetReal (CoFmuPy's start values)
        assert status(fmu.setReal, [ref["subsoil"]], [0.0]) == ERROR
        assert fmu.getString([ref["subsoil"]])[0] == b"rigid"
    fmu.exitInitializationMode()
    LOG.clear()
    assert status(fmu.setReal, [ref[real_parameter]], [before[real_parameter] * 2]) == ERROR
    assert f"{real_parameter} is a fixed parameter: it cannot change after " \
           "fmi2ExitInitializationMode" in errors()
    assert fmu.getReal([ref[real_parameter]])[0] == before[real_parameter]
    assert _drive(inst, kind, 0.0, 2) == pytest.approx(2 * H)
    inst.free()


def test_failed_initialisation_returns_error_with_its_reason_and_can_be_corrected(
        fmus, conformance_cache):
    """An invalid parameter value that only the initialisation can judge (a negative unsprung
    mass, finite so the setter takes it): fmi2ExitInitializationMode returns fmi2Error with the
    reason logged, fmi2DoStep is discarded naming it; with the value corrected the exit succeeds
    and the run is bit-identical to an instance that never had the bad value."""
    reference = _start("vehicle", fmus["vehicle"], conformance_cache, "ref")
    tested = _start("vehicle", fmus["vehicle"], conformance_cache, "test")
    vr = tested.ref["unsprung_mass"]
    good = tested.real("unsprung_mass")
    LOG.clear()
    assert status(tested.fmu.setReal, [vr], [-1.0]) == OK
    assert status(tested.fmu.exitInitializationMode) == ERROR
    assert "initialisation failed: unsprung_mass = -1.0: must be > 0" in errors()
    assert status(tested.fmu.doStep, 0.0, H) == DISCARD
    assert status(tested.fmu.setReal, [vr], [good]) == OK
    for inst in (reference, tested):
        assert status(inst.fmu.exitInitializationMode) == OK
    assert _drive(tested, "vehicle", 0.0, 3) == _drive(reference, "vehicle", 0.0, 3)
    assert tested.outputs() == reference.outputs()
    for inst in (reference, tested):
        inst.free()


def test_with_logging_off_an_error_still_comes_with_its_reason(fmus):
    """loggingOn = fmi2False: pythonfmu 0.7 alone would send no message (and the shim could see
    no error); the shim keeps the real library logging, drops the info messages for the host
    and passes on the reason of each fmi2Error."""
    inst = Instance.__new__(Instance)
    inst.description = read_model_description(str(fmus["vehicle"]))
    inst.unzipped = extract(str(fmus["vehicle"]))
    inst.fmu = FMU2Slave(guid=inst.description.guid, unzipDirectory=inst.unzipped,
                         modelIdentifier=inst.description.coSimulation.modelIdentifier,
                         instanceName="quiet")
    LOG.clear()
    inst.fmu.instantiate(callbacks=CALLBACKS, loggingOn=False)
    inst.fmu.setupExperiment(startTime=0.0)  # the adapter logs its version (info) here
    assert status(inst.fmu.setReal, [99999], [1.0]) == ERROR
    assert [s for s, _ in LOG] == [ERROR]
    assert "value reference 99999 ignored: no such variable" in errors()
    inst.free()


_FMI2_CS_FUNCTIONS = (
    "fmi2GetTypesPlatform fmi2GetVersion fmi2SetDebugLogging fmi2Instantiate fmi2FreeInstance "
    "fmi2SetupExperiment fmi2EnterInitializationMode fmi2ExitInitializationMode fmi2Terminate "
    "fmi2Reset fmi2GetReal fmi2GetInteger fmi2GetBoolean fmi2GetString fmi2SetReal "
    "fmi2SetInteger fmi2SetBoolean fmi2SetString fmi2GetFMUstate fmi2SetFMUstate "
    "fmi2FreeFMUstate fmi2SerializedFMUstateSize fmi2SerializeFMUstate fmi2DeSerializeFMUstate "
    "fmi2GetDirectionalDerivative fmi2SetRealInputDerivatives fmi2GetRealOutputDerivatives "
    "fmi2DoStep fmi2CancelStep fmi2GetStatus fmi2GetRealStatus fmi2GetIntegerStatus "
    "fmi2GetBooleanStatus fmi2GetStringStatus"
).split()


@pytest.mark.parametrize("kind", KINDS_CAR_SLOW)
def test_built_fmu_holds_the_shim_and_pythonfmus_library_and_validates(kind, fmus, tmp_path):
    """The zip holds the shim as ``binaries/linux64/<id>.so`` exporting all 34 functions of the
    FMI 2.0 co-simulation API, pythonfmu's library byte for byte as ``<id>_pythonfmu.so``, and
    pythonfmu's win64 binary unchanged; ``fmpy validate`` reports no problem."""
    import ctypes

    identifier = read_model_description(str(fmus[kind])).coSimulation.modelIdentifier
    pythonfmu_binaries = package_directory("pythonfmu") / "resources" / "binaries"
    with zipfile.ZipFile(fmus[kind]) as archive:
        names = {n for n in archive.namelist() if n.startswith("binaries/")}
        assert names == {f"binaries/linux64/{identifier}.so",
                         f"binaries/linux64/{identifier}{STATUS_SHIM_SUFFIX}.so",
                         f"binaries/win64/{identifier}.dll"}
        assert archive.read(f"binaries/linux64/{identifier}{STATUS_SHIM_SUFFIX}.so") == (
            pythonfmu_binaries / "linux64" / "libpythonfmu-export.so").read_bytes()
        assert archive.read(f"binaries/win64/{identifier}.dll") == (
            pythonfmu_binaries / "win64" / "pythonfmu-export.dll").read_bytes()
        archive.extract(f"binaries/linux64/{identifier}.so", tmp_path)
    # Loading the shim alone loads nothing else (the real library is opened at the first call).
    shim = ctypes.CDLL(str(tmp_path / "binaries" / "linux64" / f"{identifier}.so"))
    assert [name for name in _FMI2_CS_FUNCTIONS if not hasattr(shim, name)] == []
    assert len(_FMI2_CS_FUNCTIONS) == 34
    assert validate(fmus[kind]) == []


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_discards_and_the_instance_recovers(kind, bad, fmus,
                                                             conformance_cache):
    """A non-finite input is taken; the next doStep returns fmi2Discard naming nothing
    changed, and with the input corrected the run goes on as if it had never been set."""
    reference = _start(kind, fmus[kind], conformance_cache, "ref")
    tested = _start(kind, fmus[kind], conformance_cache, "test")
    for inst in (reference, tested):
        inst.fmu.exitInitializationMode()
    t = _drive(reference, kind, 0.0, 2)
    _drive(tested, kind, 0.0, 2)
    first, _ = _input_names(kind)
    before = tested.outputs()
    tested.fmu.setReal([tested.ref[first]], [bad])
    LOG.clear()
    assert status(tested.fmu.doStep, t, H) == DISCARD
    assert tested.outputs() == before
    assert _drive(tested, kind, t, 2) == _drive(reference, kind, t, 2)
    assert tested.outputs() == reference.outputs()
    for inst in (reference, tested):
        inst.free()


@pytest.mark.parametrize("kind", KINDS)
def test_state_get_set_free_in_odd_orders(kind, fmus, conformance_cache):
    """States saved at two times, freed out of order, restored twice and after terminate: each
    restore reproduces the outputs at its time and the run from there bit for bit."""
    inst = _start(kind, fmus[kind], conformance_cache)
    fmu = inst.fmu
    early = fmu.getFMUstate()  # in initialisation mode
    fmu.exitInitializationMode()
    t1 = _drive(inst, kind, 0.0, 2)
    s1 = fmu.getFMUstate()
    out1 = inst.outputs()
    t2 = _drive(inst, kind, t1, 3)
    s2 = fmu.getFMUstate()
    out2 = inst.outputs()
    after2 = (_drive(inst, kind, t2, 2), inst.outputs())
    fmu.setFMUstate(s1)
    assert inst.outputs() == out1
    fmu.freeFMUstate(s1)  # freed while the instance runs from it
    assert _drive(inst, kind, t1, 3) == t2 and inst.outputs() == out2
    fmu.setFMUstate(s2)
    fmu.setFMUstate(s2)
    assert (_drive(inst, kind, t2, 2), inst.outputs()) == after2
    fmu.terminate()
    fmu.setFMUstate(s2)  # a stepping state restored after terminate: stepping again
    assert (_drive(inst, kind, t2, 2), inst.outputs()) == after2
    fmu.setFMUstate(early)  # back to initialisation mode: doStep refused until exit
    assert status(fmu.doStep, 0.0, H) == DISCARD
    fmu.exitInitializationMode()
    assert _drive(inst, kind, 0.0, 2) == t1 and inst.outputs() == out1
    fmu.freeFMUstate(early)
    fmu.freeFMUstate(s2)
    inst.free()


def test_instantiate_free_cycles_reproduce_the_run(fmus, conformance_cache):
    """Four instantiate/initialise/step/free cycles of every FMU in one process (the car and
    the bogie FMU share the vehicle core), with up to two live instances of each, give
    identical outputs."""
    results = []
    for cycle in range(4):
        instances = [_start(kind, fmus[kind], conformance_cache, f"{kind}{cycle}")
                     for kind in KINDS for _ in range(1 + cycle % 2)]
        row = []
        for inst, kind in zip(instances, [k for k in KINDS for _ in range(1 + cycle % 2)],
                              strict=True):
            inst.fmu.exitInitializationMode()
            _drive(inst, kind, 0.0, 3)
            row.append((kind, inst.outputs()))
            inst.fmu.terminate()
        for inst in instances:
            inst.free()
        results.append(sorted({(k, tuple(o)) for k, o in row}))
    assert all(r == results[0] for r in results)
    assert len(results[0]) == len(KINDS)


def _child(code: str, *args: object) -> list[str]:
    """Output lines of ``code`` run in a fresh Python that imports this module as ``t``.

    For what crashed a process with pythonfmu 0.7 (docs/hosts.md): a regression ends only the
    child, and the assertions are made on what it printed. The child imports the
    orchestrator's teardown workaround, as every railcosim host does (docs/hosts.md, "Teardown
    of pythonfmu 0.7 FMUs"): without it, the child of the in-process build test aborted at
    exit ("corrupted double-linked list") in 3 of 3 runs from some checkout paths (the
    heap layout at exit depends on them), after printing correct results.
    """
    prelude = f"import sys\nsys.path.insert(0, {str(Path(__file__).parent)!r})\n" \
              "import railcosim_orchestrator.teardown\n" \
              "import test_fmi_conformance as t\n"
    done = subprocess.run([sys.executable, "-c", prelude + code, *map(str, args)],
                          capture_output=True, text=True)
    assert done.returncode == 0, f"child ended with {done.returncode}:\n{done.stderr[-3000:]}"
    return done.stdout.splitlines()


def test_a_build_in_the_process_leaves_a_loaded_fmu_working(fmus, conformance_cache):
    """A track instance, then a vehicle FMU built in the same process, then a second track
    instance: the build keeps the adapter modules the loaded track script imported (the same
    module objects), and the second instance steps bit-identically to the first. pythonfmu
    0.7 executes the script again at each fmi2Instantiate; with the adapter removed from
    sys.modules by the build that second execution raised and fmi2Instantiate segfaulted."""
    lines = _child(
        "import json\n"
        "from railcosim.build.fmubuild import PROJECT_FMUS, build_fmu\n"
        "track, cache, out = t.Path(sys.argv[1]), t.Path(sys.argv[2]), sys.argv[3]\n"
        "def run():\n"
        "    inst = t._start('track', track, cache)\n"
        "    inst.fmu.exitInitializationMode()\n"
        "    t._drive(inst, 'track', 0.0, 3)\n"
        "    outputs = inst.outputs()\n"
        "    inst.fmu.terminate()\n"
        "    inst.free()\n"
        "    return outputs\n"
        "first = run()\n"
        "adapter = {n: id(m) for n, m in sys.modules.items()\n"
        "           if n.startswith('railcosim_fmus.fmi_adapter_')}\n"
        "spec = PROJECT_FMUS['vehicle']\n"
        "build_fmu(spec.script_path(), out, packages=spec.packages,\n"
        "          resource_files=spec.resource_files)\n"
        "kept = {n: id(sys.modules.get(n)) for n in adapter}\n"
        "print(json.dumps({'adapter': sorted(adapter), 'kept': kept == adapter,\n"
        "                  'same_run': run() == first}))\n",
        fmus["track"], conformance_cache, conformance_cache.parent / "vehicle_built_in_child")
    result = json.loads(lines[-1])
    assert any(name.endswith(".glue") for name in result["adapter"])
    assert result["kept"] and result["same_run"]


def test_callback_check_takes_the_same_adapter_from_a_second_import():
    """``fmi_callbacks`` of a second copy of the glue module (what pythonfmu's second execution
    of a script meets when the adapter was imported again) accepts the first copy's
    ``do_step``, and still refuses a class without it or with another function."""
    from pythonfmu import Fmi2Slave
    from railcosim_fmus.fmi_adapter import glue

    spec = importlib.util.spec_from_file_location(glue.__name__, glue.__file__)
    second = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(second)
    assert second.do_step is not glue.do_step

    class Slave(Fmi2Slave):
        do_step = glue.do_step

    assert second.fmi_callbacks(Slave) is Slave
    for body in ({}, {"do_step": lambda self, t, h: True}):
        with pytest.raises(TypeError, match="write 'do_step = adapter.do_step'"):
            second.fmi_callbacks(type("Other", (Fmi2Slave,), body))


@pytest.mark.parametrize("kind", KINDS_CAR_SLOW)
def test_free_right_after_instantiate_or_reset_with_the_log_empty(kind, fmus, conformance_cache):
    """fmi2FreeInstance straight after fmi2Instantiate, and after fmi2Reset, ends normally:
    nothing is left in pythonfmu's log queue then (the adapter announces itself in the first
    FMI call, exactly once per Python slave). A message queued at fmi2FreeInstance is passed
    by pythonfmu 0.7 to a logger it has already deleted (a segfault, see docs/hosts.md)."""
    lines = _child(
        "kind, path, cache = sys.argv[1], t.Path(sys.argv[2]), t.Path(sys.argv[3])\n"
        "def announced():\n"
        "    return sum(m.startswith('railcosim FMI adapter') for _, m in t.LOG)\n"
        "inst = t.Instance(path, 'bare')\n"
        "print('after instantiate', announced())\n"
        "inst.free()\n"
        "inst = t._start(kind, path, cache)\n"
        "print('after initialisation calls', announced())\n"
        "inst.fmu.exitInitializationMode()\n"
        "t._drive(inst, kind, 0.0, 2)\n"
        "inst.fmu.terminate()\n"
        "inst.fmu.reset()\n"
        "print('after reset', announced())\n"
        "inst.free()\n"
        "print('freed')\n",
        kind, fmus[kind], conformance_cache)
    assert lines == ["after instantiate 0", "after initialisation calls 1", "after reset 1",
                     "freed"]


@pytest.mark.slow
def test_two_adapter_versions_run_side_by_side(tmp_path: Path, vehicle_fmu: Path):
    """A track FMU built from a changed adapter and the vehicle FMU built from the project's
    one, loaded in one process: each runs its own glue (its own module, its own marker)."""
    source = package_directory("railcosim_fmus.fmi_adapter")
    changed = tmp_path / "fmi_adapter"
    shutil.copytree(source, changed, ignore=shutil.ignore_patterns("__pycache__"))
    glue = changed / "glue.py"
    marker = 'glue.info(f"railcosim FMI adapter {ADAPTER_NAME}")'
    assert marker in glue.read_text()
    glue.write_text(glue.read_text().replace(marker, 'glue.info(f"railcosim FMI adapter '
                                             '{ADAPTER_NAME} (test build)")'))
    # Built in a fresh process: this one has imported railcosim_fmus.track_ground from an FMU's
    # (since deleted) extracted folder, which the build would take as the source.
    build = (
        "import sys\n"
        "from railcosim.build.fmubuild import PROJECT_FMUS, build_fmu\n"
        "spec = PROJECT_FMUS['track_ground']\n"
        "print(build_fmu(spec.script_path(), sys.argv[1], packages=spec.packages,\n"
        "                resource_files=spec.resource_files, adapter=sys.argv[2]))\n"
    )
    done = subprocess.run([sys.executable, "-c", build, str(tmp_path / "track"), str(changed)],
                          capture_output=True, text=True, check=True)
    track = Path(done.stdout.strip().splitlines()[-1])
    ours, theirs = adapter_fingerprint(source), adapter_fingerprint(changed)
    assert ours != theirs
    # Loaded in a fresh process too: this one has imported railcosim_track_fmu already, and
    # pythonfmu uses the first imported script module for every later track FMU.
    load = (
        "import sys, os\n"
        "sys.path.insert(0, sys.argv[3])\n"
        "import test_fmi_conformance as t\n"
        "names = []\n"
        "for path, name in ((sys.argv[1], 'v'), (sys.argv[2], 't'), (sys.argv[1], 'v2')):\n"
        "    inst = t.Instance(t.Path(path), name)\n"
        "    inst.fmu.setupExperiment(startTime=0.0)  # pythonfmu passes on the log then\n"
        "    names.append(inst)\n"
        "for _, m in t.LOG:\n"
        "    if m.startswith('railcosim FMI adapter'):\n"
        "        print(m)\n"
        "sys.stdout.flush()\n"
        "os._exit(0)\n"
    )
    done = subprocess.run([sys.executable, "-c", load, str(vehicle_fmu), str(track),
                           str(Path(__file__).parent)], capture_output=True, text=True,
                          check=True)
    assert done.stdout.splitlines() == [
        f"railcosim FMI adapter railcosim_fmus.fmi_adapter_{ours}",
        f"railcosim FMI adapter railcosim_fmus.fmi_adapter_{theirs} (test build)",
        # a vehicle after the changed track
        f"railcosim FMI adapter railcosim_fmus.fmi_adapter_{ours}",
    ]
