"""Cases of ``railcosim run``: the orchestrator's TOML case format plus the paper's defaults.

A railcosim case is an ordinary co-simulation case (``orchestrator.case``: ``[simulation]``,
``[step]``, ``[coupling]``, ``[[fmu]]``, ``[output]``) in which anything left out takes the
value of the default paper case (Section 4 of the seed paper: an X2000 bogie at 200 km/h over
100 sleeper bays on stiff subsoil with the default irregularity, probes at sleeper 30):

* tables are merged key by key over the default case; arrays (``variables``, ``interface``,
  ``[[coupling.tolerance]]``) replace the default's;
* ``[[fmu]]``: the case couples the project's two FMUs, instances ``track`` and ``vehicle``
  (in this Gauss-Seidel order). An entry named ``vehicle`` or ``track`` WITHOUT a ``path`` is
  the project's FMU (built if needed, :mod:`railcosim.project_fmus`) and its ``parameters``
  are merged over the default case's; an entry with a path replaces the default one and is
  taken as written. The FMUs are the case's entries in their order, followed by the default
  ones it does not name (so a case that only sets ``subsoil = "soft"`` on ``track`` still has
  the vehicle);
* the track's ``initial_speed`` defaults to the vehicle's ``speed``, a relative
  ``irregularity`` file path is relative to the case file (as FMU paths are), and the outputs
  the summary and the plots need are always recorded.

The result of the merge is a complete orchestrator case: :func:`load_run_case` writes it to
the results folder (``case.toml``), where ``railcosim cosim`` and ``railcosim reference``
take it as it is.

Validation, with every problem reported at once as ``orchestrator.errors.CaseError``:

1. keys, types of the case tables and missing files: the orchestrator's case loader;
2. names and types of the FMU parameters: against the FMU's own modelDescription.xml;
3. values (ranges, choices, the irregularity file, wheels on the track and on the profile,
   probe points): :func:`railcosim.reference.case.case_from_cosim`, which sets the parameters
   through the FMU cores' own setters and builds their validated parameter objects in-process.
   The parameter mapping therefore exists once, in the FMU cores.

Built-in cases (:data:`BUILTIN_CASES`): ``paper-<subsoil>-<irregular|smooth>`` for the
paper's four runs and ``ci-<subsoil>-<irregular|smooth>``, CI-sized versions (30 bays, probes
at sleeper 15, a 0.16 s run).
"""

from __future__ import annotations

import copy
import difflib
import json
import math
import re
import sys
import textwrap
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from orchestrator.case import Case, parse_case
from orchestrator.errors import CaseError

from .project_fmus import FMU_INSTANCE_NAMES, ensure_project_fmus

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "BUILTIN_CASES",
    "DEFAULT_CASE",
    "REQUIRED_RECORDS",
    "RunCase",
    "builtin_case_data",
    "case_file_text",
    "load_run_case",
    "merge_defaults",
    "toml_text",
]

PAPER_SPEED = 200.0 / 3.6
"""Train speed of the paper's runs, 200 km/h (m/s)."""

DEFAULT_CASE = "paper-stiff-irregular"
"""The case ``railcosim run`` runs without an argument."""

REQUIRED_RECORDS: tuple[str, ...] = (
    "track.probe.rail_at_sleeper.z",
    "track.probe.sleeper.z",
    "track.probe.sleeper.az",
    "track.probe.soil_surface.z",
    "track.contact[1].irregularity",
    "track.contact[2].irregularity",
    "track.contact[1].rail_deflection",
    "track.contact[2].rail_deflection",
)
"""Track outputs recorded in every railcosim run (with the instance name of the project's
track FMU in place of 'track'); the contact forces and positions are interface variables and
recorded anyway."""

