"""Track-ground model: FE rail, pads, sleepers, ballast rods, layered subsoil, modal reduction.

Pure numpy/scipy; the track FMU, the reference solvers and the tests import this package.
"""

from .assembly import TrackSystem, assemble, build_mesh
from .boundaries import (
    ClampedRailEnds,
    FixedBottom,
    FixedSides,
    FreeRailEnds,
    FreeSides,
    PinnedRailEnds,
    RailEnds,
    RollerSides,
    SideBoundary,
    ViscousSides,
    rail_end_boundary,
    side_boundary,
)
from .parameters import (
    BallastParameters,
    MeshParameters,
    PadParameters,
    ParameterError,
    RailParameters,
    SleeperParameters,
    SoilLayer,
    SubsoilParameters,
    TrackParameters,
)

__all__ = [
    "BallastParameters", "MeshParameters", "PadParameters", "ParameterError", "RailParameters",
    "SleeperParameters", "SoilLayer", "SubsoilParameters", "TrackParameters", "TrackSystem",
    "assemble", "build_mesh",
    "SideBoundary", "ViscousSides", "RollerSides", "FixedSides", "FreeSides", "FixedBottom",
    "RailEnds", "FreeRailEnds", "PinnedRailEnds", "ClampedRailEnds", "side_boundary",
    "rail_end_boundary",
]
