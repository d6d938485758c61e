"""Boundary conditions of the track-ground model, one frozen dataclass per kind of boundary.

The assembly asks each boundary for the full dofs it fixes (``fixed_dofs``) and the dashpots
it adds to the damping matrix (``dashpots``); the modal reduction asks which dofs carry those
dashpots (``dashpot_dofs``), since a damping that is not proportional to the soil's M and K
must act on dofs kept physical. A new boundary is one class here plus its name in a registry.

Three places carry a boundary:
- the two vertical ends of the subsoil section, ``SubsoilParameters.sides`` (``SideBoundary``);
- the bottom of the last soil layer, ``SubsoilParameters.bottom`` (``BottomBoundary``);
- the two ends of the rail, ``MeshParameters.rail_ends`` (``RailEnds``).

The public names ('viscous', 'roller', ... and 'free', 'pinned', 'clamped') map onto the
classes through ``side_boundary`` and ``rail_end_boundary``; the parameter dataclasses accept a
name and keep the object. In the cache key and ``TrackParameters.to_dict`` a boundary without
fields appears as its name (``Boundary.to_value``).

Dof indices are those of the full (unconstrained) dof vector of ``TrackMesh``; z is depth,
positive downward; soil node arrays are indexed [row from the surface, column along x].
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import numpy as np
import scipy.sparse as sp

from ..common.errors import ParameterError

if TYPE_CHECKING:
    from .assembly import TrackMesh
    from .parameters import SubsoilParameters

__all__ = [
    "Boundary", "SoilBoundary", "SideBoundary", "BottomBoundary", "RailEnds",
    "ViscousSides", "RollerSides", "FixedSides", "FreeSides", "FixedBottom",
    "FreeRailEnds", "PinnedRailEnds", "ClampedRailEnds",
    "SIDE_BOUNDARIES", "RAIL_END_BOUNDARIES", "side_boundary", "rail_end_boundary",
]

_NO_DOFS = np.zeros(0, dtype=int)


@dataclass(frozen=True)
class Boundary(ABC):
    """A boundary condition: the full dofs it fixes. ``name`` is its public name (the string
    the parameter fields accept)."""

    name: ClassVar[str]

    @abstractmethod
    def fixed_dofs(self, mesh: TrackMesh) -> np.ndarray:
        """Full-dof indices held at zero displacement (int array, may repeat)."""

    def to_value(self) -> str | dict[str, Any]:
        """Plain value for ``TrackParameters.to_dict`` and the cache key: the name, or with
        fields of its own ``{"type": name, field: value, ...}``."""
        own = {f.name: getattr(self, f.name) for f in fields(self)}
        return {"type": self.name, **own} if own else self.name


@dataclass(frozen=True)
class SoilBoundary(Boundary):
    """A boundary of the subsoil section: fixed dofs and, optionally, boundary dashpots."""

    def dashpots(self, mesh: TrackMesh, subsoil: SubsoilParameters) -> sp.coo_matrix:
        """(n_full, n_full) damping the boundary adds, N s/m; none by default.

        COO with one entry per node and element face, duplicates not summed: the assembly
        appends the triplets to its own, so the sum happens in one place and in one order.
        """
        return sp.coo_matrix((mesh.n_full, mesh.n_full))

    def dashpot_dofs(self, mesh: TrackMesh, subsoil: SubsoilParameters) -> np.ndarray:
        """Full dofs that carry this boundary's dashpots (sorted, unique)."""
        return np.unique(self.dashpots(mesh, subsoil).row).astype(int)


@dataclass(frozen=True)
class SideBoundary(SoilBoundary):
    """Boundary at the two vertical ends (x = 0 and x = track length) of the soil section."""


@dataclass(frozen=True)
class BottomBoundary(SoilBoundary):
    """Boundary at the bottom of the last soil layer."""


def _side_nodes(ids: np.ndarray) -> np.ndarray:
    """Full dofs of one component (``mesh.soil_u`` or ``soil_w``) on both side columns."""
    return ids[:, [0, -1]].ravel()


@dataclass(frozen=True)
class ViscousSides(SideBoundary):
    """Absorbing ends: Lysmer & Kuhlemeyer (1969, J. Eng. Mech. Div. ASCE 95:859-877) dashpots.

    Per unit area of the end face, rho c_p [N s/m^3] on the normal (horizontal u) and
    rho c_s [N s/m^3] on the tangential (vertical w) velocity, with each layer's density and
    wave speeds; lumped to the nodes: a node gets half the face area (height x
    ``subsoil.width``) of each element edge it bounds. Nothing is fixed.
    """

    name: ClassVar[str] = "viscous"

    def fixed_dofs(self, mesh: TrackMesh) -> np.ndarray:
        return _NO_DOFS

    def dashpots(self, mesh: TrackMesh, subsoil: SubsoilParameters) -> sp.coo_matrix:
        zs = mesh.soil_z
        dofs: list[int] = []
        values: list[float] = []
        for col in (0, -1):
            for row in range(zs.size - 1):
                layer = subsoil.layers[mesh.soil_layer_of_row[row]]
                half = 0.5 * (zs[row + 1] - zs[row]) * subsoil.width  # m^2 per edge node
                for r in (row, row + 1):
                    dofs += [mesh.soil_u[r, col], mesh.soil_w[r, col]]
                    values += [layer.density * layer.p_wave_speed * half,
                               layer.density * layer.shear_wave_speed * half]
        return sp.coo_matrix((values, (dofs, dofs)), shape=(mesh.n_full, mesh.n_full))