# The paper case in the orchestrator's format, without the FMU paths. Only values that differ
# from the FMUs' own defaults are set here; the FMU defaults are Table 1 and Section 4.
_PAPER: dict[str, Any] = {
    "simulation": {"start_time": 0.0, "stop_time": 0.4},
    "step": {"max_step": 1.0e-4},
    "coupling": {
        "interface": ["contact[*].*"],
        "tolerance": [{"unit": "N", "atol": 1.0e-3, "rtol": 1.0e-6}],
    },
    "fmu": [
        # Track first: with Gauss-Seidel the master then iterates only the track's inputs
        # (wheel positions, which are prescribed, and forces): 3.3 passes per step against
        # 4.4 with the vehicle first (measured on this case).
        {"name": "track", "parameters": {
            "subsoil": "stiff", "bays": 100, "irregularity": "default",
            "probe_sleeper": 30, "probe_rail_x": 19.5, "probe_soil_x": 19.175,
        }},
        # 9.0023 m, not 9.0: at 55.556 m/s and outputs every 1e-4 s a start at 9.0 m puts a
        # wheel exactly on a rail node (a sleeper) at some output times, where the rail slope
        # and rail_vz jump and the sleeper acceleration of the modal and the FE model differ
        # by 1-2 % (the FE moving load's slope jump there excites rail modes far above the
        # modal cut-off; docs/reference.md); 2.3 mm later every crossing falls between outputs
        {"name": "vehicle", "parameters": {"speed": PAPER_SPEED,
                                           "first_wheel_position": 9.0023}},
    ],
    "output": {"interval": 1.0e-4, "variables": list(REQUIRED_RECORDS), "mat": True,
               "progress": True},
}

# CI size: 30 bays (19.5 m), probes at sleeper 15 (9.425 m), wheels from 5.5023 m and 2.6023 m
# to 14.4 m and 11.5 m, so both pass sleeper 15 and stay 2.6 m or more from the track ends (the
# 2.3 mm past 5.5 m keep the rail-node crossings off the output times, as in the paper case).
_CI: dict[str, Any] = {
    "simulation": {"stop_time": 0.16},
    "fmu": [
        {"name": "track", "parameters": {"bays": 30, "probe_sleeper": 15,
                                         "probe_rail_x": 9.75, "probe_soil_x": 9.425}},
        {"name": "vehicle", "parameters": {"first_wheel_position": 5.5023}},
    ],
}

_DESCRIPTIONS = {
    "paper": "the seed paper's Section 4 run: X2000 bogie at 200 km/h over a 100-bay track, "
             "probes at sleeper 30",
    "ci": "CI-sized version of the paper's run: 30 bays, probes at sleeper 15, 0.16 s",
}


def _variant(size: str, subsoil: str, irregular: bool) -> dict[str, Any]:
    data = copy.deepcopy(_PAPER)
    if size == "ci":
        data = merge_defaults(_CI, data)
    track = data["fmu"][0]["parameters"]
    track["subsoil"] = subsoil
    track["irregularity"] = "default" if irregular else "none"
    return data


BUILTIN_CASES: dict[str, str] = {
    f"{size}-{subsoil}-{kind}": (
        f"{_DESCRIPTIONS[size]}; {subsoil} subsoil; "
        + ("with the default irregularity (6 mm peak)" if kind == "irregular"
           else "smooth rail (no irregularity)"))
    for size in ("paper", "ci") for subsoil in ("stiff", "soft")
    for kind in ("irregular", "smooth")
}
"""Built-in case name -> what it is."""


def builtin_case_data(name: str = DEFAULT_CASE) -> dict[str, Any]:
    """The TOML-shaped data of a built-in case (a fresh copy)."""
    if name not in BUILTIN_CASES:
        raise CaseError([f"unknown built-in case {name!r}; built-in cases: "
                         f"{', '.join(BUILTIN_CASES)}"], name)
    size, subsoil, kind = name.split("-")
    return _variant(size, subsoil, kind == "irregular")


# --------------------------------------------------------------------------------------------
# Merging over the defaults
# --------------------------------------------------------------------------------------------

def _merge_tables(user: Mapping[str, Any], default: Mapping[str, Any]) -> dict[str, Any]:
    merged = copy.deepcopy(dict(default))
    for key, value in user.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = _merge_tables(value, merged[key])
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def merge_defaults(user: Mapping[str, Any], defaults: Mapping[str, Any]) -> dict[str, Any]:
    """``user`` case data over ``defaults`` (see the module docstring for the rules).

    Values of the wrong kind are kept as the user wrote them, so that the case loader reports
    them; nothing is validated here.
    """
    merged = _merge_tables({k: v for k, v in user.items() if k != "fmu"},
                           {k: v for k, v in defaults.items() if k != "fmu"})
    default_fmus = {entry["name"]: entry for entry in defaults.get("fmu", [])}
    if "fmu" not in user:
        merged["fmu"] = copy.deepcopy(defaults.get("fmu", []))
        return merged
    entries = user["fmu"]
    if not isinstance(entries, list):
        merged["fmu"] = copy.deepcopy(entries)
        return merged
    merged["fmu"] = []
    named = set()
    for entry in entries:
        base = default_fmus.get(entry.get("name")) if isinstance(entry, Mapping) else None
        if base is not None:
            named.add(entry["name"])
        if base is not None and "path" not in entry:
            merged["fmu"].append(_merge_tables(entry, base))
        else:
            merged["fmu"].append(copy.deepcopy(entry))
    merged["fmu"].extend(copy.deepcopy(entry) for name, entry in default_fmus.items()
                         if name not in named)
    return merged


