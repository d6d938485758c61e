"""TOML text of case data, with comments (``railcosim case``, ``case.toml`` of a run).

Floats are written in their shortest round-tripping form, powers of ten as ``8.0e7``; tables,
arrays of tables, scalars and arrays of scalars are supported (what case files hold).
"""

from __future__ import annotations

import json
import math
import re
import textwrap
from collections.abc import Mapping
from typing import Any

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


def comment_lines(text: str) -> list[str]:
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


def emit_table(path: tuple[str, ...], table: Mapping[str, Any], lines: list[str], array: bool,
          comments: Mapping[tuple[str, ...], str]) -> None:
    header = ".".join(_key(p) for p in path)
    if path:
        lines.append("")
        if path in comments:
            lines.extend(comment_lines(comments[path]))
        lines.append(f"[[{header}]]" if array else f"[{header}]")
    nested = []
    for key, value in table.items():
        if isinstance(value, Mapping) or _is_table_array(value):
            nested.append((key, value))
            continue
        comment = comments.get((*path, key))
        if comment:
            lines.extend(comment_lines(comment))
        lines.append(f"{_key(key)} = {_value(value)}")
    for key, value in nested:
        if isinstance(value, Mapping):
            emit_table((*path, key), value, lines, False, comments)
        else:
            for item in value:
                emit_table((*path, key), item, lines, True, comments)


def toml_text(data: Mapping[str, Any], header: list[str] | None = None,
              comments: Mapping[tuple[str, ...], str] | None = None) -> str:
    """TOML text of case data (tables, arrays of tables, scalars, arrays of scalars).

    ``comments`` maps a key path, e.g. ``("simulation", "stop_time")`` or ``("fmu",)``, to a
    comment written above the key or table header. Paths inside arrays of tables omit the
    index, so the comment of ``("fmu", "parameters", "speed")`` goes to every ``speed``.
    """
    lines = [line for text in header or [] for line in comment_lines(text)]
    emit_table((), data, lines, False, comments or {})
    return "\n".join(lines).lstrip("\n") + "\n"

