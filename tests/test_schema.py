"""One configuration schema (issue 13.1): the FMU parameters, the case validation and the
commented case files generated from the model's own dataclasses. No modal model is reduced or
loaded and no FMU is built here: every test runs on the dataclasses and the FMU cores alone."""

from __future__ import annotations

import dataclasses
import math
import sys

import pytest
from railcosim_fmus.common.errors import ParameterError
from railcosim_fmus.common.schema import SchemaField, schema_fields
from railcosim_fmus.track_ground.cache import cache_key
from railcosim_fmus.track_ground.fmu_core import (
    STUDY_PARAMETERS,
    TrackFmuCore,
    default_values,
    model_parameters,
)
from railcosim_fmus.track_ground.fmu_parameters import (
    ALIASES,
    MODEL_FIELDS,
    parameter_problems,
)
from railcosim_fmus.track_ground.modal import ModalParameters
from railcosim_fmus.track_ground.parameters import MAX_SOIL_LAYERS, TrackParameters

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

# The track FMU's thirteen parameters and run settings before issue 13.1, with their defaults
# (default_values() of commit 7589e18): the names must stay, with the same defaults.
LEGACY_DEFAULTS = {
    "subsoil": "stiff", "embankment_modulus": 8e7, "subsoil_modulus": 0.0,
    "pad_stiffness": 5e8, "pad_damping": 3e4, "sleeper_mass": 300.0, "ballast_modulus": 1.1e8,
    "ballast_damping": 58800.0, "bays": 100, "modal_cutoff": 2000.0, "soil_cutoff": 100.0,
    "max_soil_modes": 600, "soil_shifts": "1.1 1.5 2.2 3.5", "irregularity": "none",
    "irregularity_offset": 0.0, "irregularity_scale": 1.0, "rail_defects": "",
    "probe_sleeper": 30, "probe_rail_x": 19.5, "probe_soil_x": 19.175,
    "initial_speed": 200.0 / 3.6, "cache_directory": "",
}

# Modal cache keys of these legacy parameter sets, computed with the hand mapping of commit
# 7589e18 (model_parameters then cache_key): the generated mapping must give the same models,
# so that existing caches are hit and the stored regression results stay as they are.
LEGACY_KEYS = [
    ({}, "5523d8e6e3989256f2daa676"),
    ({"subsoil": "soft"}, "4f35430c70f7802e307bed08"),
    ({"subsoil": "rigid", "bays": 30}, "bcbb572987616e2d492fcb5f"),
    ({"bays": 30}, "007f3c42128b5121ae40fc8b"),
    ({"subsoil": "soft", "bays": 30, "subsoil_modulus": 5e7, "embankment_modulus": 9e7,
      "pad_stiffness": 3e8, "soil_shifts": "1.2 2"}, "ed987f598aa6ec84b2fee760"),
    ({"subsoil": "rigid", "embankment_modulus": 9e7}, "96dfbea0c024d6b944b41675"),
]


def _read(spec: SchemaField, params: TrackParameters, modal: ModalParameters):
    """The dataclass value at a field's path (a boundary as its name, a count as a length)."""
    value = modal if spec.name.startswith("modal.") else params
    path = spec.path
    for step in path:
        if spec.kind == "count" and step == path[-1]:
            return len(value.layers)
        if isinstance(step, int):  # a layer slot beyond those used reads as the last layer
            value = value[min(step, len(value) - 1)]
        else:
            value = getattr(value, step)
    if spec.kind == "name":
        return value.to_value()
    return value


def _other_value(spec: SchemaField):
    """A valid value different from the default (as the FMU takes it)."""
    if spec.kind == "count":
        return 3
    if spec.kind == "numbers":
        return "1.2 2.5"
    if spec.choices:
        return next(c for c in spec.choices if c != spec.default)
    if spec.type == "Boolean":
        return not spec.default
    if spec.type == "Integer":
        return spec.default + 1
    if spec.type == "Real":
        return spec.default * 1.1 if spec.default else 6.0
    raise AssertionError(spec)