def _project_entries(data: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Instance name -> [[fmu]] entry, for the entries that are project FMUs (no path)."""
    found = {}
    for entry in data.get("fmu", []) if isinstance(data.get("fmu"), list) else []:
        if isinstance(entry, dict) and entry.get("name") in FMU_INSTANCE_NAMES \
                and "path" not in entry:
            found[entry["name"]] = entry
    return found


def _complete(data: dict[str, Any], base: Path) -> None:
    """Derived defaults: track initial_speed, irregularity path, required records."""
    entries = _project_entries(data)
    track = entries.get("track")
    if track is not None and isinstance(track.get("parameters"), dict):
        parameters = track["parameters"]
        vehicle = entries.get("vehicle", {}).get("parameters", {})
        speed = vehicle.get("speed", PAPER_SPEED) if isinstance(vehicle, dict) else None
        if "initial_speed" not in parameters and isinstance(speed, (int, float)) \
                and not isinstance(speed, bool):
            parameters["initial_speed"] = float(speed)
        source = parameters.get("irregularity")
        if isinstance(source, str) and source.strip().lower() not in ("", "none", "default"):
            path = Path(source)
            parameters["irregularity"] = str(path if path.is_absolute() else
                                             (base / path).resolve())
    output = data.get("output")
    if track is not None and isinstance(output, dict) and \
            isinstance(output.get("variables", []), list):
        wanted = [name.replace("track.", f"{track['name']}.", 1) for name in REQUIRED_RECORDS]
        output["variables"] = list(dict.fromkeys([*output.get("variables", []), *wanted]))


# --------------------------------------------------------------------------------------------
# The validated case
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RunCase:
    """A validated railcosim case.

    Attributes:
        name: the built-in name or the case file's stem.
        source: the case file, or 'built-in'.
        data: the complete case as run (orchestrator format, absolute FMU paths).
        cosim: the orchestrator's case (``orchestrator.case.Case``).
        problem: the physics of the run as the reference solvers see it
            (``railcosim.reference.case.ReferenceCase``: vehicle and track parameters, speed,
            irregularity, probes, instance names).
    """

    name: str
    source: str
    data: dict[str, Any]
    cosim: Case
    problem: Any

    @property
    def vehicle_name(self) -> str:
        """Instance name of the project's vehicle FMU in this case."""
        return self.problem.instance_names[0]

    @property
    def track_name(self) -> str:
        """Instance name of the project's track-ground FMU in this case."""
        return self.problem.instance_names[1]

    @property
    def irregular(self) -> bool:
        """True if the rail has an irregularity profile."""
        return self.problem.surface.profile is not None

    @property
    def subsoil_label(self) -> str:
        """'rigid' or the bottom subsoil layer's Young's modulus, e.g. 'E = 1.2e+09 Pa'."""
        track = self.problem.track
        if not track.subsoil.enabled:
            return "rigid"
        modulus = track.subsoil.layers[-1].youngs_modulus
        return f"E = {modulus:.3g} Pa"

    def toml(self) -> str:
        """The complete case as TOML (what ``case.toml`` in the results folder holds)."""
        return toml_text(self.data, header=[
            f"railcosim case '{self.name}' as run (source: {self.source}).",
            "Complete orchestrator case: railcosim cosim / railcosim reference take it as is."])


_TYPE_CHECKS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "Real": (lambda v: isinstance(v, (int, float)) and not isinstance(v, bool), "a number"),
    "Integer": (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    "Enumeration": (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    "Boolean": (lambda v: isinstance(v, bool), "true or false"),
    "String": (lambda v: isinstance(v, str), "a string"),
}


def _check_parameter_types(case: Case, problems: list[str]) -> dict[str, dict[str, object]]:
    """Check every FMU parameter's name and type against the FMU's modelDescription.xml;
    return the start values that passed."""
    from fmpy import read_model_description

    good: dict[str, dict[str, object]] = {}
    for fmu_name, path in case.fmus.items():
        values = case.start_values.get(fmu_name, {})
        if not values:
            continue
        variables = {v.name: v for v in read_model_description(str(path)).modelVariables}
        settable = [n for n, v in variables.items() if v.causality == "parameter"]
        good[fmu_name] = {}
        for key, value in values.items():
            where = f"[[fmu]] '{fmu_name}'.parameters.{key}"
            variable = variables.get(key)
            if variable is None or variable.causality != "parameter":
                close = difflib.get_close_matches(key, settable, n=3)
                hint = f" (did you mean {', '.join(close)}?)" if close else ""
                problems.append(f"{where}: unknown parameter of FMU {path.name}{hint}; "
                                f"parameters: {', '.join(settable)}")
                continue
            check, kind = _TYPE_CHECKS.get(variable.type, (lambda v: True, ""))
            if not check(value):
                unit = variable.unit or (variable.declaredType.unit
                                         if variable.declaredType is not None else None)
                problems.append(f"{where} = {value!r}: wrong type, must be {kind}"
                                + (f" (in {unit})" if unit else ""))
                continue
            if variable.type == "Real" and not math.isfinite(value):
                problems.append(f"{where} = {value!r}: must be a finite number")
                continue
            good[fmu_name][key] = value
    return good


def _isolated_value_problems(case: Case, values: Mapping[str, Mapping[str, object]],
                             problems: list[str]) -> dict[str, dict[str, object]]:
    """Range check of each model parameter of the project FMUs on its own (the others at
    their defaults), through the FMU cores: the cores stop at the first bad field, and a case
    with several should hear of all of them. Returns the values that passed."""
    from fmpy import read_model_description

    from fmus.track_ground.fmu_core import MODEL_PARAMETER_NAMES, TrackFmuCore, model_parameters
    from fmus.vehicle.fmu_core import VehicleFmuCore
    from railcosim.reference.case import TRACK_MODEL_NAME, VEHICLE_MODEL_NAME

    good = {name: dict(v) for name, v in values.items()}
    for fmu_name, path in case.fmus.items():
        given = values.get(fmu_name, {})
        model = read_model_description(str(path)).modelName
        for key, value in given.items():
            try:
                if model == TRACK_MODEL_NAME and key in MODEL_PARAMETER_NAMES:
                    core = TrackFmuCore()
                    core.set_parameter(key, value)
                    model_parameters({key: core.parameter_values()[key]})
                elif model == VEHICLE_MODEL_NAME:
                    core = VehicleFmuCore()
                    setter = {spec.name: setter for spec, _, setter in core.variables()}[key]
                    setter(value)
                    core.parameters()
            except (TypeError, ValueError) as error:
                problems.append(f"[[fmu]] '{fmu_name}'.parameters.{key} = {value!r}: {error}")
                del good[fmu_name][key]
    return good


def _read(source: str | Path | None) -> tuple[str, str, dict[str, Any], Path]:
    """(name, source text, user data, base folder) of a case argument."""
    if source is None:
        source = DEFAULT_CASE
    text = str(source)
    if text in BUILTIN_CASES:
        return text, "built-in", builtin_case_data(text), Path.cwd()
    path = Path(source)
    if path.suffix.lower() != ".toml" and not path.exists():
        raise CaseError([f"{text!r} is neither a case file nor a built-in case; built-in "
                         f"cases: {', '.join(BUILTIN_CASES)}"], text)
    if not path.is_file():
        raise CaseError([f"case file {path} does not exist"], text)
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise CaseError([f"not valid TOML: {error}"], text) from error
    return path.stem, str(path), data, path.resolve().parent


def load_run_case(
    source: str | Path | None = None,
    *,
    fmu_dir: str | Path | None = None,
    fmu_paths: Mapping[str, str | Path] | None = None,
    log: Callable[[str], None] | None = None,
) -> RunCase:
    """Read, complete and validate a railcosim case.

    Args:
        source: a TOML case file, the name of a built-in case, or None for
            :data:`DEFAULT_CASE`.
        fmu_dir: folder of the project FMUs built on demand (default:
            :func:`railcosim.project_fmus.default_fmu_dir`).
        fmu_paths: use these FMUs for the project's instances instead ({'vehicle': path,
            'track': path}); nothing is built then.
        log: receives a line for every FMU built.

    Raises:
        CaseError: every problem found, each naming the key, the value and what is allowed.
    """
    name, where, user, base = _read(source)
    defaults = builtin_case_data(DEFAULT_CASE)
    data = merge_defaults(user, defaults) if where != "built-in" else user
    _complete(data, base)
    project = _project_entries(data)
    if project:
        given = {k: Path(v) for k, v in (fmu_paths or {}).items()}
        missing = [FMU_INSTANCE_NAMES[k] for k in project if k not in given]
        built = ensure_project_fmus(fmu_dir, missing, log=log) if missing else {}
        for instance, entry in project.items():
            path = given.get(instance) or built[FMU_INSTANCE_NAMES[instance]]
            entry["path"] = str(Path(path).resolve())
    cosim = parse_case(data, base, where)  # keys, table types, files

    from railcosim.reference.case import CaseDefinitionError, case_from_cosim

    problems: list[str] = []
    good = _check_parameter_types(cosim, problems)
    good = _isolated_value_problems(cosim, {**cosim.start_values, **good}, problems)
    # the combined checks (wheels on the track and the profile, probes, irregularity file)
    # on the values that passed, so that each problem is reported once
    checked = replace(cosim, start_values=good)
    try:
        problem = case_from_cosim(checked, where)
    except CaseDefinitionError as error:
        problems.extend(error.problems)
        problem = None
    if problems:
        raise CaseError(problems, where)
    # the orchestrator resolved the FMU paths; keep them absolute in the data as run
    for entry in data["fmu"]:
        entry["path"] = str(cosim.fmus[entry["name"]])
    return RunCase(name=name, source=where, data=data, cosim=cosim, problem=problem)


# --------------------------------------------------------------------------------------------
# TOML output
# --------------------------------------------------------------------------------------------

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(key: str) -> str:
    return key if _BARE_KEY.match(key) else json.dumps(key)


def _float(value: float) -> str:
    """Shortest text that reads back as ``value``; powers of ten as in 8.0e7, not 80000000.0."""
    if not math.isfinite(value):
        raise ValueError(f"{value!r} cannot be written to TOML")
    text = repr(value)
    if value == 0.0 or 1e-3 <= abs(value) < 1e5:
        return text
    for digits in range(17):
        mantissa, _, exponent = f"{value:.{digits}e}".partition("e")
        if float(f"{mantissa}e{exponent}") == value:
            break
    if "." not in mantissa:
        mantissa += ".0"
    return f"{mantissa}e{int(exponent)}"


def _comment_lines(text: str) -> list[str]:
    return [f"# {line}" for paragraph in text.splitlines()
            for line in (textwrap.wrap(paragraph, 96) or [""])]


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return _float(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        text = "[" + ", ".join(_value(v) for v in value) + "]"
        if len(text) <= 80:
            return text
        return "[\n" + "".join(f"    {_value(v)},\n" for v in value) + "]"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"{value!r} ({type(value).__name__}) cannot be written to TOML")


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, Mapping) for v in value)


