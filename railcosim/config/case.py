"""Loading a case of ``railcosim run``: the orchestrator's TOML case format plus the paper's
defaults, completed and validated.

A railcosim case is an ordinary co-simulation case (``railcosim_orchestrator.case``:
``[simulation]``, ``[step]``, ``[coupling]``, ``[[fmu]]``, ``[output]``) in which anything left out
takes the value of the default paper case (Section 4 of the seed paper: an X2000 bogie at 200 km/h
over 100 sleeper bays on stiff subsoil with the default irregularity, probes at sleeper 30):

* tables are merged key by key over the default case; arrays (``variables``, ``interface``,
  ``[[coupling.tolerance]]``) replace the default's;
* ``[[fmu]]``: the case couples the project's two FMUs, instances ``track`` and ``vehicle``
  (in this Gauss-Seidel order). An entry named ``vehicle`` or ``track`` WITHOUT a ``path`` is
  the project's FMU (built if needed, :mod:`railcosim.build.project_fmus`) and its ``parameters``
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

Validation, with every problem reported at once as ``railcosim_orchestrator.errors.CaseError``:

1. keys, types of the case tables and missing files: the orchestrator's case loader;
2. names and types of the FMU parameters: against the FMU's own modelDescription.xml;
3. values of the project FMUs' parameters (ranges, choices), on the model's own dataclasses
   without an FMU instance (:mod:`railcosim.config.schema`): the FMU parameters are
   generated from the same dataclasses (``railcosim_fmus.track_ground.fmu_parameters``), so
   the mapping exists once;
4. what needs the model (the irregularity file, wheels on the track and on the profile, probe
   points), on the same dataclasses built from the values that passed, again without an FMU
   instance: :func:`railcosim.reference.case.case_from_cosim` for one project vehicle,
   :func:`railcosim.config.train.train_problem` otherwise (both read the track side with
   :func:`railcosim.reference.case.read_track`).

Built-in cases (:data:`BUILTIN_CASES`): ``paper-<subsoil>-<irregular|smooth>`` for the
paper's four runs and ``ci-<subsoil>-<irregular|smooth>``, CI-sized versions (30 bays, probes
at sleeper 15, a 0.16 s run).
"""

from __future__ import annotations

import difflib
import math
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from railcosim_orchestrator.case import Case, parse_case
from railcosim_orchestrator.errors import CaseError

from railcosim.build.project_fmus import (
    FMU_INSTANCE_NAMES,
    ensure_project_fmu,
    ensure_project_fmus,
)

from .builtin import BUILTIN_CASES, DEFAULT_CASE, PAPER_SPEED, REQUIRED_RECORDS, builtin_case_data
from .merge import merge_defaults
from .toml_writer import toml_text
from .train import Wheel, case_wheels, expand_train, train_problem

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["RunCase", "complete_case", "load_run_case"]


