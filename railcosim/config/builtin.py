"""Built-in cases of ``railcosim run``: the seed paper's four runs and their CI-sized versions.

Section 4 of the seed paper: an X2000 bogie at 200 km/h over 100 sleeper bays on stiff or soft
subsoil, with the default irregularity or a smooth rail, probes at sleeper 30. The CI size is
30 bays, probes at sleeper 15, a 0.16 s run. Each case is TOML-shaped data in the
orchestrator's case format without FMU paths (:mod:`railcosim.config.case` completes it).
"""

from __future__ import annotations

import copy
import json
from typing import Any

from railcosim_orchestrator.errors import CaseError

from .merge import merge_defaults
from .train import required_records

PAPER_SPEED = 200.0 / 3.6
"""Train speed of the paper's runs, 200 km/h (m/s)."""

DEFAULT_CASE = "paper-stiff-irregular"
"""The case ``railcosim run`` runs without an argument."""

REQUIRED_RECORDS: tuple[str, ...] = tuple(required_records("track", 2))
"""Track outputs recorded in every run of one bogie (with the instance name of the project's
track FMU in place of 'track'); a train records them per wheel
(:func:`railcosim.config.train.required_records`). The contact forces and positions are
interface variables and recorded anyway."""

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

# Defect cases (docs/defects.md): the CI-sized stiff smooth run with one defect, so the impact
# is all that excites the track. Wheel 1 starts at 5.5023 m and rolls 8.9 m in 0.16 s.
_DEFECT_CASES: dict[str, tuple[str, dict[str, Any]]] = {
    # A rounded flat (Nielsen and Igeland 1995 shape) of 80 mm and 0.5 mm (the deepest an 80 mm
    # rounded flat on a 0.55 m wheel can be is 0.59 mm, wheel_defects.py) on wheel 1; the wheel
    # turns 0.8486 rad before the flat first meets the rail, so it hits the rail at 5.97 m,
    # above sleeper 15 at 9.425 m and at 12.88 m (every 2 pi R = 3.456 m).
    "defect-wheel-flat": (
        "CI-sized stiff smooth run with a rounded wheel flat on wheel 1 (80 mm, 0.5 mm deep), "
        "impacts at 5.97, 9.43 (above the probe sleeper) and 12.88 m",
        {"name": "vehicle", "parameters": {"wheel[1].flat.length": 0.08,
                                           "wheel[1].flat.depth": 0.5e-3,
                                           "wheel[1].flat.angle": 0.8486}}),
    # A dipped joint in the middle of bay 15 (9.75 m, between sleepers 15 and 16, where joints
    # are usually suspended), total dip angle 2 alpha = 10 mrad (Jenkins et al. 1974) with 1 m
    # bent rail ends each side, 2.5 mm deep: with straight ends the wheel would leave the rail
    # where the dip begins at 200 km/h (rail_defects.py).
    "defect-dipped-joint": (
        "CI-sized stiff smooth run over a dipped rail joint at 9.75 m (total dip angle 10 mrad, "
        "1 m bent rail ends, 2.5 mm deep)",
        {"name": "track", "parameters": {"rail_defects": json.dumps(
            [{"kind": "dipped_joint", "position": 9.75, "dip_angle": 0.01, "length": 1.0,
              "shape": "bent"}])}}),
}
BUILTIN_CASES.update({name: text for name, (text, _) in _DEFECT_CASES.items()})


def _defect_case(name: str) -> dict[str, Any]:
    data = _variant("ci", "stiff", False)
    entry = copy.deepcopy(_DEFECT_CASES[name][1])
    for fmu in data["fmu"]:
        if fmu["name"] == entry["name"]:
            fmu["parameters"].update(entry["parameters"])
    return data


# Long track (issue 14, docs/track_fmu.md "Methods"): 300 bays (195 m) on the paper's stiff
# ground, integrated in time on the unreduced FE model (solver.method 'direct'; a modal
# reduction of 300 bays would take about an hour and 14-23 GB). The bogie runs 57-71 m from
# the start and 124 m or more from the end, over the default irregularity (0-80 m, no offset:
# the track FMU's start positions before the master sets any lie on it too): wheel 1 from
# 60.0023 m (wheel 2 from 57.1023 m) for 0.2 s to 71.1 m, passing the probe sleeper 101
# (65.325 m) at 0.096 s and 0.148 s.
LONG_CASES: dict[str, str] = {
    "long-stiff": "X2000 bogie at 200 km/h on a 300-bay (195 m) track on the paper's stiff "
                  "subsoil, 57-71 m from its start, unreduced FE model integrated in time "
                  "(solver.method 'direct'), default irregularity, probes at sleeper 101, "
                  "0.2 s",
}
"""Built-in long-track case name -> what it is."""

_LONG: dict[str, Any] = {
    "simulation": {"stop_time": 0.2},
    "fmu": [
        {"name": "track", "parameters": {
            "subsoil": "stiff", "bays": 300, "solver.method": "direct",
            "irregularity": "default",
            "probe_sleeper": 101, "probe_rail_x": 65.65, "probe_soil_x": 65.325}},
        {"name": "vehicle", "parameters": {"first_wheel_position": 60.0023}},
    ],
}
BUILTIN_CASES.update(LONG_CASES)


def builtin_case_data(name: str = DEFAULT_CASE) -> dict[str, Any]:
    """The TOML-shaped data of a built-in case (a fresh copy)."""
    from .train_cases import train_case_data

    if name in TRAIN_CASES:
        return train_case_data(name)
    if name in TRANSITION_CASES:
        return transition_case_data(name)
    if name not in BUILTIN_CASES:
        raise CaseError([f"unknown built-in case {name!r}; built-in cases: "
                         f"{', '.join(BUILTIN_CASES)}"], name)
    if name in _DEFECT_CASES:
        return _defect_case(name)
    if name in LONG_CASES:
        return merge_defaults(copy.deepcopy(_LONG), _variant("paper", "stiff", True))
    size, subsoil, kind = name.split("-")
    return _variant(size, subsoil, kind == "irregular")


# the train cases build on the paper case above (railcosim.config.train_cases)
from .train_cases import TRAIN_CASES  # noqa: E402

BUILTIN_CASES.update(TRAIN_CASES)

# the transition cases (docs/transitions.md) also build on the paper case
from .transition_cases import TRANSITION_CASES, transition_case_data  # noqa: E402

BUILTIN_CASES.update(TRANSITION_CASES)
