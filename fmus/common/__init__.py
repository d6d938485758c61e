"""Pieces every railcosim FMU core shares (packed into each FMU's resources with its physics).

Pure Python, no FMI and no numpy: :mod:`.errors` holds the root of the project's exceptions.
"""

from .errors import ParameterError, RailcosimError, SolverError

__all__ = ["ParameterError", "RailcosimError", "SolverError"]
