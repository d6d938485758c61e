"""Segmented Craig-Bampton reduction of the subsoil: a sparse reduced ``TrackSystem`` whose
size and factorisation cost grow linearly with the track length.

The global reductions of ``modal.py`` end in dense eigen-solves whose cost grows as the cube
of the track length. Here the soil is cut along the track into segments of
``SegmentSettings.segment_bays`` sleeper bays and each segment is reduced on its own
(component mode synthesis, Craig & Bampton 1968, AIAA J. 6:1313-1319):

* kept physical (the boundary b): every dof of the track (rail, sleepers, ballast), the soil
  dofs the track touches (the surface under the ballast footprints), the soil dofs that carry
  boundary dashpots, and every soil dof on the vertical cut lines between segments;
* the interior i of each segment is represented by its static constraint modes
  psi = -K_ii^-1 K_ib (exact static response of the interior to its boundary) and its
  fixed-interface normal modes K_ii phi = omega^2 M_ii phi below ``SegmentSettings.cutoff``,
  optionally enriched by the interior's dynamic response to the soil surface at multiples of
  the cut-off (``SegmentSettings.shifts``, moment matching as in ``modal.py``).

With V the block-local basis (identity on the kept dofs; psi and phi on each segment's
interior rows), the reduced system is M_r = V^T M V, C_r = V^T C V, K_r = V^T K V: sparse,
one dense block per segment coupled to its neighbours only through the cut lines, so that
a sparse factorisation of K_eff = K_r + (2/h) C_r + (4/h^2) M_r costs O(segments). The
returned object is a ``TrackSystem`` with T_r = T V and the kept dofs' ``free_index``, so every
observation operator, the unreduced receptance and a direct time stepper work unchanged.

Identical segments (equal interior and coupling matrices, exactly, as on a uniform track
away from its ends) share one reduction.

Pure numpy/scipy. Measurements: docs/track_segments.md.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import asdict, dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from ..common.schema import param
from .assembly import TrackSystem
from .modal import _m_orthonormal, eigsh_below
from .parameters import ParameterError, _check

__all__ = ["SegmentSettings", "SegmentReduction", "reduce_segments", "segment_reduction"]


@dataclass(frozen=True)
class SegmentSettings:
    """Settings of the segmented Craig-Bampton reduction of the soil.

    Attributes:
        segment_bays: sleeper bays per soil segment. The soil dofs on the vertical lines
            between segments stay physical; the last segment takes the remaining bays.
        cutoff: Hz, fixed-interface modes of each segment's interior below this frequency
            are kept.
        shifts: multiples of ``cutoff`` at which the interior's dynamic response to unit
            motions of the soil surface (real and imaginary parts) enters the basis. Empty:
            none.
    """

    segment_bays: int = param(4, unit=None, doc="Sleeper bays per soil segment",
                              source="measured: docs/track_segments.md")
    cutoff: float = param(400.0, unit="Hz",
                          doc="Fixed-interface modes of each soil segment below this "
                              "frequency are kept",
                          source="measured: docs/track_segments.md")
    shifts: tuple[float, ...] = param(
        (), unit=None,
        doc="Multiples of the cut-off at which the segment's response to the soil surface "
            "enters the basis, separated by spaces or commas (empty: none)",
        source="measured: docs/track_segments.md")

    def __post_init__(self) -> None:
        _check("segments", "segment_bays", self.segment_bays, integer=True, minimum=1)
        _check("segments", "cutoff", self.cutoff, positive=True)
        try:
            shifts = tuple(float(v) for v in self.shifts)
        except (TypeError, ValueError):
            raise ParameterError(f"segments.shifts = {self.shifts!r}: must be a sequence of "
                                 "positive numbers (multiples of the cut-off)") from None
        for k, v in enumerate(shifts):
            _check("segments", f"shifts[{k}]", v, positive=True)
        object.__setattr__(self, "shifts", shifts)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class SegmentReduction:
    """The reduced system and what it is made of.

    Attributes:
        system: the reduced ``TrackSystem`` (M_r, C_r, K_r on the reduced coordinates).
        basis: (n_free, n_reduced) sparse V, full free dofs from the reduced coordinates.
        kept: (n_kept,) free dofs kept physically; reduced coordinate j < n_kept is kept[j].
        segments: number of soil segments.
        distinct: number of distinct segment reductions computed (identical segments share).
        modes: (segments,) interior vectors (normal modes + shifted vectors) per segment.
    """

    system: TrackSystem
    basis: sp.csr_matrix
    kept: np.ndarray
    segments: int
    distinct: int
    modes: np.ndarray


def _soil_columns(system: TrackSystem) -> np.ndarray:
    """(n_free,) soil column index of each free dof, -1 for the track's dofs."""
    mesh = system.mesh
    col = np.full(system.n_dofs, -1, dtype=int)
    columns = np.broadcast_to(np.arange(mesh.soil_x.size), mesh.soil_u.shape)
    for ids in (mesh.soil_u, mesh.soil_w):
        f = system.free_index[ids.ravel()]
        ok = f >= 0
        col[f[ok]] = columns.ravel()[ok]
    return col


