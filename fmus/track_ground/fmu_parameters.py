"""The track FMU's model parameters, generated from the model's own dataclasses.

Every field of :class:`~.parameters.TrackParameters` (rail, pad, sleeper, ballast, subsoil and
its layers, mesh, boundaries) and of :class:`~.modal.ModalParameters` is an FMU parameter
under its structured name (``rail.youngs_modulus``, ``subsoil.layers[1].density``,
``mesh.rail_ends``, ``modal.soil_cutoff``), with the FMI type, unit, default, meaning and
source of the field's metadata (:mod:`railcosim_fmus.common.schema`). A new field appears here,
in the FMU, in the case validation and in ``railcosim case`` without any other change.

The fields of :class:`~.solver.MethodParameters` (``solver.method``, ``direct.<field>``,
``segments.<field>``: how the model is stepped in time) are FMU parameters the same way
(:data:`METHOD_FIELDS`, :func:`method_parameters`); they do not enter the modal model, nor its
cache key.

Layers: ``subsoil.layer_count`` (1..6, default 2) layers are used, ``subsoil.layers[0]`` at the
top; the FMU always declares :data:`~.parameters.MAX_SOIL_LAYERS` = 6 sets of layer
parameters (FMI 2.0 has no variable-size parameter lists), and a layer beyond the paper's two
starts as a copy of the preset's bottom layer (before any value is applied).

The thirteen flat names the FMU had before (``subsoil``, ``pad_stiffness``, ``bays``,
``soil_cutoff``, ...) stay, for stored cases and third-party hosts:

* ten are plain aliases (:data:`ALIASES`): setting ``pad_stiffness`` sets ``pad.stiffness``,
  both read the same value, the last one set wins;
* ``subsoil`` ('stiff', 'soft', 'rigid') is the preset the other values apply to: the paper's
  two layers of Section 4 (stiff or soft bottom layer) or the ballast on a rigid base
  (``subsoil.enabled`` false);
* ``embankment_modulus`` and ``subsoil_modulus`` (0: the preset's value) set the Young's
  modulus of layers 0 and 1 unless the structured name is set too, and are ignored for
  'rigid', as before.

Precedence: preset < ``embankment_modulus``/``subsoil_modulus`` < structured names (and their
aliases). A structured name counts when it has been set, to whatever value: a host that sets
every parameter to its start value gets the stiff preset's layers whatever ``subsoil`` says,
so such a host sets the layers by their structured names.

Pure Python over the dataclasses; no FMI.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from typing import Any

from ..common.errors import ParameterError
from ..common.schema import SchemaField, build, convert, fmi_value, schema_fields
from .modal import ModalParameters
from .parameters import (
    SOFT_SUBSOIL_MODULUS,
    STIFF_SUBSOIL_MODULUS,
    TrackParameters,
)
from .sections import parse_track_sections
from .solver import MethodParameters

__all__ = [
    "ALIASES",
    "LEGACY_PARAMETERS",
    "METHOD_FIELDS",
    "MODEL_FIELDS",
    "MODEL_PARAMETER_NAMES",
    "PRESET",
    "StudyParameter",
    "method_parameters",
    "model_parameters",
    "model_value",
    "parameter_problems",
]


@dataclass(frozen=True)
class StudyParameter:
    """A parameter of the track FMU: FMI name, type, unit, default and description."""

    name: str
    type: str
    unit: str | None
    default: Any
    description: str
    source: str = ""
    """Where the default comes from (paper table, literature); '' for run settings."""


def _model_fields() -> tuple[SchemaField, ...]:
    return (*schema_fields(TrackParameters), *schema_fields(ModalParameters, "modal"))


MODEL_FIELDS: tuple[SchemaField, ...] = _model_fields()
"""Every scalar of the track-ground model and the modal reduction, under its structured name,
in dataclass order."""

_FIELDS: dict[str, SchemaField] = {f.name: f for f in MODEL_FIELDS}

METHOD_FIELDS: tuple[SchemaField, ...] = tuple(schema_fields(MethodParameters))
"""The time-stepping method and the settings of the time-domain methods (``solver.method``,
``direct.*``, ``segments.*``), in dataclass order."""

_METHOD_FIELDS: dict[str, SchemaField] = {f.name: f for f in METHOD_FIELDS}

PRESET = "subsoil"
"""The legacy preset parameter: 'stiff', 'soft' or 'rigid'."""

ALIASES: dict[str, str] = {
    "pad_stiffness": "pad.stiffness",
    "pad_damping": "pad.damping",
    "sleeper_mass": "sleeper.mass",
    "ballast_modulus": "ballast.youngs_modulus",
    "ballast_damping": "ballast.damping",
    "bays": "mesh.bays",
    "modal_cutoff": "modal.cutoff",
    "soil_cutoff": "modal.soil_cutoff",
    "max_soil_modes": "modal.max_soil_modes",
    "soil_shifts": "modal.soil_shifts",
}
"""Legacy flat name -> structured name it stands for (same value)."""

_LAYER_MODULI = {"embankment_modulus": 0, "subsoil_modulus": 1}
"""Legacy names of the Young's modulus of the paper's two layers -> layer index."""

_PAPER = TrackParameters.paper("stiff")

LEGACY_PARAMETERS: tuple[StudyParameter, ...] = (
    StudyParameter(PRESET, "String", None, "stiff",
                   "Ground under the ballast: 'stiff' or 'soft' (the paper's two-layer "
                   "subsoil, Section 4) or 'rigid' (ballast on a rigid base, original DIFF); "
                   "the preset the subsoil.* parameters apply to", "paper Section 4"),
    StudyParameter("embankment_modulus", "Real", "Pa",
                   _PAPER.subsoil.layers[0].youngs_modulus,
                   "Young's modulus of the top subsoil layer, the 4 m embankment (paper: "
                   "8e7 Pa); ignored for subsoil 'rigid'; subsoil.layers[0].youngs_modulus "
                   "takes precedence", "paper Section 4"),
    StudyParameter("subsoil_modulus", "Real", "Pa", 0.0,
                   "Young's modulus of the bottom subsoil layer; 0: the paper's value for "
                   f"'subsoil' ({STIFF_SUBSOIL_MODULUS:g} Pa stiff, {SOFT_SUBSOIL_MODULUS:g} Pa "
                   "soft); ignored for subsoil 'rigid'; subsoil.layers[1].youngs_modulus "
                   "takes precedence", "paper Section 4"),
    *(StudyParameter(alias, _FIELDS[target].type, _FIELDS[target].unit,
                     _FIELDS[target].default,
                     f"{_FIELDS[target].doc}; alias of {target}", _FIELDS[target].source)
      for alias, target in ALIASES.items()),
)
"""The flat names of the FMU before the structured ones (kept working)."""

SECTIONS = "track_sections"
"""The FMU parameter of :attr:`~.parameters.TrackParameters.sections` (a list of tables of
varying size, so one JSON String rather than generated scalars; module ``sections``)."""

SECTIONS_PARAMETER = StudyParameter(
    SECTIONS, "String", None, "",
    "Track properties varying along x and hanging sleepers, a JSON list of tables: kind "
    "'section' (start/end m or sleepers [first, last], ramp m, pad_stiffness, pad_damping, "
    "sleeper_mass, ballast_modulus, ballast_damping, subsoil_moduli, subsoil_densities, "
    "subsoil_poissons_ratios) or 'hanging_sleeper' (sleeper, gap m, contact_stiffness, "
    "residual_stiffness) (docs/transitions.md); empty: a uniform track")

MODEL_PARAMETERS: tuple[StudyParameter, ...] = (*(
    StudyParameter(f.name, f.type, f.unit, f.default,
                   f"{f.doc}: {', '.join(f.choices)}" if f.choices else f.doc, f.source)
    for f in (*MODEL_FIELDS, *METHOD_FIELDS)), SECTIONS_PARAMETER)
"""One FMU parameter per model field and per method field, and the sections list."""

MODEL_PARAMETER_NAMES: tuple[str, ...] = (*(p.name for p in LEGACY_PARAMETERS),
                                          *(f.name for f in MODEL_FIELDS), SECTIONS,
                                          *(f.name for f in METHOD_FIELDS))
"""The FMU parameters that define the model the FMU steps: the modal model's, then the
method's (the others only read it)."""