@pytest.mark.parametrize("spec", MODEL_FIELDS, ids=lambda s: s.name)
def test_every_generated_track_parameter_reaches_its_dataclass_field(spec):
    """Set through the FMU core (its own setter), the value arrives in the field of the
    dataclass the model is built from, and the FMU reads it back; the rest stays default."""
    core = TrackFmuCore()
    setters = {s.name: (getter, setter) for s, getter, setter in core.variables()}
    getter, setter = setters[spec.name]
    value = _other_value(spec)
    if spec.name.startswith("subsoil.layers["):
        index = int(spec.name[len("subsoil.layers["):spec.name.index("]")])
        if index >= 2:
            setters["subsoil.layer_count"][1](index + 1)
    setter(value)
    params, modal = core.model_parameters()
    expected = (1.2, 2.5) if spec.kind == "numbers" else value
    assert _read(spec, params, modal) == expected
    assert getter() == value
    default_params, default_modal = model_parameters({})
    used = len(params.subsoil.layers)
    changed = [f.name for f in MODEL_FIELDS
               if _read(f, params, modal) != _read(f, default_params, default_modal)
               and not (f.name.startswith("subsoil.layers[") and int(f.name[15]) >= used)]
    if spec.name.startswith("subsoil.layers[") and int(spec.name[15]) >= 2:
        changed = [n for n in changed if not n.startswith("subsoil.layers[")]
        assert changed == ["subsoil.layer_count"]
    else:
        assert changed == [spec.name]


def test_the_fmu_declares_every_model_field_and_the_legacy_names():
    names = [p.name for p in STUDY_PARAMETERS]
    assert len(names) == len(set(names))
    assert set(LEGACY_DEFAULTS) <= set(names)
    assert {f.name for f in MODEL_FIELDS} <= set(names)
    # a field of each group, the layers up to the maximum, the boundaries, the modal settings
    for name in ("rail.youngs_modulus", "pad.stiffness", "sleeper.support_width",
                 "ballast.spread_angle", f"subsoil.layers[{MAX_SOIL_LAYERS - 1}].density",
                 "subsoil.layer_count", "subsoil.sides", "subsoil.damping_band[1]",
                 "mesh.rail_ends", "mesh.soil_element_depth", "modal.soil_cutoff",
                 "modal.static_correction"):
        assert name in names, name
    # every Real has an SI unit, every field a meaning and a source
    for f in MODEL_FIELDS:
        assert f.doc and f.doc != f.name.rsplit(".", 1)[-1], f.name
        assert f.source, f.name
        assert (f.unit is not None) == (f.type == "Real"), f.name


def test_legacy_names_keep_their_defaults_and_stand_for_the_structured_fields():
    defaults = default_values()
    assert {k: defaults[k] for k in LEGACY_DEFAULTS} == LEGACY_DEFAULTS
    for alias, target in ALIASES.items():
        assert defaults[alias] == defaults[target], alias
    core = TrackFmuCore()
    table = {s.name: (getter, setter) for s, getter, setter in core.variables()}
    table["pad_stiffness"][1](3e8)
    assert table["pad.stiffness"][0]() == 3e8
    table["pad.stiffness"][1](4e8)  # the last one set wins, both read it
    assert table["pad_stiffness"][0]() == 4e8
    assert core.model_parameters()[0].pad.stiffness == 4e8


@pytest.mark.parametrize(("values", "key"), LEGACY_KEYS)
def test_legacy_parameter_sets_give_the_models_of_the_hand_mapping(values, key):
    assert cache_key(*model_parameters(values)) == key


def test_defaults_are_the_papers_values():
    """The generated defaults are the dataclass defaults: the paper's Table 1 and Section 4
    (stiff ground), and ModalParameters()."""
    params, modal = model_parameters({})
    assert params == TrackParameters.paper("stiff") == TrackParameters()
    assert modal == ModalParameters()
    defaults = default_values()
    table1 = {"rail.mass_per_length": 60.34, "rail.youngs_modulus": 2.1e11,
              "rail.second_moment_of_area": 3.055e-5, "pad.stiffness": 500e6,
              "pad.damping": 30e3, "sleeper.spacing": 0.65, "sleeper.mass": 300.0,
              "subsoil.layers[0].thickness": 4.0, "subsoil.layers[0].youngs_modulus": 8e7,
              "subsoil.layers[1].thickness": 4.0, "subsoil.layers[1].youngs_modulus": 1.2e9,
              "mesh.bays": 100, "subsoil.layer_count": 2, "subsoil.sides": "viscous",
              "mesh.rail_ends": "free", "modal.soil_shifts": "1.1 1.5 2.2 3.5"}
    assert {k: defaults[k] for k in table1} == table1
    assert defaults["ballast.spread_angle"] == pytest.approx(math.radians(35.0), rel=1e-15)