def _project_entries(data: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Instance name -> [[fmu]] entry, for the entries that are project FMUs (no path)."""
    found = {}
    for entry in data.get("fmu", []) if isinstance(data.get("fmu"), list) else []:
        if isinstance(entry, dict) and entry.get("name") in FMU_INSTANCE_NAMES \
                and "path" not in entry:
            found[entry["name"]] = entry
    return found


def _drop_shadowed_defaults(user: Mapping[str, Any], defaults: dict[str, Any]) -> None:
    """A user's track parameter under a structured name replaces the default's under the
    legacy name (and the other way round) instead of clashing with it."""
    from .schema import drop_shadowed, flatten_parameters

    users = _project_entries(user)
    track = users.get("track")
    if track is not None and isinstance(track.get("parameters"), dict):
        # nested tables ([fmu.parameters.rail], [[fmu.parameters.subsoil.layers]]) as the
        # structured names they stand for
        track["parameters"] = flatten_parameters(track["parameters"])
    for entry in defaults.get("fmu", []):
        mine = users.get(entry.get("name"))
        if entry.get("name") == "track" and mine is not None and \
                isinstance(mine.get("parameters"), dict):
            drop_shadowed(mine["parameters"], entry["parameters"])


def complete_case(data: dict[str, Any], base: Path) -> None:
    """Derived defaults: track initial_speed, irregularity path, required records."""
    entries = _project_entries(data)
    track = entries.get("track")
    if track is not None and isinstance(track.get("parameters"), dict):
        parameters = track["parameters"]
        vehicle = entries.get("vehicle", {}).get("parameters", {})
        if isinstance(data.get("train"), dict):  # a train: every vehicle at the train's speed
            vehicle = data["train"]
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
    if "train" not in data and track is not None and isinstance(output, dict) and \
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
        cosim: the orchestrator's case (``railcosim_orchestrator.case.Case``).
        problem: the physics of the run: for one project bogie on the track, as the reference
            solvers see it (``railcosim.reference.case.ReferenceCase``: vehicle and track
            parameters, speed, irregularity, probes, instance names); for a train, a
            ``railcosim.config.train.TrainProblem`` (the same attributes for the track side).
        wheels: the wheels, in track-slot order.
    """

    name: str
    source: str
    data: dict[str, Any]
    cosim: Case
    problem: Any
    wheels: tuple[Wheel, ...] = ()
    """Every wheel of the train in track-slot order (leading wheel first): which vehicle
    contact, its static load (``railcosim.config.train.Wheel``)."""

    @property
    def vehicle_name(self) -> str:
        """Instance name of the project's vehicle FMU in this case."""
        return self.problem.instance_names[0]

    @property
    def track_name(self) -> str:
        """Instance name of the project's track-ground FMU in this case."""
        return self.problem.instance_names[1]

    @property
    def track_method(self) -> str:
        """The track FMU's ``solver.method``: 'modal' (the run needs the modal model in the
        cache), 'direct' or 'segments' (no modal model: nothing to prepare)."""
        from railcosim_fmus.track_ground.fmu_parameters import method_parameters

        return method_parameters(self.cosim.start_values.get(self.track_name, {})).method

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


def _listing(names: list[str], shown: int = 24) -> str:
    """Names for an error message: all of them, or the first ``shown`` and how many more
    (the track FMU has some ninety parameters)."""
    if len(names) <= shown + 4:
        return ", ".join(names)
    return f"{', '.join(names[:shown])}, ... and {len(names) - shown} more"


def _check_parameter_types(case: Case, problems: list[str]) -> dict[str, dict[str, object]]:
    """Check every FMU parameter's name and type against the FMU's modelDescription.xml;
    return the start values that passed."""
    from railcosim_orchestrator.fmu import check_fmu_file

    good: dict[str, dict[str, object]] = {}
    for fmu_name, path in case.fmus.items():
        values = case.start_values.get(fmu_name, {})
        if not values:
            continue
        variables = {v.name: v for v in check_fmu_file(path, fmu_name).modelVariables}
        settable = [n for n, v in variables.items() if v.causality == "parameter"]
        good[fmu_name] = {}
        for key, value in values.items():
            where = f"[[fmu]] '{fmu_name}'.parameters.{key}"
            variable = variables.get(key)
            if variable is None or variable.causality != "parameter":
                close = difflib.get_close_matches(key, settable, n=3)
                hint = f" (did you mean {', '.join(close)}?)" if close else ""
                problems.append(f"{where}: unknown parameter of FMU {path.name}{hint}; "
                                f"parameters: {_listing(settable)}")
                continue
            check, kind = _TYPE_CHECKS.get(variable.type, (lambda v: True, ""))
            if not check(value):
                unit = variable.unit or (variable.declaredType.unit
                                         if variable.declaredType is not None else None)
                problems.append(f"{where} = {value!r}: wrong type, must be {kind}"
                                + (f" (in {unit})" if unit else ""))
                continue
            # a Real value passed its check above: an int or a float
            if variable.type == "Real" and not math.isfinite(value):  # type: ignore[arg-type]
                problems.append(f"{where} = {value!r}: must be a finite number")
                continue
            good[fmu_name][key] = value
    return good


def _isolated_value_problems(case: Case, values: Mapping[str, Mapping[str, object]],
                             problems: list[str]) -> dict[str, dict[str, object]]:
    """Range check of the project FMUs' parameter values on the model's dataclasses
    (:mod:`railcosim.config.schema`: no FMU instance, no modal model), every problem at
    once. Returns the values that passed."""
    from railcosim_orchestrator.fmu import check_fmu_file

    from railcosim.reference.case import TRACK_MODEL_NAME, VEHICLE_MODEL_NAME

    from .schema import track_problems, vehicle_problems

    good = {name: dict(v) for name, v in values.items()}
    for fmu_name, path in case.fmus.items():
        description = check_fmu_file(path, fmu_name)  # a bad file: one CouplingError
        given = values.get(fmu_name, {})
        if not given:
            continue
        model = description.modelName
        if model == TRACK_MODEL_NAME:
            found = track_problems(given)
        elif model == VEHICLE_MODEL_NAME:
            wheels = next((int(v.start) for v in description.modelVariables
                           if v.name == "wheelset_count" and v.start is not None), 2)
            found = vehicle_problems(given, wheels)
        else:
            continue
        for keys, message in found:
            shown = [k for k in keys if k in given]
            if len(shown) == 1:
                key = shown[0]
                head = f"{key} = {given[key]!r}: "  # said once, not twice
                text = message[len(head):] if message.startswith(head) else message
                problems.append(f"[[fmu]] '{fmu_name}'.parameters.{head}{text}")
            else:
                problems.append(f"[[fmu]] '{fmu_name}'.parameters {', '.join(shown)}: "
                                f"{message}")
            for key in shown:
                good[fmu_name].pop(key, None)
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
    if path.is_dir():
        raise CaseError([f"{path} is a folder, not a case file"], text)
    if not path.is_file():
        raise CaseError([f"case file {path} does not exist"], text)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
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
            :func:`railcosim.build.project_fmus.default_fmu_dir`).
        fmu_paths: use these FMUs for the project's instances instead ({'vehicle': path,
            'track': path}); nothing is built then.
        log: receives a line for every FMU built.

    Raises:
        CaseError: every problem found, each naming the key, the value and what is allowed.
    """
    name, where, user, base = _read(source)
    defaults = builtin_case_data(DEFAULT_CASE)
    if "train" in user or "connection" in user:
        # the vehicles come from the train, or the case wires its FMUs itself
        defaults["fmu"] = [e for e in defaults["fmu"] if e["name"] != "vehicle"]
    _drop_shadowed_defaults(user, defaults)
    data = merge_defaults(user, defaults) if where != "built-in" else user
    complete_case(data, base)
    given = {k: Path(v) for k, v in (fmu_paths or {}).items()}
    problems: list[str] = []
    expanded = "train" in data
    if expanded:
        def ensure(project_fmu: str, count: int | None) -> Path:
            instance = next((k for k, v in FMU_INSTANCE_NAMES.items() if v == project_fmu), "")
            if count is None and instance in given:
                return given[instance].resolve()
            return ensure_project_fmu(project_fmu, fmu_dir, count, log=log)

        expand_train(data, base, ensure, problems)
    project = _project_entries(data)
    if project:
        missing = [FMU_INSTANCE_NAMES[k] for k in project if k not in given]
        built = ensure_project_fmus(fmu_dir, missing, log=log) if missing else {}
        for instance, entry in project.items():
            path = given.get(instance) or built[FMU_INSTANCE_NAMES[instance]]
            entry["path"] = str(Path(path).resolve())
    try:
        cosim = parse_case(data, base, where)  # keys, table types, files
    except CaseError as error:
        raise CaseError(problems + error.problems, where) from None

    good = _check_parameter_types(cosim, problems)
    good = _isolated_value_problems(cosim, {**cosim.start_values, **good}, problems)
    # the combined checks (wheels on the track and the profile, probes, irregularity file)
    # on the values that passed, so that each problem is reported once
    checked = replace(cosim, start_values=good)
    problem, wheels = _problem(checked, where, expanded, problems)
    if problems:
        raise CaseError(problems, where)
    # the orchestrator resolved the FMU paths; keep them absolute in the data as run
    for entry in data["fmu"]:
        entry["path"] = str(cosim.fmus[entry["name"]])
    return RunCase(name=name, source=where, data=data, cosim=cosim, problem=problem,
                   wheels=wheels)


def _problem(cosim: Case, where: str, expanded: bool, problems: list[str]
             ) -> tuple[Any, tuple[Wheel, ...]]:
    """The physics of a checked case and its wheels: one project bogie on the project track
    as the reference solvers see it; anything else (a train, other vehicle FMUs) as a
    :class:`railcosim.config.train.TrainProblem`. Problems are appended to ``problems``."""
    from fmpy import read_model_description

    from railcosim.reference.case import (
        TRACK_MODEL_NAME,
        VEHICLE_MODEL_NAME,
        CaseDefinitionError,
        case_from_cosim,
    )

    models = sorted(read_model_description(str(p)).modelName for p in cosim.fmus.values())
    try:
        track, wheels = case_wheels(cosim)
    except ValueError as error:
        problems.append(str(error))
        return None, ()
    try:
        if models == sorted([VEHICLE_MODEL_NAME, TRACK_MODEL_NAME]) and not expanded:
            return case_from_cosim(cosim, where), wheels
        return train_problem(cosim, track, wheels, where, check_on_track=not expanded), wheels
    except CaseDefinitionError as error:
        problems.extend(error.problems)
        return None, wheels