_KNOWN = frozenset(MODEL_PARAMETER_NAMES)


def _preset(values: Mapping[str, Any]) -> TrackParameters:
    preset = values.get(PRESET, "stiff")
    if not isinstance(preset, str):
        raise ParameterError(f"{PRESET} = {preset!r}: must be one of stiff, soft, rigid")
    return TrackParameters.paper(preset)


def _structured(values: Mapping[str, Any], base: TrackParameters) -> dict[str, Any]:
    """Structured name -> value: aliases translated, the legacy layer moduli added where the
    structured name is not given; a name given twice (alias and structured) with two values
    is an error."""
    given: dict[str, tuple[str, Any]] = {}
    for name, value in values.items():
        target = ALIASES.get(name, name)
        if target not in _FIELDS:
            continue
        if target in given and given[target][1] != value:
            raise ParameterError(f"{given[target][0]} = {given[target][1]!r} and {name} = "
                                 f"{value!r} set the same model field {target}: set one")
        given[target] = (name, value)
    result = {target: value for target, (_, value) in given.items()}
    if base.subsoil.enabled:
        for name, index in _LAYER_MODULI.items():
            value = values.get(name)
            target = f"subsoil.layers[{index}].youngs_modulus"
            if value is None or target in result:
                continue
            if name == "subsoil_modulus" and isinstance(value, (int, float)) and value == 0:
                continue  # the preset's value
            if index >= len(base.subsoil.layers):
                continue
            result[target] = value
    return result


