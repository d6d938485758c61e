"""Coupled-simulation case files (TOML), validated with every problem reported at once.

Example (paths are relative to the case file)::

    [simulation]
    start_time = 0.0            # s (optional)
    stop_time = 1.0             # s

    [step]
    max_step = 1.0e-3           # s; also: min_step, initial_step, shrink_factor,
                                #          growth_factor, growth_after
    control = "fixed"           # or "error": step from the local error estimate, bounded
    error_tolerance = 1.0e-2    # by max_step; also safety_factor, min_ratio, max_ratio

    [coupling]                  # all optional, defaults of CouplingSettings
    coupling = "iterative"      # or "explicit"
    scheme = "gauss-seidel"     # or "jacobi"
    acceleration = "auto"       # or "newton", "iqn-ils", "aitken", "constant"
    max_iterations = 25
    initial_relaxation = 0.5
    reuse_steps = 2
    jacobian_interval = 1       # newton: read the FMUs' step Jacobians every N steps
    extrapolation_order = 2
    input_derivatives = false
    interface = ["contact[*]*"] # automatic connection by name (when no [[connection]])

    [[coupling.tolerance]]      # optional rules, first match wins
    unit = "N"                  # and/or pattern = "*.force"
    atol = 1.0e-3
    rtol = 1.0e-6

    [[fmu]]                     # in Gauss-Seidel order
    name = "vehicle"
    path = "vehicle.fmu"
    parameters = { speed = 55.0 }
    inputs = "step-mean"        # optional override of the input mode the FMU's model
                                # description implies: "end-of-step", "step-mean",
                                # "derivatives" (see railcosim_orchestrator.settings.INPUT_MODES)

    [[connection]]              # optional explicit list instead of `interface`
    from = "vehicle.contact[1].force"
    to = "track.contact[1].force"

    [output]
    directory = "results"       # results.csv, steps.csv, results.mat
    interval = 1.0e-3           # s, optional: report on this grid (steps are clipped)
    variables = ["vehicle.bogie.z"]
    mat = true
    progress = true
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from .connections import Connection
from .errors import CaseError
from .settings import INPUT_MODES, CouplingSettings, StepControl, ToleranceRule

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

_NUMBER = (int, float)

# allowed keys per table: name -> accepted python types
_SIMULATION = {"start_time": _NUMBER, "stop_time": _NUMBER}
_STEP = {"max_step": _NUMBER, "min_step": _NUMBER, "initial_step": _NUMBER,
         "shrink_factor": _NUMBER, "growth_factor": _NUMBER, "growth_after": (int,),
         "control": (str,), "error_tolerance": _NUMBER, "safety_factor": _NUMBER,
         "min_ratio": _NUMBER, "max_ratio": _NUMBER}
_COUPLING = {"coupling": (str,), "scheme": (str,), "acceleration": (str,),
             "max_iterations": (int,), "initial_relaxation": _NUMBER, "reuse_steps": (int,),
             "extrapolation_order": (int,), "input_derivatives": (bool,),
             "jacobian_interval": (int,), "interface": (list,), "tolerance": (list,)}
_TOLERANCE = {"pattern": (str,), "unit": (str,), "atol": _NUMBER, "rtol": _NUMBER,
              "error_atol": _NUMBER}
_FMU = {"name": (str,), "path": (str,), "parameters": (dict,), "inputs": (str,)}
_CONNECTION = {"from": (str,), "to": (str,)}
_OUTPUT = {"directory": (str,), "interval": _NUMBER, "variables": (list,), "mat": (bool,),
           "progress": (bool,)}
_TOP = {"simulation": (dict,), "step": (dict,), "coupling": (dict,), "fmu": (list,),
        "connection": (list,), "output": (dict,)}


@dataclass(frozen=True)
class Case:
    """A validated case: everything `railcosim_orchestrator.api.run` needs."""

    fmus: dict[str, Path]
    stop_time: float
    step_control: StepControl
    settings: CouplingSettings
    start_time: float = 0.0
    start_values: dict[str, dict[str, object]] = field(default_factory=dict)
    input_modes: dict[str, str] = field(default_factory=dict)
    connections: list[Connection] | None = None
    interface: tuple[str, ...] = ("*",)
    records: tuple[str, ...] = ()
    output_dir: Path | None = None
    output_interval: float | None = None
    write_mat: bool = True
    progress: bool = True


def _type_name(types: tuple[type, ...]) -> str:
    names = {int: "integer", float: "number", str: "string", bool: "true/false",
             list: "array", dict: "table"}
    return " or ".join(dict.fromkeys(names[t] for t in types))


def _check_table(table: Mapping, allowed: Mapping[str, tuple[type, ...]], where: str,
                 problems: list[str]) -> dict:
    """Known keys with the right type; unknown or mistyped keys become problems."""
    good = {}
    for key, value in table.items():
        if key not in allowed:
            problems.append(f"{where}: unknown key '{key}' (allowed: {', '.join(allowed)})")
            continue
        types = allowed[key]
        ok = isinstance(value, types) and not (isinstance(value, bool) and bool not in types)
        if not ok:
            problems.append(f"{where}.{key} = {value!r}: must be {_type_name(types)}")
            continue
        good[key] = float(value) if types == _NUMBER else value
    return good


def _build(factory, kwargs: dict, where: str, problems: list[str]):
    try:
        return factory(**kwargs)
    except (TypeError, ValueError) as error:
        problems.append(f"{where}: {error}")
        return None


def load_case(path: str | Path) -> Case:
    """Read and validate a TOML case; raise CaseError listing every problem."""
    path = Path(path)
    if path.is_dir():
        raise CaseError([f"{path} is a folder, not a case file"], str(path))
    if not path.is_file():
        raise CaseError([f"case file {path} does not exist"], str(path))
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as error:
        raise CaseError([f"not UTF-8 text (TOML files are UTF-8): {error}"], str(path)) from error
    except tomllib.TOMLDecodeError as error:
        raise CaseError([f"not valid TOML: {error}"], str(path)) from error
    return parse_case(data, path.parent, str(path))


def parse_case(data: Mapping, base: Path, name: str = "case") -> Case:
    """Validate a case given as a dict (paths relative to `base`)."""
    problems: list[str] = []
    top = _check_table(data, _TOP, "case", problems)
    simulation = _check_table(top.get("simulation", {}), _SIMULATION, "[simulation]", problems)
    if "stop_time" not in top.get("simulation", {}):
        problems.append("[simulation]: missing 'stop_time'")
    step = _check_table(top.get("step", {}), _STEP, "[step]", problems)
    step_control = None
    if "max_step" not in top.get("step", {}):
        problems.append("[step]: missing 'max_step'")
    elif "max_step" in step:
        step_control = _build(StepControl, step, "[step]", problems)

    coupling = dict(_check_table(top.get("coupling", {}), _COUPLING, "[coupling]", problems))
    interface = coupling.pop("interface", ["*"])
    if not all(isinstance(p, str) and p for p in interface):
        problems.append(f"[coupling].interface = {interface!r}: must be an array of "
                        "non-empty strings")
    rules = []
    for k, rule in enumerate(coupling.pop("tolerance", []), start=1):
        where = f"[[coupling.tolerance]] #{k}"
        if not isinstance(rule, dict):
            problems.append(f"{where}: must be a table")
            continue
        built = _build(ToleranceRule, _check_table(rule, _TOLERANCE, where, problems), where,
                       problems)
        if built is not None:
            rules.append(built)
    settings = _build(CouplingSettings, {**coupling, "tolerances": tuple(rules)},
                      "[coupling]", problems)

    fmus: dict[str, Path] = {}
    start_values: dict[str, dict[str, object]] = {}
    input_modes: dict[str, str] = {}
    entries = top.get("fmu", [])
    if not entries:
        problems.append("case: no [[fmu]] given (need at least two)")
    for k, entry in enumerate(entries, start=1):
        where = f"[[fmu]] #{k}"
        if not isinstance(entry, dict):
            problems.append(f"{where}: must be a table")
            continue
        fmu = _check_table(entry, _FMU, where, problems)
        for key in ("name", "path"):
            if key not in fmu:
                problems.append(f"{where}: missing '{key}'")
        if "name" not in fmu or "path" not in fmu:
            continue
        if fmu["name"] in fmus:
            problems.append(f"{where}: the name '{fmu['name']}' is used twice")
        fmu_path = (base / fmu["path"]).resolve()
        if not fmu_path.is_file():
            problems.append(f"{where} '{fmu['name']}': FMU file {fmu_path} does not exist")
        fmus[fmu["name"]] = fmu_path
        if "inputs" in fmu:
            if fmu["inputs"] in INPUT_MODES:
                input_modes[fmu["name"]] = fmu["inputs"]
            else:
                problems.append(f"{where}.inputs = {fmu['inputs']!r}: must be one of "
                                f"{', '.join(INPUT_MODES)}")
        parameters = fmu.get("parameters", {})
        bad = [key for key, value in parameters.items()
               if not isinstance(value, (bool, int, float, str))]
        for key in bad:
            problems.append(f"{where}.parameters.{key}: must be a number, true/false or a "
                            "string")
        start_values[fmu["name"]] = {k: v for k, v in parameters.items() if k not in bad}

    connections = None
    if "connection" in top:
        connections = []
        for k, entry in enumerate(top["connection"], start=1):
            where = f"[[connection]] #{k}"
            if not isinstance(entry, dict):
                problems.append(f"{where}: must be a table")
                continue
            conn = _check_table(entry, _CONNECTION, where, problems)
            if "from" not in conn or "to" not in conn:
                problems.append(f"{where}: needs 'from' and 'to'")
                continue
            built = _build(Connection.parse, {"source": conn["from"], "target": conn["to"]},
                           where, problems)
            if built is not None:
                connections.append(built)

    output = _check_table(top.get("output", {}), _OUTPUT, "[output]", problems)
    records = output.get("variables", [])
    if not all(isinstance(v, str) and "." in v for v in records):
        problems.append(f"[output].variables = {records!r}: must be an array of "
                        "'fmu.variable' strings")
    interval = output.get("interval")
    if interval is not None and not interval > 0:
        problems.append(f"[output].interval = {interval!r}: must be > 0")

    if problems:
        raise CaseError(problems, name)
    assert step_control is not None  # else a problem was listed above
    return Case(
        fmus=fmus,
        stop_time=simulation["stop_time"],
        start_time=simulation.get("start_time", 0.0),
        step_control=step_control,
        settings=settings,
        start_values={k: v for k, v in start_values.items() if v},
        input_modes=input_modes,
        connections=connections,
        interface=tuple(interface),
        records=tuple(records),
        output_dir=(base / output["directory"]).resolve() if "directory" in output else None,
        output_interval=interval,
        write_mat=output.get("mat", True),
        progress=output.get("progress", True),
    )
