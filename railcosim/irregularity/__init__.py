"""Vertical track irregularities (longitudinal level): spectra, synthesis, import, evaluation.

The public API is that of :mod:`railcosim.irregularity.profiles` (its ``__all__``); the part the
track FMU evaluates (profile, CSV reader, validation helpers) is defined in
:mod:`railcosim_fmus.track_ground.profile` and re-exported from there.
"""

from . import profiles
from .profiles import *  # noqa: F403  (the names are listed once, in profiles.__all__)

__all__ = list(profiles.__all__)
