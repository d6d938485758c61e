"""The case schema of the project FMUs' parameters, from the model's own dataclasses.

A case's ``[fmu.parameters]`` of the project track FMU map onto
:class:`railcosim_fmus.track_ground.parameters.TrackParameters` and
:class:`railcosim_fmus.track_ground.modal.ModalParameters` field by field, under structured
names (``"rail.youngs_modulus"``, ``"subsoil.layers[1].density"``, ``"modal.soil_cutoff"``),
plus the method of time stepping (``"solver.method"``, ``"direct.*"``, ``"segments.*"``:
:class:`railcosim_fmus.track_ground.solver.MethodParameters`), the legacy flat names and the run
settings (irregularity, probes); those of the bogie
FMU onto :class:`railcosim_fmus.vehicle.parameters.VehicleParameters`. Units, defaults and
sources come from the dataclass fields' metadata (:mod:`railcosim_fmus.common.schema`).

This module validates parameter values without any FMU instance or modal model, every problem
at once (:func:`track_problems`, :func:`vehicle_problems`), and gives the complete parameter
list of a track FMU entry with its comments for ``railcosim case`` (:func:`track_entry`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from railcosim_fmus.common.schema import SchemaField
from railcosim_fmus.track_ground.fmu_parameters import (
    ALIASES,
    METHOD_FIELDS,
    MODEL_FIELDS,
    MODEL_PARAMETER_NAMES,
    PRESET,
    SECTIONS,
    SECTIONS_PARAMETER,
    model_parameters,
    model_value,
    parameter_problems,
)

__all__ = ["drop_shadowed", "field_comment", "flatten_parameters", "track_entry",
           "track_problems", "vehicle_problems"]

_MODEL_NAMES = frozenset(MODEL_PARAMETER_NAMES)
_EQUIVALENT: dict[str, str] = {**ALIASES, **{v: k for k, v in ALIASES.items()}}
"""Legacy name <-> structured name of the same model field."""
_LAYER_MODULI = {"embankment_modulus": "subsoil.layers[0].youngs_modulus",
                 "subsoil_modulus": "subsoil.layers[1].youngs_modulus"}


def drop_shadowed(user: Mapping[str, Any], default: dict[str, Any]) -> None:
    """Remove from a default track entry's parameters the names that a user's parameters set
    under another name (``bays`` when the user sets ``mesh.bays``, and the other way round;
    the legacy layer moduli when the user sets the layer's structured modulus, the preset
    ``subsoil`` when the user sets ``subsoil.*`` fields): the user's value must win, not
    clash with the default's."""
    if PRESET not in user and any(name.startswith("subsoil.") for name in user):
        default.pop(PRESET, None)  # the user describes the subsoil field by field
    for name in user:
        other = _EQUIVALENT.get(name)
        if other is not None and other not in user:
            default.pop(other, None)
        for legacy, structured in _LAYER_MODULI.items():
            if name == structured and legacy not in user:
                default.pop(legacy, None)


def flatten_parameters(parameters: Mapping[str, Any]) -> dict[str, Any]:
    """Nested TOML tables of a track entry's parameters as structured names:
    ``rail = { youngs_modulus = 2.0e11 }`` -> ``"rail.youngs_modulus"``, an array of tables
    ``[[fmu.parameters.subsoil.layers]]`` -> ``"subsoil.layers[i].<field>"`` and, unless
    given, ``"subsoil.layer_count"`` = its length. Names already flat stay as they are."""
    flat: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, Mapping):
            for key, item in value.items():
                walk(f"{prefix}.{key}" if prefix else str(key), item)
        elif isinstance(value, list) and value and all(isinstance(v, Mapping) for v in value):
            for i, item in enumerate(value):
                walk(f"{prefix}[{i}]", item)
            head, _, last = prefix.rpartition(".")
            count = next((f.name for f in MODEL_FIELDS if f.kind == "count"
                          and f.name.rpartition(".")[0] == head and last == "layers"), None)
            if count is not None:
                flat.setdefault(count, len(value))
        else:
            flat[prefix] = value

    for key, value in parameters.items():
        walk(str(key), value)
    return flat


