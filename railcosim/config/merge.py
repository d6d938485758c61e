"""Merging a user's case data over a default case (see :mod:`railcosim.config.case`).

Tables are merged key by key; arrays replace the default's; ``[[fmu]]`` entries named like a
default entry and without a ``path`` are merged over it, the default entries the user does not
name are kept. Nothing is validated here: values of the wrong kind are kept as written so that
the case loader reports them.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any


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