@dataclass(frozen=True)
class _Interior:
    """One segment's interior reduction: psi (n_i, n_b) and the interior basis (n_i, q)."""

    psi: np.ndarray
    basis: np.ndarray


def _reduce_interior(K: sp.csr_matrix, M: sp.csr_matrix, C: sp.csr_matrix, inner: np.ndarray,
                     bnd: np.ndarray, surface: np.ndarray, settings: SegmentSettings
                     ) -> _Interior:
    Kii = K[inner][:, inner].tocsc()
    Mii = M[inner][:, inner].tocsc()
    Kib = K[inner][:, bnd].toarray()
    lu = sla.splu(Kii)
    psi = -lu.solve(Kib)
    _, phi = eigsh_below(Kii, Mii, 2 * math.pi * settings.cutoff)
    basis = phi
    if settings.shifts and surface.size:
        Cii = C[inner][:, inner].tocsc()
        Mib = M[inner][:, bnd].toarray()
        Cib = C[inner][:, bnd].toarray()
        vectors = []
        for r in settings.shifts:
            w = 2 * math.pi * r * settings.cutoff
            Z = (Kii + 1j * w * Cii - w * w * Mii).tocsc()
            rhs = -(Kib + 1j * w * Cib - w * w * Mib)[:, surface]
            d = sla.splu(Z).solve(rhs) - psi[:, surface]
            vectors += [d.real, d.imag]
        extra = _m_orthonormal(np.hstack(vectors), Mii, basis, 1e-10)
        basis = np.hstack([basis, extra])
    return _Interior(psi=psi, basis=basis)


def _key(*mats: sp.csr_matrix) -> bytes:
    h = hashlib.sha256()
    for A in mats:
        A = A.tocsr()
        A.sort_indices()
        h.update(np.asarray(A.shape, dtype=np.int64).tobytes())
        h.update(A.indptr.astype(np.int64).tobytes())
        h.update(A.indices.astype(np.int64).tobytes())
        h.update(A.data.tobytes())
    return h.digest()


