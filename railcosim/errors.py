"""All of railcosim's exceptions in one place, under one root.

Library code raises these and never exits; the command line (``railcosim.cli``) reports any
:class:`RailcosimError` as a one-line (or one-per-problem) message with exit code 1, and lets
every other exception through with its traceback, since that is a bug. The classes are defined
where they are raised (the root beside the FMU cores, which are packed alone into the FMUs);
see :mod:`railcosim_fmus.common.errors` for the hierarchy and the reason it lives there.
"""

from __future__ import annotations

from railcosim_fmus.common.errors import ParameterError, RailcosimError, SolverError
from railcosim_fmus.track_ground.cache import CacheFileError
from railcosim_fmus.track_ground.profile import ProfileFileError
from railcosim_fmus.vehicle.model import VehicleStepError
from railcosim_orchestrator.errors import (
    CaseError,
    CouplingError,
    FmuCallError,
    SettingsError,
    StepSizeTooSmallError,
)

from railcosim.build.fmubuild import FmuBuildError
from railcosim.reference.case import CaseDefinitionError
from railcosim.study.summary import SummaryError

__all__ = [
    "CacheFileError",
    "CaseDefinitionError",
    "CaseError",
    "CouplingError",
    "FmuBuildError",
    "FmuCallError",
    "ParameterError",
    "ProfileFileError",
    "RailcosimError",
    "SettingsError",
    "SolverError",
    "StepSizeTooSmallError",
    "SummaryError",
    "VehicleStepError",
]
