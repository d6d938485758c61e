"""Segmented Craig-Bampton reduction of the subsoil: a sparse reduced ``TrackSystem`` whose
size and sparse factorisation grow linearly with the track length (block-local basis).

The global reductions of ``modal.py`` end in dense eigen-solves whose cost grows as the cube
of the track length. Here the soil is cut along the track into segments of
``SegmentSettings.segment_bays`` sleeper bays and each segment is reduced on its own
(component mode synthesis, Craig & Bampton 1968, AIAA J. 6:1313-1319):

* kept physical (the boundary b): every dof of the track (rail, sleepers, ballast), the soil
  dofs the track touches (the surface under the ballast footprints), the soil dofs that carry
  boundary dashpots, and every soil dof on the vertical cut lines between segments;
* the interior i of each segment is represented by its static constraint modes
  psi = -K_ii^-1 K_ib (exact static response of the interior to its boundary), its
  fixed-interface normal modes K_ii phi = omega^2 M_ii phi below ``SegmentSettings.cutoff``,
  and the part psi does not give of the soil's exact response to the ballast loads at
  ``SegmentSettings.shifts`` (multi-point rational Krylov moment matching, as ``modal.py``'s
  soil shifts), compressed per segment.

With V the block-local basis (identity on the kept dofs; psi and phi on each segment's
interior rows), the reduced system is M_r = V^T M V, C_r = V^T C V, K_r = V^T K V: sparse,
one dense block per segment coupled to its neighbours only through the cut lines, so that
the fill of a sparse factorisation of K_eff = K_r + (2/h) C_r + (4/h^2) M_r grows as the
number of segments. The
returned object is a ``TrackSystem`` with T_r = T V and the kept dofs' ``free_index``, so every
observation operator, the unreduced receptance and a direct time stepper work unchanged.

Identical segments (equal interior and coupling matrices, exactly, as on a uniform track)
share one constraint- and normal-mode reduction. The shifted responses are solved on the
whole soil by default (``window_bays=0``): one sparse factorisation per shift, and each
segment takes the loads whose response reaches it above ``shift_tolerance``.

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
from .parameters import ParameterError, _check, _check_multiples

__all__ = ["SegmentSettings", "SegmentReduction", "reduce_segments", "segment_reduction"]


@dataclass(frozen=True)
class SegmentSettings:
    """Settings of the segmented Craig-Bampton reduction of the soil.

    Defaults measured on the paper's 30-bay track against the unreduced model (rail
    receptances above a sleeper, at midspan and a transfer, 150 frequencies in 5 Hz-1 kHz;
    docs/track_segments.md): stiff ground (default mesh) within 0.001 %, soft ground with
    the fine mesh (6 elements per shear wavelength at 80 Hz) within 1.3 % in every band.

    Attributes:
        segment_bays: sleeper bays per soil segment; the soil dofs on the vertical lines
            between segments stay physical; the last segment takes the remaining bays.
            4: on the soft fine mesh 8 bays need 35 % more vectors per bay for 3x the error
            in 80-400 Hz, 2 bays double the physical cut-line dofs.
        cutoff: Hz, fixed-interface modes of each segment's interior below this frequency
            are kept; also the unit of ``shifts``. 50 Hz: the shifted responses carry the
            band above it (plain modes to 200 Hz still err by 25 % in 80-400 Hz on soft
            ground).
        shifts: multiples of ``cutoff`` at which the soil's exact response to the track's
            loads (one per ballast rod, real and imaginary parts, with the soil damping and
            the boundary dashpots) enters each segment's basis (multi-point rational Krylov
            moment matching, Grimme 1997, as ``modal.py``'s soil_shifts). Default
            (0.5, 1, 1.5, 2, 3, 4, 6, 8), i.e. 25-400 Hz: with five shifts (0.5-8) the soft
            track errs by up to 7 % in 40-400 Hz. Empty: none.
        shift_tolerance: relative M-norm (of the largest) below which a direction of a
            segment's shifted responses is dropped. 1e-4: soft track within 1.3 %; 1e-3
            keeps 21 % fewer vectors for 2.6 % (80-400 Hz).
        window_bays: 0 (default): the shifted responses are solved on the whole soil (one
            sparse factorisation per shift); n > 0: on the segment and n bays each side,
            the soil beyond held fixed (cost independent of the track length, shared by
            identical windows). Windows of 3 bays err by 16 % on soft ground (waves below
            100 Hz travel the whole 30-bay track), 0.8 % on stiff ground.
    """

    segment_bays: int = param(4, unit=None, doc="Sleeper bays per soil segment",
                              source="measured on the 30-bay soft track, "
                                     "docs/track_segments.md")
    cutoff: float = param(50.0, unit="Hz",
                          doc="Fixed-interface modes of each soil segment below this "
                              "frequency are kept; unit of the shifts",
                          source="measured on the 30-bay soft track, docs/track_segments.md")
    shifts: tuple[float, ...] = param(
        (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0), unit=None,
        doc="Multiples of the cut-off at which the soil's response to the ballast loads "
            "enters each segment's basis, separated by spaces or commas (empty: none)",
        source="rational Krylov moment matching (Grimme 1997); measured, "
               "docs/track_segments.md")
    shift_tolerance: float = param(1e-4, unit="1",
                                   doc="Relative M-norm below which a direction of a "
                                       "segment's shifted responses is dropped",
                                   source="measured on the 30-bay soft track, "
                                          "docs/track_segments.md")
    window_bays: int = param(0, unit=None,
                             doc="Bays of soil on each side of a segment in the solves of "
                                 "its shifted responses (0: the whole soil)",
                             source="windows of 3 bays err 16 % on soft ground, "
                                    "docs/track_segments.md")

    def __post_init__(self) -> None:
        _check("segments", "window_bays", self.window_bays, integer=True, minimum=0)
        _check("segments", "shift_tolerance", self.shift_tolerance, positive=True, lt=1.0)
        _check("segments", "segment_bays", self.segment_bays, integer=True, minimum=1)
        _check("segments", "cutoff", self.cutoff, positive=True)
        object.__setattr__(self, "shifts", _check_multiples("segments", "shifts", self.shifts,
                                                            "the cut-off"))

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


def _reduce_interior(K: sp.csr_matrix, M: sp.csr_matrix, inner: np.ndarray, bnd: np.ndarray,
                     settings: SegmentSettings) -> _Interior:
    """Constraint modes and fixed-interface modes below the cut-off of one segment."""
    Kii = K[inner][:, inner].tocsc()
    Mii = M[inner][:, inner].tocsc()
    psi = -sla.splu(Kii).solve(K[inner][:, bnd].toarray())
    _, phi = eigsh_below(Kii, Mii, 2 * math.pi * settings.cutoff)
    return _Interior(psi=psi, basis=phi)


def _window_responses(K: sp.csr_matrix, M: sp.csr_matrix, C: sp.csr_matrix,
                      window: np.ndarray, track: np.ndarray, frequencies: list[float]
                      ) -> list[np.ndarray]:
    """Response of the soil in ``window`` (free dofs; the soil outside held fixed) to the
    track's loads on it, one column per track dof that loads it (the ballast rod bottoms),
    real and imaginary parts at each frequency: Z(f) u = -K_wt e, Z = K + i w C - w^2 M on the
    window. Rows: the window's dofs."""
    Kwt = K[window][:, track]
    loaded = np.flatnonzero(np.asarray(abs(Kwt).sum(axis=0)).ravel() > 0)
    load = -Kwt[:, loaded].toarray().astype(complex)
    Kww, Cww, Mww = (A[window][:, window] for A in (K, C, M))
    out = []
    for f in frequencies:
        w = 2 * math.pi * f
        u = sla.splu((Kww + 1j * w * Cww - w * w * Mww).tocsc()).solve(load)
        out += [u.real, u.imag]
    return out