def test_presets_and_precedence():
    soft, _ = model_parameters({"subsoil": "soft"})
    assert soft.subsoil.layers[1].youngs_modulus == 1.2e7
    assert soft.subsoil.layers[1].poissons_ratio == 0.45
    # a structured name wins over the preset and over the legacy modulus
    mixed, _ = model_parameters({"subsoil": "soft", "subsoil_modulus": 3e7,
                                 "subsoil.layers[1].youngs_modulus": 5e7})
    assert mixed.subsoil.layers[1].youngs_modulus == 5e7
    assert mixed.subsoil.layers[1].density == 1600.0  # the rest of the soft layer
    # the legacy layer moduli are ignored on a rigid base, as before
    assert model_parameters({"subsoil": "rigid", "subsoil_modulus": 3e7})[0] == \
        TrackParameters.paper("rigid")
    # an alias and its structured name with two values: refused, naming both
    with pytest.raises(ParameterError, match=r"bays = 30 and mesh.bays = 40 set the same"):
        model_parameters({"bays": 30, "mesh.bays": 40})
    assert model_parameters({"bays": 30, "mesh.bays": 30})[0].mesh.bays == 30


def test_layer_count_adds_copies_of_the_presets_bottom_layer_and_is_bounded():
    params, _ = model_parameters({"subsoil.layer_count": 3,
                                  "subsoil.layers[2].youngs_modulus": 5e9})
    top, middle, bottom = params.subsoil.layers
    assert dataclasses.replace(bottom, youngs_modulus=middle.youngs_modulus) == middle
    assert bottom.youngs_modulus == 5e9
    assert len(model_parameters({"subsoil.layer_count": 1})[0].subsoil.layers) == 1
    with pytest.raises(ParameterError, match=rf"subsoil.layer_count = 7: must be an integer "
                                             rf"in 0..{MAX_SOIL_LAYERS}"):
        model_parameters({"subsoil.layer_count": 7})
    with pytest.raises(ParameterError, match=r"subsoil.layers\[1\].youngs_modulus = -1.0: must"):
        model_parameters({"subsoil.layers[1].youngs_modulus": -1.0})


def test_five_bad_values_give_five_problems_each_naming_parameter_and_value():
    values = {"subsoil": "stiff", "pad.stiffness": -1.0, "bays": 0,
              "subsoil.layers[0].poissons_ratio": 0.7, "mesh.rail_ends": "glued",
              "modal.soil_shifts": "1.1 x", "rail.youngs_modulus": 2.0e11}
    problems = parameter_problems(values)
    assert [name for name, _ in problems] == ["pad.stiffness", "bays",
                                              "subsoil.layers[0].poissons_ratio",
                                              "mesh.rail_ends", "modal.soil_shifts"]
    fragments = ["pad.stiffness = -1.0: must be > 0", "mesh.bays = 0: must be >= 1",
                 "poissons_ratio = 0.7: must be < 0.5",
                 "mesh.rail_ends = 'glued': must be one of free, pinned, clamped",
                 "modal.soil_shifts = '1.1 x'"]
    for (_, message), fragment in zip(problems, fragments, strict=True):
        assert fragment in message
    assert parameter_problems({"pad.stiffness": 3e8, "subsoil": "soft"}) == []
    # fields valid alone but not together are reported once, as a combination
    together = parameter_problems({"sleeper.spacing": 0.5, "sleeper.support_width": 0.55})
    assert len(together) == 1 and "must not exceed sleeper.spacing" in together[0][1]
    # valid together although one alone is not: no problem
    assert parameter_problems({"sleeper.spacing": 0.2, "sleeper.support_width": 0.15}) == []