def _emit(path: tuple[str, ...], table: Mapping[str, Any], lines: list[str], array: bool,
          comments: Mapping[tuple[str, ...], str]) -> None:
    header = ".".join(_key(p) for p in path)
    if path:
        lines.append("")
        if path in comments:
            lines.extend(_comment_lines(comments[path]))
        lines.append(f"[[{header}]]" if array else f"[{header}]")
    nested = []
    for key, value in table.items():
        if isinstance(value, Mapping) or _is_table_array(value):
            nested.append((key, value))
            continue
        comment = comments.get((*path, key))
        if comment:
            lines.extend(_comment_lines(comment))
        lines.append(f"{_key(key)} = {_value(value)}")
    for key, value in nested:
        if isinstance(value, Mapping):
            _emit((*path, key), value, lines, False, comments)
        else:
            for item in value:
                _emit((*path, key), item, lines, True, comments)


def toml_text(data: Mapping[str, Any], header: list[str] | None = None,
              comments: Mapping[tuple[str, ...], str] | None = None) -> str:
    """TOML text of case data (tables, arrays of tables, scalars, arrays of scalars).

    ``comments`` maps a key path, e.g. ``("simulation", "stop_time")`` or ``("fmu",)``, to a
    comment written above the key or table header. Paths inside arrays of tables omit the
    index, so the comment of ``("fmu", "parameters", "speed")`` goes to every ``speed``.
    """
    lines = [line for text in header or [] for line in _comment_lines(text)]
    _emit((), data, lines, False, comments or {})
    return "\n".join(lines).lstrip("\n") + "\n"