def segment_reduction(system: TrackSystem, settings: SegmentSettings | None = None
                      ) -> SegmentReduction:
    """The segmented Craig-Bampton reduction of ``system`` with its basis (see the module
    docstring). On a rigid base (no soil dof) the system is returned unchanged."""
    settings = settings or SegmentSettings()
    n = system.n_dofs
    col = _soil_columns(system)
    soil = col >= 0
    if not soil.any():
        return SegmentReduction(system=system, basis=sp.identity(n, format="csr"),
                                kept=np.arange(n), segments=0, distinct=0,
                                modes=np.zeros(0, dtype=int))
    K, M, C = (A.tocsr() for A in (system.K, system.M, system.C))
    pattern = (abs(K) + abs(M) + abs(C)).tocsr()
    pattern.data[:] = 1.0
    track = np.flatnonzero(~soil)
    # soil dofs the track touches (the ballast tie) stay physical
    touched = np.asarray(pattern[track].sum(axis=0)).ravel() > 0
    keep = ~soil | (soil & touched)
    for boundary in system.params.subsoil.boundaries:
        f = system.free_index[boundary.dashpot_dofs(system.mesh, system.params.subsoil)]
        keep[f[f >= 0]] = True
    bays = system.params.mesh.bays
    nx = system.mesh.soil_x.size - 1
    per_bay = nx // bays
    if per_bay * bays != nx:
        raise ParameterError(f"mesh: {nx} soil columns are not a whole number per bay "
                             f"({bays} bays); the segments need cut lines between bays")
    n_seg = math.ceil(bays / settings.segment_bays)
    cuts = np.arange(1, n_seg) * settings.segment_bays * per_bay
    keep |= soil & np.isin(col, cuts)
    segment_of = np.searchsorted(cuts, col, side="right")
    kept = np.flatnonzero(keep)
    position = np.full(n, -1, dtype=int)
    position[kept] = np.arange(kept.size)

    rows: list[np.ndarray] = [kept]
    cols: list[np.ndarray] = [np.arange(kept.size)]
    vals: list[np.ndarray] = [np.ones(kept.size)]
    reductions: dict[bytes, _Interior] = {}
    modes = np.zeros(n_seg, dtype=int)
    offset = kept.size
    for s in range(n_seg):
        inner = np.flatnonzero(~keep & (segment_of == s))
        if inner.size == 0:
            continue
        bnd = np.flatnonzero(np.asarray(pattern[inner].sum(axis=0)).ravel() > 0)
        bnd = bnd[keep[bnd]]
        # the track's dofs touch only kept soil dofs: a segment's interior couples with
        # kept dofs (its cut lines, the surface) and nothing of another segment
        surface = np.flatnonzero(touched[bnd])
        blocks = [A[inner][:, idx] for A in (K, M, C) for idx in (inner, bnd)]
        key = _key(*blocks) + surface.tobytes()
        red = reductions.get(key)
        if red is None:
            red = _reduce_interior(K, M, C, inner, bnd, surface, settings)
            reductions[key] = red
        q = red.basis.shape[1]
        modes[s] = q
        nb = bnd.size
        rows.append(np.repeat(inner, nb + q))
        cols.append(np.tile(np.concatenate([position[bnd], offset + np.arange(q)]),
                            inner.size))
        vals.append(np.hstack([red.psi, red.basis]).ravel())
        offset += q
    V = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(n, offset))
    Vt = V.T.tocsr()
    reduced = []
    for A in (M, C, K):
        Ar = (Vt @ (A @ V)).tocsr()
        Ar = (0.5 * (Ar + Ar.T)).tocsr()
        Ar.sum_duplicates()
        reduced.append(Ar)
    free_index = np.full(system.free_index.size, -1, dtype=int)
    ok = system.free_index >= 0
    free_index[ok] = position[system.free_index[ok]]
    out = TrackSystem(params=system.params, mesh=system.mesh, M=reduced[0], C=reduced[1],
                      K=reduced[2], T=(system.T @ V).tocsr(), free_index=free_index)
    return SegmentReduction(system=out, basis=V, kept=kept, segments=n_seg,
                            distinct=len(reductions), modes=modes)


def reduce_segments(system: TrackSystem, settings: SegmentSettings | None = None
                    ) -> TrackSystem:
    """The reduced ``TrackSystem`` of ``segment_reduction``: track dofs and the soil's
    boundary dofs physical, each segment's interior in its constraint and normal modes."""
    return segment_reduction(system, settings).system