def method_parameters(values: Mapping[str, Any]) -> MethodParameters:
    """The method and its settings for FMU parameter values (other names are ignored,
    missing ones take defaults). Raises ParameterError naming the FMU parameter, the value
    and what is allowed."""
    given: dict[tuple[str | int, ...], Any] = {}
    try:
        for name, value in values.items():
            spec = _METHOD_FIELDS.get(name)
            if spec is not None:
                given[spec.path] = convert(spec, value)
        return build(MethodParameters, MethodParameters(), given)
    except ParameterError as error:
        raise ParameterError(f"{error} (from the track FMU parameters)") from None


def model_parameters(values: Mapping[str, Any]) -> tuple[TrackParameters, ModalParameters]:
    """Track and modal parameters for FMU parameter values (missing names take defaults).

    ``values`` may hold the legacy names and the structured ones (the FMU's model
    parameters, :data:`MODEL_PARAMETER_NAMES`). Raises ParameterError naming the FMU
    parameter and the model field when a value is not allowed. The method's parameters
    are checked too (:func:`method_parameters`) but do not change the result.
    """
    unknown = sorted(set(values) - _KNOWN)
    if unknown:
        raise ParameterError(f"unknown track FMU parameter(s) {unknown}; known: "
                             f"{', '.join(MODEL_PARAMETER_NAMES)}")
    try:
        base = _preset(values)
        structured = _structured(values, base)
        track_values: dict[tuple[str | int, ...], Any] = {}
        modal_values: dict[tuple[str | int, ...], Any] = {}
        for name, value in structured.items():
            spec = _FIELDS[name]
            checked = convert(spec, value)
            if name.startswith("modal."):
                modal_values[spec.path] = checked
            else:
                track_values[spec.path] = checked
        params = build(TrackParameters, base, track_values)
        sections = parse_track_sections(values.get(SECTIONS, ""), params.sleeper.spacing)
        if sections:
            params = replace(params, sections=sections)
        modal = build(ModalParameters, ModalParameters(), modal_values)
    except ParameterError as error:
        raise ParameterError(f"{error} (from the track FMU parameters)") from None
    method_parameters(values)
    return params, modal


def _field_value(spec: SchemaField, params: TrackParameters, modal: ModalParameters) -> Any:
    """The value of a model field in the resolved parameters, as an FMI value."""
    path = spec.path
    value: Any = modal if spec.name.startswith("modal.") else params
    for step in path:
        if isinstance(step, int):
            items = value
            value = items[step] if step < len(items) else (items[-1] if items else None)
            if value is None:
                return spec.default
        elif spec.kind == "count" and step == path[-1]:
            return len(value.layers)
        else:
            value = getattr(value, step)
    return fmi_value(value, spec.kind)


def model_value(name: str, resolved: tuple[TrackParameters, ModalParameters]) -> Any:
    """FMU value of model parameter ``name`` (structured or alias) in resolved parameters."""
    if name == SECTIONS:
        sections = resolved[0].sections
        return json.dumps(sections.to_list()) if sections else SECTIONS_PARAMETER.default
    if name in _METHOD_FIELDS:  # not part of the resolved model: its default unless set
        return _METHOD_FIELDS[name].default
    spec = _FIELDS[ALIASES.get(name, name)]
    return _field_value(spec, *resolved)


def parameter_problems(values: Mapping[str, Any]) -> list[tuple[str, str]]:
    """Every problem of a set of model parameter values at once, without building a modal
    model or an FMU: a list of (parameter name, message naming the value and what is
    allowed). Each value is first checked on its own (the others at their defaults, the
    preset as given), then all the values that passed together (for the checks that relate
    fields, such as the sleeper width against the spacing)."""
    problems: list[tuple[str, str]] = []
    unknown = [name for name in values if name not in _KNOWN]
    for name in unknown:
        problems.append((name, f"unknown track FMU parameter {name!r}"))
    known = {k: v for k, v in values.items() if k in _KNOWN}
    try:
        model_parameters(known)
        return problems
    except ParameterError:
        pass
    preset = {PRESET: known[PRESET]} if PRESET in known else {}
    if preset:
        try:
            model_parameters(preset)
        except ParameterError as error:
            problems.append((PRESET, str(error)))
            preset = {}
    good: dict[str, Any] = dict(preset)
    for name, value in known.items():
        if name == PRESET:
            continue
        try:
            model_parameters({**preset, name: value})
        except ParameterError as error:
            problems.append((name, str(error)))
            continue
        good[name] = value
    try:
        model_parameters(good)
    except ParameterError as error:  # a combination of values that pass alone
        problems.append((", ".join(n for n in good if n != PRESET) or PRESET, str(error)))
    return problems


def names(fields: Iterable[SchemaField]) -> list[str]:
    """The names of ``fields`` (a helper for tables and tests)."""
    return [f.name for f in fields]