def case_file_text(name: str = DEFAULT_CASE) -> str:
    """A complete, commented case file for the built-in case ``name``: every parameter of both
    FMUs with its value, unit and meaning (taken from the FMU cores' variable tables)."""
    from fmus.track_ground.fmu_core import TrackFmuCore
    from fmus.vehicle.fmu_core import VehicleFmuCore

    data = builtin_case_data(name)
    _complete(data, Path.cwd())
    cores = {"vehicle": VehicleFmuCore(2), "track": TrackFmuCore(2)}
    comments: dict[tuple[str, ...], str] = {}
    for entry in data["fmu"]:
        given = entry["parameters"]
        complete: dict[str, Any] = {}
        for spec, getter, _ in cores[entry["name"]].variables():
            if spec.causality != "parameter" or spec.name == "cache_directory":
                continue
            complete[spec.name] = given.get(spec.name, getter())
            comments[("fmu", "parameters", f"{entry['name']}:{spec.name}")] = \
                f"[{spec.unit or '-'}] {spec.description}"
        entry["parameters"] = complete
    lines = [
        f"railcosim case '{name}': {BUILTIN_CASES[name]}.",
        _run_geometry(data),
        "Generated by railcosim.runcase.case_file_text; run it with `railcosim run FILE`.",
        "Format: an orchestrator case (see `railcosim cosim`) plus defaults. Anything left out",
        f"takes the value of the built-in case '{DEFAULT_CASE}'; an [[fmu]] named 'vehicle' or",
        "'track' without a path is the project's FMU, built if needed. Units in [brackets];",
        "speed 55.555... m/s = 200 km/h.",
    ]
    return _commented_case(data, lines, comments)