def track_problems(values: Mapping[str, Any]) -> list[tuple[list[str], str]]:
    """Every problem of the values of a project track FMU's parameters (names and types have
    been checked against the FMU's modelDescription): (names concerned, message). The model
    parameters are checked on the dataclasses (:func:`parameter_problems`), the run settings
    one by one; the probes and the profile need the model and are checked with it."""
    from railcosim_fmus.track_ground.fmu_core import check_run_parameter

    problems: list[tuple[list[str], str]] = []
    model = {k: v for k, v in values.items() if k in _MODEL_NAMES}
    for name, message in parameter_problems(model):
        problems.append(([n.strip() for n in name.split(",")], message))
    for name, value in values.items():
        if name in _MODEL_NAMES:
            continue
        try:
            check_run_parameter(name, value)
        except (TypeError, ValueError) as error:
            problems.append(([name], str(error)))
    return problems


def vehicle_problems(values: Mapping[str, Any], wheelset_count: int = 2
                     ) -> list[tuple[list[str], str]]:
    """Every problem of the values of a project bogie FMU's parameters (see
    :func:`railcosim_fmus.vehicle.fmu_core.parameter_problems`)."""
    from railcosim_fmus.vehicle.fmu_core import parameter_problems as bogie_problems

    return bogie_problems(values, wheelset_count)


def _number(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.6g}"
    return repr(value)


def field_comment(spec: SchemaField) -> str:
    """``[unit] meaning; default ...; source ...`` of a model field (case file comments)."""
    default = spec.default
    text = f"[{spec.unit or '-'}] {spec.doc}"
    if spec.choices:
        text += f" ({', '.join(spec.choices)})"
    text += f"; default {_number(default) if not isinstance(default, str) else repr(default)}"
    if spec.source:
        text += f"; source: {spec.source}"
    return text


def track_entry(given: Mapping[str, Any], run_parameters: Mapping[str, tuple[Any, str]]
                ) -> tuple[dict[str, Any], dict[str, str]]:
    """The complete parameters of a track FMU entry and their comments, for a case file.

    ``given``: the entry's parameters (legacy or structured names, run settings);
    ``run_parameters``: run setting name -> (default, comment). Returns the parameters
    (every model field under its structured name, with the value ``given`` resolves to, the
    method's fields if ``given`` sets one of them (an entry of the default 'modal' method
    that sets none is written as before), then every run setting) and name -> comment. The
    legacy names are not written: each stands for a field written under its structured
    name, and writing both would let an edit of one be overridden by the other.
    """
    model = {k: v for k, v in given.items() if k in _MODEL_NAMES}
    resolved = model_parameters(model)
    parameters: dict[str, Any] = {}
    comments: dict[str, str] = {}
    for spec in MODEL_FIELDS:
        value = model_value(spec.name, resolved)
        if isinstance(value, float) and not math.isfinite(value):
            continue
        layer = spec.name.startswith("subsoil.layers[")
        if layer:
            index = int(spec.name[len("subsoil.layers["):spec.name.index("]")])
            if index >= len(resolved[0].subsoil.layers):
                continue  # unused layer slots: not written
        parameters[spec.name] = value
        comments[spec.name] = field_comment(spec)
    parameters[SECTIONS] = model_value(SECTIONS, resolved)
    comments[SECTIONS] = f"[-] {SECTIONS_PARAMETER.description}"
    if any(spec.name in model for spec in METHOD_FIELDS):
        for spec in METHOD_FIELDS:
            parameters[spec.name] = model.get(spec.name, spec.default)
            comments[spec.name] = field_comment(spec)
    for name, (default, comment) in run_parameters.items():
        parameters[name] = given.get(name, default)
        comments[name] = comment
    parameters.pop(PRESET, None)
    return parameters, comments