@pytest.mark.parametrize("name", ["ci-stiff-smooth", "paper-soft-irregular"])
def test_the_written_case_reads_back_to_the_same_model(name):
    """``railcosim case``: every model field under its structured name with unit, default and
    source in its comment; read back (as the case loader reads it, over the defaults), the
    parameters give the same dataclasses as the built-in case."""
    from railcosim_fmus.track_ground.fmu_core import MODEL_PARAMETER_NAMES
    from railcosim_fmus.vehicle.fmu_core import VehicleFmuCore

    from railcosim.config import builtin_case_data, case_file_text

    text = case_file_text(name)
    written = {e["name"]: e["parameters"] for e in tomllib.loads(text)["fmu"]}
    builtin = {e["name"]: e["parameters"] for e in builtin_case_data(name)["fmu"]}

    def model(values):
        return model_parameters({k: v for k, v in values.items() if k in MODEL_PARAMETER_NAMES})

    assert model(written["track"]) == model(builtin["track"])
    assert set(written["track"]) >= {f.name for f in MODEL_FIELDS
                                     if not f.name.startswith("subsoil.layers[")
                                     or int(f.name[15]) < 2}
    assert not set(written["track"]) & set(LEGACY_DEFAULTS) - {
        "irregularity", "irregularity_offset", "irregularity_scale", "rail_defects",
        "probe_sleeper", "probe_rail_x", "probe_soil_x", "initial_speed"}
    for key in ("rail.youngs_modulus", "subsoil.layers[1].density", "modal.soil_cutoff"):
        comment = text[:text.index(f'\n"{key}" = ')].rsplit("\n# [", 1)[1]
        assert "default" in comment and "source:" in comment, key
    # the master's settings too: every [step] and [coupling] setting a case can give
    from railcosim_orchestrator.settings import CouplingSettings, StepControl

    data = tomllib.loads(text)
    for table, cls in (("step", StepControl), ("coupling", CouplingSettings)):
        scalars = {f.name for f in dataclasses.fields(cls)
                   if isinstance(f.default, (bool, int, float, str))}
        assert scalars <= set(data[table]), table
        assert f"\n# [-] {cls.__name__}" not in text  # each has its docstring as comment
    assert "# [-] Interface iterations per step attempt before the step is rejected; " \
        "default 25\nmax_iterations = 25" in text
    vehicle = VehicleFmuCore(2)
    table = {s.name: setter for s, _, setter in vehicle.variables() if setter is not None}
    for key, value in written["vehicle"].items():
        table[key](value)
    assert vehicle.parameters() == VehicleFmuCore(2).parameters()


def test_vehicle_parameters_are_generated_from_the_dataclass():
    from railcosim_fmus.vehicle.car import CarParameters
    from railcosim_fmus.vehicle.car_fmu_core import _CAR_FIELDS, CAR_EXCLUDED_FIELDS
    from railcosim_fmus.vehicle.fmu_core import VehicleFmuCore, parameter_problems
    from railcosim_fmus.vehicle.parameters import VehicleParameters

    fields = schema_fields(VehicleParameters)
    assert [f.name for f in fields] == [
        "axle_load", "unsprung_mass", "frame_mass", "frame_pitch_inertia",
        "primary_stiffness", "primary_damping", "wheelbase", "hertz_constant", "gravity"]
    assert all(f.unit and f.source for f in fields)
    core = VehicleFmuCore(2)
    table = {s.name: (getter, setter) for s, getter, setter in core.variables()}
    for f in fields:
        table[f.name][1](f.default * 1.1)
        assert getattr(core.parameters(), f.name) == f.default * 1.1
        assert table[f.name][0]() == f.default * 1.1
    # the car's registry names every field of CarParameters
    names = {f.name for f in dataclasses.fields(CarParameters)}
    assert names == set(_CAR_FIELDS) | set(CAR_EXCLUDED_FIELDS)
    # validation without a core, every problem at once
    problems = parameter_problems({"speed": -1.0, "primary_stiffness": 0.0, "gravity": 9.81,
                                   "wheel[1].flat.length": -0.1, "axle_load": -5.0})
    assert [names for names, _ in problems] == [["speed"], ["primary_stiffness"],
                                                ["axle_load"], ["wheel[1].flat.length"]]