@dataclass(frozen=True)
class RollerSides(SideBoundary):
    """Roller ends: horizontal displacement u = 0, vertical w free (symmetry planes; waves
    reflect). No dashpots."""

    name: ClassVar[str] = "roller"

    def fixed_dofs(self, mesh: TrackMesh) -> np.ndarray:
        return _side_nodes(mesh.soil_u)


@dataclass(frozen=True)
class FixedSides(SideBoundary):
    """Clamped ends: u = w = 0 on both end faces (waves reflect). No dashpots."""

    name: ClassVar[str] = "fixed"

    def fixed_dofs(self, mesh: TrackMesh) -> np.ndarray:
        return np.concatenate([_side_nodes(mesh.soil_u), _side_nodes(mesh.soil_w)])


@dataclass(frozen=True)
class FreeSides(SideBoundary):
    """Traction-free ends: nothing fixed, no dashpots."""

    name: ClassVar[str] = "free"

    def fixed_dofs(self, mesh: TrackMesh) -> np.ndarray:
        return _NO_DOFS


@dataclass(frozen=True)
class FixedBottom(BottomBoundary):
    """Rigid bedrock under the last layer: u = w = 0 on the bottom row of soil nodes (under the
    paper's 8 m of soil, Section 4; a viscous bottom alone would leave the static problem
    without support). No dashpots."""

    name: ClassVar[str] = "fixed"

    def fixed_dofs(self, mesh: TrackMesh) -> np.ndarray:
        return np.concatenate([mesh.soil_u[-1], mesh.soil_w[-1]])


@dataclass(frozen=True)
class RailEnds(Boundary):
    """Boundary condition of the rail at both of its ends (x = 0 and x = track length)."""


def _rail_end_nodes(ids: np.ndarray) -> np.ndarray:
    return ids[[0, -1]]


@dataclass(frozen=True)
class FreeRailEnds(RailEnds):
    """Free ends: no shear force or moment (the half-bay overhang ends in the air)."""

    name: ClassVar[str] = "free"

    def fixed_dofs(self, mesh: TrackMesh) -> np.ndarray:
        return _NO_DOFS


@dataclass(frozen=True)
class PinnedRailEnds(RailEnds):
    """Pinned ends: deflection w = 0, rotation free (simply supported beam)."""

    name: ClassVar[str] = "pinned"

    def fixed_dofs(self, mesh: TrackMesh) -> np.ndarray:
        return _rail_end_nodes(mesh.rail_w)


@dataclass(frozen=True)
class ClampedRailEnds(RailEnds):
    """Clamped ends: deflection w = 0 and cross-section rotation theta = 0."""

    name: ClassVar[str] = "clamped"

    def fixed_dofs(self, mesh: TrackMesh) -> np.ndarray:
        return np.concatenate([_rail_end_nodes(mesh.rail_w), _rail_end_nodes(mesh.rail_theta)])


#: Public names of the side boundaries, in the order the error messages list them.
SIDE_BOUNDARIES: dict[str, type[SideBoundary]] = {
    c.name: c for c in (ViscousSides, RollerSides, FixedSides, FreeSides)}
#: Public names of the rail-end boundaries.
RAIL_END_BOUNDARIES: dict[str, type[RailEnds]] = {
    c.name: c for c in (FreeRailEnds, PinnedRailEnds, ClampedRailEnds)}

_B = TypeVar("_B", bound=Boundary)


def _choose(where: str, value: Any, kind: type[_B], registry: dict[str, type[_B]]) -> _B:
    """``value`` if it is a ``kind`` already, else the registered class of that name."""
    if isinstance(value, kind):
        return value
    if isinstance(value, str) and value in registry:
        return registry[value]()
    raise ParameterError(f"{where} = {value!r}: must be one of {', '.join(registry)} "
                         f"(or a {kind.__name__})")


def side_boundary(name: str | SideBoundary, where: str = "subsoil.sides") -> SideBoundary:
    """The side boundary called ``name`` ('viscous', 'roller', 'fixed', 'free'); an object
    passes through. Raises ``ParameterError`` naming ``where``, the value and the names."""
    # abstract ``kind``: mypy refuses an abstract class as type[T] (python/mypy#4717)
    return _choose(where, name, SideBoundary, SIDE_BOUNDARIES)  # type: ignore[type-abstract]


def rail_end_boundary(name: str | RailEnds, where: str = "mesh.rail_ends") -> RailEnds:
    """The rail-end boundary called ``name`` ('free', 'pinned', 'clamped'); an object passes
    through. Raises ``ParameterError`` naming ``where``, the value and the names."""
    # abstract ``kind`` (see side_boundary)
    return _choose(where, name, RailEnds, RAIL_END_BOUNDARIES)  # type: ignore[type-abstract]