def _run_geometry(data: Mapping[str, Any]) -> str:
    """One sentence on where the wheels run in a complete built-in case."""
    from fmus.track_ground.fmu_core import model_parameters

    entries = {entry["name"]: entry["parameters"] for entry in data["fmu"]}
    track, vehicle = entries["track"], entries["vehicle"]
    params, _ = model_parameters({"bays": track["bays"], "subsoil": track["subsoil"]})
    k = track["probe_sleeper"]
    x_k = params.sleeper_position(k)
    duration = data["simulation"]["stop_time"] - data["simulation"]["start_time"]
    first = vehicle["first_wheel_position"]
    second = first - vehicle["wheelbase"]
    travel = vehicle["speed"] * duration
    clear = min(second, params.track_length - first - travel)
    return (f"Run: the wheels go from x = {first:g} m and {second:g} m to "
            f"{first + travel:.1f} m and {second + travel:.1f} m of the "
            f"{params.track_length:g} m track, passing sleeper {k} (x = {x_k:g} m) at "
            f"t = {(x_k - first) / vehicle['speed']:.3f} s and "
            f"{(x_k - second) / vehicle['speed']:.3f} s and staying {clear:.1f} m or more "
            "from the track ends.")


_TABLE_COMMENTS: dict[tuple[str, ...], str] = {
    ("simulation", "start_time"): "[s] start of the simulated interval",
    ("simulation", "stop_time"): "[s] end of the simulated interval",
    ("step", "max_step"): "[s] communication step (the master halves it on rejection)",
    ("coupling", "interface"): "[-] inputs fed by the same-named outputs of the other FMU",
    ("coupling", "tolerance", "unit"): "[-] the rule applies to variables in this unit",
    ("coupling", "tolerance", "atol"): "[N] absolute tolerance of the interface iteration",
    ("coupling", "tolerance", "rtol"): "[-] relative tolerance of the interface iteration",
    ("fmu", "name"): "[-] instance name (vehicle/track without a path: the project's FMU)",
    ("output", "interval"): "[s] output grid (steps are clipped to it)",
    ("output", "variables"): "[-] outputs recorded besides the interface variables",
    ("output", "mat"): "[-] also write results.mat",
    ("output", "progress"): "[-] show a progress bar",
}


def _commented_case(data: Mapping[str, Any], header: list[str],
                    parameter_comments: Mapping[tuple[str, ...], str]) -> str:
    """Case text with the table comments and, per FMU, its parameters' comments."""
    lines = [line for text in header for line in _comment_lines(text)]
    for key, value in data.items():
        if key == "fmu":
            for entry in value:
                comments = dict(_TABLE_COMMENTS)
                for (group, sub, qualified), text in parameter_comments.items():
                    fmu, _, parameter = qualified.partition(":")
                    if fmu == entry["name"]:
                        comments[(group, sub, parameter)] = text
                part: list[str] = []
                _emit(("fmu",), entry, part, True, comments)
                lines.extend(part)
        else:
            part = []
            _emit((key,), value, part, False, _TABLE_COMMENTS)
            lines.extend(part)
    return "\n".join(lines) + "\n"