def test_the_track_fmu_documentation_lists_every_model_parameter():
    """docs/track_fmu.md's table is written from the schema: a field added to a dataclass
    must be documented too (the layers as subsoil.layers[i])."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "track_fmu.md").read_text()
    for f in MODEL_FIELDS:
        name = f.name
        if name.startswith("subsoil.layers["):
            name = "subsoil.layers[i]." + name.split("].", 1)[1]
        assert f"`{name}`" in text, name


@pytest.mark.parametrize("values", [
    {}, {"subsoil": "soft"}, {"subsoil": "rigid", "bays": 12},
    {"embankment_modulus": 9e7, "subsoil_modulus": 3e8},
    {"subsoil": "soft", "subsoil.layer_count": 3, "subsoil.layers[2].thickness": 2.0,
     "mesh.rail_ends": "pinned", "modal.soil_shifts": "1.5, 3"},
], ids=["default", "soft", "rigid", "legacy-moduli", "structured"])
def test_every_value_the_fmu_reads_back_gives_the_same_model(values):
    """The reference solvers read every parameter back from an FMU core and build the model
    from all of them (legacy names, aliases and structured names together): that must be the
    model of the values set."""
    from railcosim_fmus.track_ground.fmu_core import MODEL_PARAMETER_NAMES

    core = TrackFmuCore()
    table = {s.name: (getter, setter) for s, getter, setter in core.variables()}
    for name, value in values.items():
        table[name][1](value)
    read = {name: table[name][0]() for name in MODEL_PARAMETER_NAMES}
    assert model_parameters(read) == model_parameters(values) == core.model_parameters()


def test_nested_tables_of_a_case_are_the_structured_names():
    from railcosim.config.schema import flatten_parameters

    # (a nested [subsoil] table and the preset subsoil = "..." cannot both be in one TOML
    # table: with the nested form the layers are given, not the preset)
    text = """
bays = 30
[rail]
youngs_modulus = 2.0e11
[[subsoil.layers]]
thickness = 3.0
[[subsoil.layers]]
youngs_modulus = 5.0e8
[[subsoil.layers]]
density = 2200.0
"""
    flat = flatten_parameters(tomllib.loads(text))
    assert flat == {"bays": 30, "rail.youngs_modulus": 2.0e11,
                    "subsoil.layers[0].thickness": 3.0,
                    "subsoil.layers[1].youngs_modulus": 5.0e8,
                    "subsoil.layers[2].density": 2200.0, "subsoil.layer_count": 3}
    params, _ = model_parameters(flat)
    assert [layer.thickness for layer in params.subsoil.layers] == [3.0, 4.0, 4.0]
    assert params.subsoil.layers[2].density == 2200.0
    # a layer beyond the preset's starts as the preset's bottom layer (not the one as set)
    assert params.subsoil.layers[2].youngs_modulus == 1.2e9


def test_a_cached_modal_model_is_not_loaded_before_the_run(tmp_path, monkeypatch):
    """The modal model is loaded once per run, by the track FMU: ``prepare_track_model``
    reduces a missing model into the cache and leaves a cached one alone (it loaded it a
    second time before)."""
    from types import SimpleNamespace

    import railcosim_fmus.track_ground.fmu_core as fmu_core

    from railcosim.study.simulate import prepare_track_model

    track, modal = model_parameters({"subsoil": "rigid", "bays": 4})
    calls: list[str] = []
    monkeypatch.setattr(fmu_core, "load_modal_model", lambda *a, **k: calls.append("load"))
    case = SimpleNamespace(track_method="modal",
                           problem=SimpleNamespace(track=track, modal=modal,
                                                   cache_directory=tmp_path))
    prepare_track_model(case)
    assert calls == ["load"]  # missing: reduced into the cache
    (tmp_path / f"{cache_key(track, modal)}.npz").touch()
    prepare_track_model(case)
    assert calls == ["load"]  # cached: left to the FMU
