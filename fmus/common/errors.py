"""The root of railcosim's exceptions, defined in the lowest layer so that every layer shares it.

Every error that library code raises for bad input or a failed run derives from
:class:`RailcosimError`; the command line reports exactly these (one handler,
``railcosim.cli``), while any other exception is a bug and keeps its traceback. The root lives
here, beside the FMU cores, because those are packed alone into the FMUs' resources and must
not import the application layer; the master (``orchestrator``) and the application
(``railcosim``) derive their errors from the same class. Each error also derives from the
built-in it replaces (``ValueError`` for bad input, ``RuntimeError`` for failed runs), so
existing ``except ValueError`` code keeps working.

The hierarchy (``railcosim.errors`` lists it with the classes themselves):

- ``RailcosimError``
  - ``ParameterError`` (ValueError): an invalid model parameter (track, vehicle, profile);
  - ``SolverError`` (RuntimeError): a solver of the model did not converge;
  - ``VehicleStepError`` (ValueError): a vehicle step or initialisation cannot be done;
  - ``ProfileFileError`` (ValueError): an unreadable irregularity profile file;
  - ``CacheFileError`` (ValueError): a damaged or foreign modal cache file (recomputed);
  - ``CouplingError`` (ValueError): problems of a coupled system, before anything runs;
    - ``CaseError``: problems of a case file;
  - ``SettingsError`` (ValueError): an invalid setting of the master or its outputs;
  - ``FmuCallError`` (RuntimeError): an FMU returned fmi2Error or fmi2Fatal;
  - ``StepSizeTooSmallError`` (RuntimeError): the master cannot complete a step;
  - ``CaseDefinitionError`` (ValueError): a reference case cannot be built;
  - ``FmuBuildError`` (RuntimeError): building or validating an FMU failed;
  - ``SummaryError`` (ValueError): a run summary cannot be computed as asked.
"""

from __future__ import annotations

__all__ = ["ParameterError", "RailcosimError", "SolverError"]


class RailcosimError(Exception):
    """Root of every error railcosim raises for bad input or a run that cannot go on."""


class ParameterError(RailcosimError, ValueError):
    """An invalid model parameter; the message names the field, the value and what is allowed."""


class SolverError(RailcosimError, RuntimeError):
    """A solver of the model did not converge (e.g. the contact Newton iteration); the message
    says which, with its last correction or residual."""