def _project_segment(A: sp.csr_matrix, inner: np.ndarray, bnd: np.ndarray,
                     bnd_reduced: np.ndarray, W: np.ndarray, targets: np.ndarray,
                     out: list) -> None:
    """Append one segment's terms of V^T A V as dense blocks (rows, cols, values): with
    V = S_kept + S_inner W Q, the couplings A_bi W (and their transpose) and W^T A_ii W, in
    dense products (the interior couples with the kept dofs only through ``bnd``)."""
    Aii = A[inner][:, inner]
    Abi_W = A[bnd][:, inner] @ W  # (n_bnd, m)
    Wt_Aib = (A[inner][:, bnd].T @ W).T  # (m, n_bnd): W^T A_ib
    out.append((bnd_reduced, targets, Abi_W))
    out.append((targets, bnd_reduced, Wt_Aib))
    out.append((targets, targets, W.T @ (Aii @ W)))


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
    blocks: tuple[list, list, list] = ([], [], [])
    enriched: dict[bytes, np.ndarray] = {}
    responses: dict[bytes, list[np.ndarray]] = {}
    frequencies = [r * settings.cutoff for r in settings.shifts]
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
        key = _key(*(A[inner][:, idx] for A in (K, M) for idx in (inner, bnd)))
        red = reductions.get(key)
        if red is None:
            red = _reduce_interior(K, M, inner, bnd, settings)
            reductions[key] = red
        basis = red.basis
        if frequencies:
            # the soil of this segment and window_bays on each side, fixed beyond; 0: all
            if settings.window_bays == 0:
                window = np.flatnonzero(soil)
                wkey = b"all"
            else:
                b0 = s * settings.segment_bays
                b1 = min(bays, b0 + settings.segment_bays)
                lo = max(0, b0 - settings.window_bays) * per_bay
                hi = min(bays, b1 + settings.window_bays) * per_bay
                inside = soil & (col >= lo) & (col <= hi)
                inside &= ~((col == lo) & (lo > 0)) & ~((col == hi) & (hi < nx))
                window = np.flatnonzero(inside)
                wkey = _key(*(A[window][:, window] for A in (K, M, C)), K[window][:, track])
            where = np.full(n, -1, dtype=int)
            where[window] = np.arange(window.size)
            us = responses.get(wkey)
            if us is None:
                us = _window_responses(K, M, C, window, track, frequencies)
                responses[wkey] = us
            ekey = key + wkey + where[inner].tobytes() + where[bnd].tobytes()
            extra = enriched.get(ekey) if settings.window_bays else None
            if extra is None:
                # the part of the shifted responses that the constraint modes do not give,
                # of the loads whose response reaches this segment (above the tolerance of
                # the largest: on a long track most loads are far away)
                parts = []
                for u in us:
                    ui = u[where[inner]]
                    size = np.abs(ui).max(axis=0)
                    near = size > settings.shift_tolerance * max(size.max(), 1e-300)
                    ub = np.where(where[bnd, None] >= 0, u[np.maximum(where[bnd], 0)][:, near],
                                  0.0)
                    parts.append(ui[:, near] - red.psi @ ub)
                d = np.hstack(parts)
                if d.shape[1] > d.shape[0] // 2:
                    # more responses than the interior can hold: their range first (an SVD
                    # costs n_i^2 per column, the Gram matrix below columns^2 per row)
                    U, S, _ = np.linalg.svd(d, full_matrices=False)
                    d = U[:, S > 1e-3 * settings.shift_tolerance * max(S[0], 1e-300)] * \
                        S[S > 1e-3 * settings.shift_tolerance * max(S[0], 1e-300)]
                extra = _m_orthonormal(d, M[inner][:, inner], basis,
                                       settings.shift_tolerance**2)
                enriched[ekey] = extra
            basis = np.hstack([basis, extra])
        q = basis.shape[1]
        modes[s] = q
        W = np.hstack([red.psi, basis])
        targets = np.concatenate([position[bnd], offset + np.arange(q)])
        rows.append(np.repeat(inner, W.shape[1]))
        cols.append(np.tile(targets, inner.size))
        vals.append(W.ravel())
        for A, out_blocks in zip((M, C, K), blocks, strict=True):
            _project_segment(A, inner, bnd, position[bnd], W, targets, out_blocks)
        offset += q
    V = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(n, offset))
    reduced = []
    for A, out_blocks in zip((M, C, K), blocks, strict=True):
        # the kept dofs' own block, then each segment's terms (interiors of two segments
        # never couple: the cut lines between them are kept)
        Akk = A[kept][:, kept].tocoo()
        r_, c_, v_ = [Akk.row], [Akk.col], [Akk.data]
        for br, bc, bv in out_blocks:
            r_.append(np.repeat(br, bc.size))
            c_.append(np.tile(bc, br.size))
            v_.append(bv.ravel())
        Ar = sp.csr_matrix((np.concatenate(v_), (np.concatenate(r_), np.concatenate(c_))),
                           shape=(offset, offset))
        Ar.sum_duplicates()
        reduced.append((0.5 * (Ar + Ar.T)).tocsr())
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
