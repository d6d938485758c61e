"""The error type of the track-ground model's parameters (own module so that the parameter
dataclasses and the boundary classes they hold can both raise it)."""

from __future__ import annotations

__all__ = ["ParameterError"]


class ParameterError(ValueError):
    """An invalid model parameter; the message names the field, the value and what is allowed."""
