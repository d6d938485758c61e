"""Complex modal reduction of the track-ground model (paper Eqs. 9-15) and its use.

The paper solves the complex eigenproblem of the first-order form (Eq. 11) of the whole
track-ground model. At the paper's size (about 7,400 dofs, of which 6,400 in the soil) that is
out of reach densely, and the soil alone has some 1,800 real modes below 200 Hz. The reduction
therefore goes in three steps, each a projection of the same model:

1. Component mode synthesis of the subsoil (Craig & Bampton 1968, AIAA J. 6:1313-1319): the
   soil dofs that touch the ballast (its surface) stay physical, the inner soil is represented
   by its static constraint modes plus its fixed-interface modes below
   ``ModalParameters.soil_cutoff``, plus its dynamic response to the ballast loads at a few
   frequencies above that cut-off (``ModalParameters.soil_shifts``), which carries the band
   where the truncated soil modes are too dense to keep.
2. Real (undamped) modes of the reduced system below ``ModalParameters.cutoff``.
3. The complex modes of the damped system projected on those real modes (the paper's Eq. 11
   with non-proportional damping from pads, ballast, soil and boundary dashpots), normalised as
   in Eq. 15: diag(a_n) = P^T A P, diag(b_n) = P^T B P, here with a_n = 1 and b_n = -lambda_n.

What the truncation leaves out is put back quasi-statically: the residual flexibility
K^-1 - Phi Omega^-2 Phi^T of the rail dofs (static correction, the modal acceleration method of
Craig 1981, Structural Dynamics, ch. 14) so that the modal model's static response equals the
direct sparse solve, and the receptance converges below the cut-off.

Cost: steps 2 and 3 are dense, O(r^3) and O(m^3) in the size r of the soil-reduced system
and the number m of real modes, both proportional to the track length; everything that
follows them (complex shapes, static solve, residual flexibility) is formed only on the rows
that the rail and the probes read. Complex modes from frequency slices of the real-mode basis
were tried and do not pay: the damping couples the real modes over most of the spectrum
(measurements in docs/track_fmu.md, "Cost of the reduction for long tracks").

Everything here is pure numpy/scipy. Caching on disk lives in ``cache.py``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
import scipy.linalg as sl
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from ..common.schema import param
from .assembly import TrackSystem
from .parameters import ParameterError, _check, _check_multiples
from .rail import locate_on_rail, rail_shear_ratios

__all__ = [
    "ModalParameters",
    "ModalModel",
    "RailPoint",
    "reduce",
    "real_modes",
    "complex_modes",
    "RealModes",
    "count_below",
    "eigsh_below",
    "dense_eigh_below",
    "exponential_step_coefficients",
    "quadratic_step_coefficient",
]


@dataclass(frozen=True)
class ModalParameters:
    """Settings of the modal reduction.

    Attributes:
        cutoff: Hz, real modes of the (soil-reduced) track-ground model below this frequency are
            kept. 2000 Hz: on a rigid base, modal and unreduced rail receptances agree within
            1 % below half of it, which covers the pinned-pinned resonance (about 910 Hz).
        soil_cutoff: Hz, fixed-interface subsoil modes below this frequency are kept in the
            component mode synthesis. 100 Hz: the default 0.5 m soil mesh resolves shear
            waves in the embankment (124 m/s) only to some 25-50 Hz, so the soil modes above
            are mesh modes. Above this cut-off the soil's response comes from the shifted
            vectors (``soil_shifts``): the receptance with soil agrees with the unreduced one
            within 1 % below about 0.8 times this value and above about 4 times it, and within
            about 1.3 % in between (measured on the 30-bay and the paper's stiff mesh; without
            shifted vectors up to 40 %).
        max_soil_modes: upper bound on the fixed-interface soil modes. When more than this
            many lie below ``soil_cutoff`` (soft ground: 1,760 below 100 Hz on the paper's
            mesh), the soil cut-off is lowered to the frequency that keeps this many (found by
            Sturm counts) and reported as ``ModalModel.soil_cutoff_used``. 600 keeps the cold
            reduction of the paper's mesh under a minute on a 2-core machine.
        soil_shifts: frequencies, as multiples of the soil cut-off used, at which the
            soil's exact dynamic response to the ballast loads (real and imaginary parts,
            with the soil damping) is added to the soil basis: a multi-point rational Krylov
            enrichment (moment matching at each shift; Grimme 1997, PhD thesis, Univ.
            Illinois) that carries the soil above ``soil_cutoff``, where its fixed-interface
            modes are too dense to keep. Each shift adds two vectors per sleeper. Default
            (1.1, 1.5, 2.2, 3.5): on the 30-bay stiff track the receptance error in
            80-400 Hz falls from 40 % (no shift) to under 1 % with 2.0x the soil vectors of one
            Krylov block. Empty: none.
        soil_krylov_order: blocks of inertia-relief vectors of the soil constraint modes
            (0, the default with shifts: none). Each block carries the soil's inertia above
            ``soil_cutoff`` one order further in frequency about zero, which does not converge
            above the first truncated soil mode; each adds about as many vectors as the soil
            has interface dofs. 1 was the default before ``soil_shifts``.
        damping_augmentation: relative singular-value threshold of the damping-force Ritz
            vectors added to the modes (0 switches them off). 1e-2: with it, the modal
            receptance of the damped track on a rigid base agrees with the unreduced one to
            about 0.1 % below half the cut-off; without it, to about 4-7 %.
        static_correction: add the residual flexibility of the truncated modes at the rail
            (and probe) dofs, so the static response is exact.
    """

    cutoff: float = param(2000.0, unit="Hz",
                          doc="Modes below this frequency are kept (plus a static correction)",
                          source="rigid base: < 1 % receptance error below half of it")
    soil_cutoff: float = param(100.0, unit="Hz",
                               doc="Fixed-interface subsoil modes below this frequency are "
                                   "kept in the soil's component mode synthesis",
                               source="the 0.5 m soil mesh resolves shear waves to 25-50 Hz")
    max_soil_modes: int = param(600, unit=None,
                                doc="At most this many soil modes: the soil cut-off is "
                                    "lowered to keep them (soft ground)",
                                source="cold reduction of the paper mesh under a minute")
    soil_shifts: tuple[float, ...] = param(
        (1.1, 1.5, 2.2, 3.5), unit=None,
        doc="Multiples of the soil cut-off at which the soil's dynamic response to the "
            "ballast loads enters the model, separated by spaces or commas (empty: none)",
        source="rational Krylov moment matching (Grimme 1997); 30-bay stiff receptance "
               "within 1 % in 80-400 Hz")
    soil_krylov_order: int = param(0, unit=None,
                                   doc="Blocks of inertia-relief vectors of the soil "
                                       "constraint modes (0: none)",
                                   source="1 was the default before soil_shifts")
    damping_augmentation: float = param(1e-2, unit="1",
                                        doc="Relative singular-value threshold of the "
                                            "damping-force Ritz vectors (0: off)",
                                        source="receptance within 0.1 % on a rigid base")
    static_correction: bool = param(True, unit=None,
                                    doc="Add the residual flexibility of the truncated modes "
                                        "at the rail and the probes",
                                    source="static response exact")

    def __post_init__(self) -> None:
        _check("modal", "cutoff", self.cutoff, positive=True)
        _check("modal", "soil_cutoff", self.soil_cutoff, positive=True)
        _check("modal", "soil_krylov_order", self.soil_krylov_order, integer=True, minimum=0)
        object.__setattr__(self, "soil_shifts", _check_multiples(
            "modal", "soil_shifts", self.soil_shifts, "the soil cut-off"))
        _check("modal", "max_soil_modes", self.max_soil_modes, integer=True, minimum=0)
        _check("modal", "damping_augmentation", self.damping_augmentation, nonnegative=True,
               lt=1.0)
        if not isinstance(self.static_correction, bool):
            raise ParameterError(f"modal.static_correction = {self.static_correction!r}: must "
                                 "be true or false")

    def to_dict(self) -> dict:
        return asdict(self)


EigenSolver = Callable[[sp.spmatrix, sp.spmatrix, float], tuple[np.ndarray, np.ndarray]]
DenseEigenSolver = Callable[[np.ndarray, np.ndarray, float], tuple[np.ndarray, np.ndarray]]


def count_below(K: sp.spmatrix, M: sp.spmatrix, omega: float) -> int | None:
    """Number of eigenvalues w^2 < omega^2 of K v = w^2 M v by Sylvester's law of inertia.

    Factorises K - omega^2 M with a symmetric fill-reducing ordering and no off-diagonal
    pivoting, so that U's diagonal carries the inertia. Returns None when SuperLU had to pivot
    (the count would not be reliable).
    """
    A = (K - omega**2 * M).tocsc()
    try:
        lu = sla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                      options={"SymmetricMode": True})
    except RuntimeError:
        return None
    if not np.array_equal(lu.perm_r, lu.perm_c):
        return None
    return int(np.sum(lu.U.diagonal() < 0))


def dense_eigh_below(K: np.ndarray, M: np.ndarray, omega_max: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """All eigenpairs K v = w^2 M v with w < omega_max (rad/s) of dense symmetric K, M (M
    positive definite), M-normalised, ascending. Only the eigenvectors below the limit are
    computed (LAPACK's subset driver): the tridiagonal reduction stays O(n^3), the eigenvectors
    cost O(n^2 k) for the k kept instead of O(n^3) for all."""
    top = omega_max**2
    if not top > 0:
        return np.zeros(0), np.zeros((K.shape[0], 0))
    w2, v = sl.eigh(K, M, subset_by_value=(-np.inf, top), check_finite=False)
    return w2, v


def eigsh_below(K: sp.spmatrix, M: sp.spmatrix, omega_max: float, slice_size: int = 150
                ) -> tuple[np.ndarray, np.ndarray]:
    """All eigenpairs K v = w^2 M v with w < omega_max (rad/s), M-normalised, ascending.

    Small problems are solved densely; large ones by shift-invert Lanczos (ARPACK). With a
    Sturm count of more than ``2 * slice_size`` pairs, the interval [0, omega_max^2) is sliced
    into windows of about ``slice_size`` pairs each, each solved around its centre for exactly
    the pairs that Sturm counts at its edges give (spectrum slicing: the cost of Lanczos grows
    with the square of the pairs asked for, so slices are several times cheaper than one run
    for all). Otherwise, or when a slice does not return its count, one run around 0 asks for
    the counted pairs (or grows the request until the largest pair found lies above omega_max
    when the count is not available).
    """
    n = K.shape[0]
    if n <= 2500:
        return dense_eigh_below(K.toarray(), M.toarray(), omega_max)
    count = count_below(K, M, omega_max)
    if count is not None and count > 2 * slice_size:
        sliced = _eigsh_sliced(K, M, omega_max**2, count, slice_size)
        if sliced is not None:
            return sliced
    k = min(n - 2, count + 5) if count is not None else min(n - 2, 200)
    while True:
        if k <= 0:
            return np.zeros(0), np.zeros((n, 0))
        w2, v = sla.eigsh(K.tocsc(), k=k, M=M.tocsc(), sigma=0.0, which="LM")
        order = np.argsort(w2)
        w2, v = w2[order], v[:, order]
        if w2[-1] >= omega_max**2 or k >= n - 2:
            keep = w2 < omega_max**2
            return w2[keep], v[:, keep]
        density = k / max(w2[-1], 1e-30)
        k = min(n - 2, int(1.3 * density * omega_max**2) + 50)


def _eigsh_sliced(K: sp.spmatrix, M: sp.spmatrix, top: float, count: int, slice_size: int
                  ) -> tuple[np.ndarray, np.ndarray] | None:
    """All ``count`` eigenpairs with w^2 < top by slices of equal width in w^2 (about
    ``slice_size`` pairs each in a 2D continuum, whose mode count grows as w^2), or None when a
    Sturm count fails or a slice does not return exactly its counted pairs."""
    n_slices = math.ceil(count / slice_size)
    edges = np.linspace(0.0, top, n_slices + 1)
    counts = [0]
    for e in edges[1:-1]:
        c = count_below(K, M, math.sqrt(e))
        if c is None:
            return None
        counts.append(c)
    counts.append(count)
    Kc, Mc = K.tocsc(), M.tocsc()
    values, vectors = [], []
    for a, b, ca, cb in zip(edges[:-1], edges[1:], counts[:-1], counts[1:], strict=True):
        k = cb - ca
        if k == 0:
            continue
        # the k pairs nearest the centre are those of the slice (plus a margin for ties)
        w2, v = sla.eigsh(Kc, k=min(Kc.shape[0] - 2, k + 4), M=Mc, sigma=0.5 * (a + b),
                          which="LM")
        inside = (w2 >= a) & (w2 < b)
        if int(inside.sum()) != k:
            return None
        values.append(w2[inside])
        vectors.append(v[:, inside])
    w2 = np.concatenate(values)
    v = np.hstack(vectors)
    order = np.argsort(w2)
    return w2[order], v[:, order]


@dataclass(frozen=True)
class RailPoint:
    """Where a point x lies on the rail: the element's free-dof indices and shape functions.

    Attributes:
        x: position, m. element: element index. dofs: (4,) rail dof slots (w1, t1, w2, t2) as
        rows of ``ModalModel.rail_shapes``. n, dn, d2n: (4,) Nw, dNw/dx (1/m), d2Nw/dx2 (1/m^2).
    """

    x: float
    element: int
    dofs: np.ndarray
    n: np.ndarray
    dn: np.ndarray
    d2n: np.ndarray


@dataclass(frozen=True)
class ModalModel:
    """Reduced complex-modal track-ground model (paper Eqs. 12-16), ready for time stepping.

    Modes come in conjugate pairs; only the member with Im(lambda) > 0 is stored, with
    ``weight`` 2, and overdamped (real) modes with ``weight`` 1. A physical quantity is then
    y = Re(sum_n weight_n * shape_n * q_n), and each modal coordinate obeys (Eq. 14 with a_n = 1)
    dq_n/dt = lambda_n q_n + shape_n(load dofs) . F.

    Attributes:
        eigenvalues: (m,) complex lambda_n (= i omega_n of the paper), 1/s.
        weight: (m,) 2 for a conjugate pair, 1 for a real mode.
        rail_x: (n_nodes,) rail node positions, m.
        rail_phi: (n_nodes - 1,) 12 EI / (kappa G A L^2) of each rail element.
        rail_shapes: (2 n_nodes, m) complex mode shapes at the rail dofs, rows ordered
            (w_0, theta_0, w_1, theta_1, ...), zero rows at constrained dofs; m per unit modal
            coordinate (rad for theta rows).
        rail_residual: (2 n_nodes, 2 n_nodes) residual flexibility at the rail dofs, m/N (zero
            without static correction).
        probe_names: names of the probe groups, e.g. 'sleeper', 'ballast_bottom',
            'soil_surface'.
        probe_shapes: dict name -> (n_points, m) complex shapes.
        probe_residual: dict name -> (n_points, 2 n_nodes) residual flexibility to the rail
            dofs, m/N.
        probe_x: dict name -> (n_points,) positions along the track, m.
        n_dofs: number of free dofs of the unreduced model.
        n_real_modes: real (pseudo-)modes entering the complex eigen-solve (step 3).
        n_soil_modes: fixed-interface soil modes kept in step 1.
        n_below_cutoff: real modes below the cut-off (step 2, before damping augmentation).
        n_soil_krylov: inertia-relief and shifted vectors of the soil kept in step 1.
        soil_cutoff_used: Hz, the soil cut-off applied (``ModalParameters.soil_cutoff``, or
            lower when capped by ``max_soil_modes``; 0 without subsoil).
        track_length: m.
    """

    eigenvalues: np.ndarray
    weight: np.ndarray
    rail_x: np.ndarray
    rail_phi: np.ndarray
    rail_shapes: np.ndarray
    rail_residual: np.ndarray
    probe_shapes: dict
    probe_residual: dict
    probe_x: dict
    n_dofs: int
    n_real_modes: int
    n_soil_modes: int
    n_below_cutoff: int
    n_soil_krylov: int
    soil_cutoff_used: float
    track_length: float

    @property
    def n_modes(self) -> int:
        """Number of stored modal coordinates (conjugate pairs counted once)."""
        return int(self.eigenvalues.size)

    def rail_point(self, x: float) -> RailPoint:
        """Locate x on the rail (Eq. 16); x outside [0, track length] is an error."""
        loc = locate_on_rail(self.rail_x, self.rail_phi, np.array([x], dtype=float))
        return RailPoint(x=float(x), element=int(loc.element[0]), dofs=loc.dofs[0], n=loc.n[0],
                         dn=loc.dn[0], d2n=loc.d2n[0])

    def rail_row(self, point: RailPoint, derivative: int = 0) -> np.ndarray:
        """(m,) complex modal row of the rail deflection (or its x-derivative) at a point."""
        n = (point.n, point.dn, point.d2n)[derivative]
        # einsum, not n @ shapes: this runs in every time step, and the real-by-complex matmul
        # goes to a multithreaded BLAS zgemv that takes ~10 ms instead of ~10 us when the
        # machine's cores are busy (measured with OpenBLAS on 2 cores).
        return np.einsum("i,ij->j", n, self.rail_shapes[point.dofs])

    def residual_between(self, a: RailPoint, b: RailPoint, derivative: int = 0,
                         derivative_b: int = 0) -> float:
        """Residual flexibility between rail points a (response) and b (load), m/N, or its
        x-derivative with respect to a's (``derivative``) or b's (``derivative_b``) position."""
        na = (a.n, a.dn, a.d2n)[derivative]
        nb = (b.n, b.dn, b.d2n)[derivative_b]
        return float(na @ self.rail_residual[np.ix_(a.dofs, b.dofs)] @ nb)

    def probe_residual_to(self, name: str, index: int, point: RailPoint, derivative: int = 0
                          ) -> float:
        """Residual flexibility between probe ``name[index]`` and a rail point, m/N, or its
        derivative with respect to the rail point's position (``derivative`` 1, N^-1)."""
        n = (point.n, point.dn, point.d2n)[derivative]
        return float(self.probe_residual[name][index, point.dofs] @ n)

    def receptance(self, frequencies: np.ndarray, response: RailPoint, load: RailPoint
                   ) -> np.ndarray:
        """Rail receptance w(response) / F(load) at the given frequencies (Hz), m/N, complex.

        Sum over both members of each conjugate pair plus the residual flexibility.
        """
        w = 2 * np.pi * np.asarray(frequencies, dtype=float)
        a = self.rail_row(response)
        b = self.rail_row(load)
        lam = self.eigenvalues
        pair = self.weight > 1.5
        iw = 1j * w[:, None]
        h = (a * b) / (iw - lam)
        h_conj = np.where(pair, np.conj(a) * np.conj(b) / (iw - np.conj(lam)), 0.0)
        return (h + h_conj).sum(axis=1) + self.residual_between(response, load)

    def static_rail_deflection(self, response: RailPoint, load: RailPoint) -> float:
        """Static flexibility w(response) / F(load), m/N, from the modes plus the residual."""
        return float(self.receptance(np.array([0.0]), response, load)[0].real)


def exponential_step_coefficients(eigenvalues: np.ndarray, h: float
                                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact update of dq/dt = lambda q + g(t) over a step h for g linear in time.

    q(h) = E q(0) + c0 g(0) + c1 g(h), with E = exp(lambda h),
    c0 = h (phi1 - phi2), c1 = h phi2, phi1(z) = (e^z - 1)/z, phi2(z) = (e^z - 1 - z)/z^2,
    z = lambda h (series for small |z| to avoid cancellation).
    """
    z = np.asarray(eigenvalues, dtype=complex) * h
    E = np.exp(z)
    small = np.abs(z) < 1e-3
    zs = np.where(small, 1.0, z)
    phi1 = np.where(small, 1 + z / 2 + z * z / 6 + z**3 / 24, (E - 1) / zs)
    phi2 = np.where(small, 0.5 + z / 6 + z * z / 24 + z**3 / 120, (E - 1 - z) / (zs * zs))
    return E, h * (phi1 - phi2), h * phi2


def quadratic_step_coefficient(eigenvalues: np.ndarray, h: float) -> np.ndarray:
    """Weight of the curvature of g in the exact update of dq/dt = lambda q + g(t).

    For g(t0 + s) = a + b s + c s^2 over the step, q(h) = E q(0) + c0 g(0) + c1 g(h) + c2 c
    with E, c0, c1 of ``exponential_step_coefficients`` and c2 = h^3 (2 phi3(z) - phi2(z)),
    phi3(z) = (e^z - 1 - z - z^2/2)/z^3 (from the integrals h^(k+1) k! phi_(k+1) of e^(lambda
    (h - s)) s^k). For |z| < 0.1 the series -sum_j (j + 1) z^j / (j + 3)! avoids the
    cancellation of the closed form.
    """
    z = np.asarray(eigenvalues, dtype=complex) * h
    small = np.abs(z) < 0.1
    zs = np.where(small, 1.0, z)
    em1 = np.expm1(zs)
    closed = (2 * (em1 - zs - zs * zs / 2) / zs - (em1 - zs)) / (zs * zs)
    series = np.zeros_like(z)
    term = np.ones_like(z)
    factorial = 6.0
    for j in range(10):
        series -= (j + 1) * term / factorial
        term = term * z
        factorial *= j + 4
    return h**3 * np.where(small, series, closed)


def _partition_soil(system: TrackSystem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split the free dofs into (non-soil, soil interface, soil interior).

    The interface holds the soil dofs that touch the track (the surface under the ballast)
    and the dofs carrying boundary dashpots (``SoilBoundary.dashpot_dofs``): their damping
    is not proportional to the soil's M and K, and keeping them physical lets the damping
    augmentation represent the response of the truncated soil modes to the dashpot forces.
    """
    n = system.n_dofs
    mesh = system.mesh
    soil = np.zeros(n, dtype=bool)
    for ids in (mesh.soil_u.ravel(), mesh.soil_w.ravel()):
        f = system.free_index[ids]
        soil[f[f >= 0]] = True
    track = np.flatnonzero(~soil)
    if not soil.any():
        return track, np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    coupling = (abs(system.K) + abs(system.M) + abs(system.C)).tocsr()[track][:, soil]
    touched = np.asarray(coupling.sum(axis=0)).ravel() > 0
    soil_idx = np.flatnonzero(soil)
    interface = np.zeros(n, dtype=bool)
    interface[soil_idx[touched]] = True
    for boundary in system.params.subsoil.boundaries:
        f = system.free_index[boundary.dashpot_dofs(mesh, system.params.subsoil)]
        interface[f[f >= 0]] = True
    return track, np.flatnonzero(interface), np.flatnonzero(soil & ~interface)


def _m_orthonormal(vectors: np.ndarray, mass: sp.spmatrix | np.ndarray, against: np.ndarray,
                   rel_tol: float) -> np.ndarray:
    """M-orthogonalise ``vectors`` against the M-orthonormal ``against`` and orthonormalise them,
    dropping directions whose M-norm falls below rel_tol of the largest (numerical rank)."""
    if vectors.shape[1] == 0:
        return vectors
    v = vectors - against @ (against.T @ (mass @ vectors)) if against.shape[1] else vectors
    gram = v.T @ (mass @ v)
    gram = 0.5 * (gram + gram.T)
    ev, evec = np.linalg.eigh(gram)
    keep = ev > rel_tol * max(ev.max(), 1e-300)
    return v @ (evec[:, keep] / np.sqrt(ev[keep]))


@dataclass(frozen=True)
class _SoilBasis:
    """Craig-Bampton basis V (n x r) of the subsoil in factored form.

    Columns: the kept dofs (non-soil and soil interface, identity) then the interior basis.
    Rows of the interior soil dofs: [0 ... | constraint modes psi | interior basis]; so
    V = S_keep + S_inner W with W = [0, psi, interior basis] (only its last columns nonzero).
    """

    n: int
    keep: np.ndarray
    inner: np.ndarray
    n_bnd: int
    W: np.ndarray  # (n_inner, n_bnd + n_interior_basis): the nonzero columns of W

    @property
    def r(self) -> int:
        return self.keep.size + self.W.shape[1] - self.n_bnd

    def project(self, A: sp.spmatrix) -> np.ndarray:
        """V^T A V as a dense (r x r) matrix."""
        A = A.tocsr()
        k, i = self.keep, self.inner
        out = np.zeros((self.r, self.r))
        out[:k.size, :k.size] = A[k][:, k].toarray()
        if i.size == 0:
            return out
        c0 = k.size - self.n_bnd  # first column of W's nonzero block
        Aki_W = A[k][:, i] @ self.W  # (n_keep, nW)
        out[:k.size, c0:] += Aki_W
        out[c0:, :k.size] += (A[i][:, k].T @ self.W).T
        out[c0:, c0:] += self.W.T @ (A[i][:, i] @ self.W)
        return out

    def expand(self, X: np.ndarray) -> np.ndarray:
        """V @ X for a dense (r x m) X, as a dense (n x m) matrix."""
        out = np.zeros((self.n, X.shape[1]), dtype=X.dtype)
        out[self.keep] = X[:self.keep.size]
        if self.inner.size:
            c0 = self.keep.size - self.n_bnd
            out[self.inner] = self.W @ X[c0:]
        return out

    def expand_rows(self, X: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """(V @ X)[rows] without forming V @ X on the other rows, (len(rows), m)."""
        out = np.zeros((rows.size, X.shape[1]), dtype=X.dtype)
        position = np.full(self.n, -1, dtype=int)
        position[self.keep] = np.arange(self.keep.size)
        pk = position[rows]
        out[pk >= 0] = X[pk[pk >= 0]]
        if self.inner.size:
            position[:] = -1
            position[self.inner] = np.arange(self.inner.size)
            pi = position[rows]
            if (pi >= 0).any():
                c0 = self.keep.size - self.n_bnd
                out[pi >= 0] = self.W[pi[pi >= 0]] @ X[c0:]
        return out


def _craig_bampton_basis(system: TrackSystem, modal: ModalParameters,
                         soil_eigensolver: EigenSolver
                         ) -> tuple[_SoilBasis, int, int, float]:
    """Basis of the soil component mode synthesis.

    Identity on the non-soil and soil-interface dofs (with the interior soil following as its
    static constraint modes), plus the interior's fixed-interface modes below
    ``modal.soil_cutoff``, plus ``modal.soil_krylov_order`` blocks of inertia-relief (Krylov)
    vectors of the constraint modes, K_ii^-1 M (...), plus the shifted responses to the track's
    loads at ``modal.soil_shifts`` (``_shifted_soil_vectors``). Returns (basis, soil modes,
    Krylov and shifted vectors, soil cut-off used in Hz).
    """
    track, bnd, inner = _partition_soil(system)
    n = system.n_dofs
    if inner.size == 0:
        return _SoilBasis(n=n, keep=np.arange(n), inner=inner, n_bnd=0,
                          W=np.zeros((0, 0))), 0, 0, 0.0
    K, M = system.K.tocsr(), system.M.tocsr()
    Kii = K[inner][:, inner].tocsc()
    Mii = M[inner][:, inner].tocsc()
    lu = sla.splu(Kii)
    psi = -lu.solve(K[inner][:, bnd].toarray())  # constraint modes, (n_inner, n_bnd)
    soil_cutoff = _capped_cutoff(Kii, Mii, modal.soil_cutoff, modal.max_soil_modes)
    _, phi = soil_eigensolver(Kii, Mii, 2 * math.pi * soil_cutoff)
    basis = phi
    load = Mii @ psi + M[inner][:, bnd].toarray()
    for _ in range(modal.soil_krylov_order):
        krylov = _m_orthonormal(lu.solve(load), Mii, basis, 1e-12)
        basis = np.hstack([basis, krylov])
        load = Mii @ krylov
    if modal.soil_shifts:
        shifted = _shifted_soil_vectors(system, track, bnd, inner, psi,
                                        [r * soil_cutoff for r in modal.soil_shifts])
        basis = np.hstack([basis, _m_orthonormal(shifted, Mii, basis, 1e-8)])
    keep = np.concatenate([track, bnd])
    W = np.hstack([psi, basis])
    return (_SoilBasis(n=n, keep=keep, inner=inner, n_bnd=bnd.size, W=W), phi.shape[1],
            basis.shape[1] - phi.shape[1], soil_cutoff)


def _shifted_soil_vectors(system: TrackSystem, track: np.ndarray, bnd: np.ndarray,
                          inner: np.ndarray, psi: np.ndarray, frequencies: list[float]
                          ) -> np.ndarray:
    """Interior parts of the soil's response to the track's loads at the given frequencies.

    The loads are the columns of the track-to-soil coupling (one per ballast rod bottom, the
    footprint of each rod). At each frequency f the whole soil (interface and interior, with
    its damping and boundary dashpots) is solved, Z(f) u = T with Z = K + i w C - w^2 M, and
    the part of the interior response that the static constraint modes do not give,
    u_i - psi u_b, enters the basis by its real and imaginary parts. With these vectors the
    reduced soil reproduces its dynamic flexibility under the track's loads at every shift
    exactly (and the statics already through psi), so the response between and around the
    shifts converges as the shifts get denser.
    """
    K, C, M = (A.tocsr() for A in (system.K, system.C, system.M))
    soil = np.concatenate([bnd, inner])
    coupling = (abs(K) + abs(C))[bnd][:, track]
    cols = np.flatnonzero(np.asarray(coupling.sum(axis=0)).ravel() > 0)
    T = np.zeros((soil.size, cols.size), dtype=complex)
    T[:bnd.size] = K[bnd][:, track[cols]].toarray()
    Kss, Css, Mss = (A[soil][:, soil] for A in (K, C, M))
    out = []
    for f in frequencies:
        w = 2 * math.pi * f
        u = sla.splu((Kss + 1j * w * Css - w * w * Mss).tocsc()).solve(T)
        d = u[bnd.size:] - psi @ u[:bnd.size]
        out.extend([d.real, d.imag])
    return np.hstack(out) if out else np.zeros((inner.size, 0))


def _capped_cutoff(K: sp.spmatrix, M: sp.spmatrix, cutoff: float, max_modes: int) -> float:
    """``cutoff`` (Hz), lowered by bisection on Sturm counts until at most ``max_modes``
    eigenfrequencies lie below it."""
    count = count_below(K, M, 2 * math.pi * cutoff)
    if count is None or count <= max_modes:
        return cutoff
    lo, hi = 0.0, cutoff
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        c = count_below(K, M, 2 * math.pi * mid)
        if c is None:
            break
        if c > max_modes:
            hi = mid
        else:
            lo = mid
        if hi - lo < 1e-3 * cutoff:
            break
    return lo


def _damping_augmentation(Kr: np.ndarray, Mr: np.ndarray, Cr: np.ndarray, X: np.ndarray,
                          rel_tol: float) -> np.ndarray:
    """Ritz vectors for the quasi-static response of the truncated modes to the damping forces.

    The damping forces of pads, ballast and dashpots, C x_dot with x_dot in the kept modes X,
    also load the modes above the cut-off; their static response K^-1 C X, with the part in
    span(X) removed, is compressed by an M-weighted SVD to the directions whose singular value
    exceeds rel_tol of the largest (modal truncation augmentation, Dickens, Nakagawa & Wittbrodt
    1997, Computers & Structures 62:985-998). Without it the modal receptance of the damped
    track errs by several per cent well below the cut-off.
    """
    if rel_tol <= 0 or rel_tol >= 1:
        return np.zeros((Kr.shape[0], 0))
    Z = sl.solve(Kr, Cr @ X, assume_a="pos")
    Z -= X @ (X.T @ (Mr @ Z))
    L = np.linalg.cholesky(Mr)
    U, S, _ = np.linalg.svd(L.T @ Z, full_matrices=False)
    r = int((S > rel_tol * S[0]).sum()) if S.size and S[0] > 0 else 0
    return sl.solve_triangular(L.T, U[:, :r])


@dataclass(frozen=True)
class RealModes:
    """Real (pseudo-)modes of the track-ground model (steps 1-2 of the reduction).

    Attributes:
        shapes: (n, m) M-normalised shapes Phi on the free dofs (Phi^T M Phi = I).
        omega2: (m,) squared circular frequencies, Phi^T K Phi = diag(omega2), 1/s^2.
        damping: (m, m) modal damping Phi^T C Phi (not diagonal: damping is non-proportional),
            1/s.
        n_soil_modes, n_soil_krylov, n_below_cutoff, soil_cutoff_used: see ``ModalModel``.
    """

    shapes: np.ndarray
    omega2: np.ndarray
    damping: np.ndarray
    n_soil_modes: int
    n_soil_krylov: int
    n_below_cutoff: int
    soil_cutoff_used: float


def real_modes(system: TrackSystem, modal: ModalParameters | None = None, *,
               soil_eigensolver: EigenSolver = eigsh_below,
               eigensolver: DenseEigenSolver = dense_eigh_below) -> RealModes:
    """Steps 1-2: soil component mode synthesis, real modes below the cut-off, damping
    augmentation (see the module docstring)."""
    modal = modal or ModalParameters()
    V, X, w2, damping, counts = _real_modes_reduced(system, modal, soil_eigensolver,
                                                    eigensolver)
    return RealModes(shapes=V.expand(X), omega2=w2, damping=damping, **counts)


def _real_modes_reduced(system: TrackSystem, modal: ModalParameters,
                        soil_eigensolver: EigenSolver,
                        eigensolver: DenseEigenSolver
                        ) -> tuple[_SoilBasis, np.ndarray, np.ndarray, np.ndarray, dict]:
    """Steps 1-2 in factored form: (soil basis V, real modes X on V's coordinates, omega^2,
    modal damping X^T C_r X, the counts of ``RealModes``); the shapes are V X."""
    V, n_soil, n_krylov, soil_cutoff_used = _craig_bampton_basis(system, modal,
                                                                 soil_eigensolver)
    Kr, Mr, Cr = (V.project(A) for A in (system.K, system.M, system.C))
    Kr, Mr, Cr = (0.5 * (A + A.T) for A in (Kr, Mr, Cr))
    w2, X = eigensolver(Kr, Mr, 2 * math.pi * modal.cutoff)
    if w2.size == 0:
        lowest = sl.eigh(Kr, Mr, subset_by_index=(0, 0), eigvals_only=True)[0]
        raise ParameterError(f"modal.cutoff = {modal.cutoff!r} Hz: no mode of the track lies "
                             f"below it (lowest {math.sqrt(max(lowest, 0)) / 2 / math.pi:.3g} "
                             "Hz)")
    n_below_cutoff = X.shape[1]
    extra = _damping_augmentation(Kr, Mr, Cr, X, modal.damping_augmentation)
    if extra.shape[1]:
        # Rayleigh-Ritz on span(X, extra): the augmented basis becomes K- and M-orthogonal, the
        # extra vectors turn into pseudo-modes above the cut-off.
        B = np.hstack([X, extra])
        w2, Y = sl.eigh(B.T @ Kr @ B, B.T @ Mr @ B)
        X = B @ Y
    Cm = X.T @ Cr @ X
    counts = dict(n_soil_modes=n_soil, n_soil_krylov=n_krylov, n_below_cutoff=n_below_cutoff,
                  soil_cutoff_used=soil_cutoff_used)
    return V, X, w2, 0.5 * (Cm + Cm.T), counts


def complex_modes(omega2: np.ndarray, damping: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Step 3: complex modes of eta'' + D eta' + diag(omega2) eta = 0 (Eqs. 9-11, 15).

    First-order form y = [eta; eta_dot], A = [[D, I], [I, 0]], B = [[diag(omega2), 0],
    [0, -I]], (lambda A + B) y = 0. Returns (lambda (2m,), psi (m, 2m)) with y_n =
    [psi_n; lambda_n psi_n] normalised so that a_n = y_n^T A y_n = 1 and hence
    b_n = y_n^T B y_n = -lambda_n (transpose, not conjugate: A and B are real symmetric, so the
    left eigenvectors are the right ones and P^T A P, P^T B P are diagonal).
    """
    lam, Y = _first_order_eig(omega2, damping)
    return lam, _normalised(lam, Y, damping)


def _first_order_eig(omega2: np.ndarray, damping: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (2m,) and the displacement parts (m, 2m) of the eigenvectors, unnormalised,
    of the first-order form of eta'' + D eta' + diag(omega2) eta = 0."""
    m = omega2.size
    S = np.block([[np.zeros((m, m)), np.eye(m)], [-np.diag(omega2), -damping]])
    lam, Y = sl.eig(S, overwrite_a=True, check_finite=False)
    return lam, Y[:m]


def _normalised(lam: np.ndarray, psi: np.ndarray, damping: np.ndarray) -> np.ndarray:
    """psi / sqrt(a_n) with a_n = y_n^T A y_n = 2 lambda_n psi_n^T psi_n + psi_n^T D psi_n
    (Eq. 15; D psi as two real products, of the real and imaginary parts)."""
    d_psi = damping @ psi.real + 1j * (damping @ psi.imag)
    a = (psi * psi).sum(axis=0) * 2 * lam + (psi * d_psi).sum(axis=0)
    return psi / np.sqrt(a)


def _kept_members(lam: np.ndarray, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Of each conjugate pair the member with Im(lambda) > 0, and every real mode: (lambda,
    psi, weight) of those kept."""
    scale = np.maximum(np.abs(lam), 1.0)
    is_real = np.abs(lam.imag) <= 1e-9 * scale
    upper = lam.imag > 1e-9 * scale
    if int(upper.sum()) != int((lam.imag < -1e-9 * scale).sum()):
        raise RuntimeError("complex modes do not come in conjugate pairs; the reduced system "
                           "is not real")
    sel = is_real | upper
    # A real mode whose a_n was negative has an imaginary normalised shape; its products
    # shape*shape stay real, so it is kept complex and enters with weight 1.
    return (np.where(is_real, lam.real, lam)[sel], psi[:, sel],
            np.where(is_real[sel], 1.0, 2.0))


def reduce(system: TrackSystem, modal: ModalParameters | None = None, *,
           soil_eigensolver: EigenSolver = eigsh_below,
           eigensolver: DenseEigenSolver = dense_eigh_below) -> ModalModel:
    """Complex modal reduction of an assembled track-ground model (see the module docstring).

    Args:
        system: from ``assemble``.
        modal: reduction settings (defaults: ``ModalParameters()``).
        soil_eigensolver: (K_ii, M_ii, omega_max) -> (omega^2, M-normalised modes) below
            omega_max, for the soil interior.
        eigensolver: dense symmetric generalised eigen-solver (K_r, M_r, omega_max) ->
            (w^2, M-normalised V) below omega_max, of the soil-reduced system.
    """
    modal = modal or ModalParameters()
    V, X, w2, damping, counts = _real_modes_reduced(system, modal, soil_eigensolver,
                                                    eigensolver)
    m = w2.size
    lam, Y = _first_order_eig(w2, damping)
    lam_k, psi_k, weight = _kept_members(lam, Y)
    del lam, Y
    # normalise only the kept member of each pair (its conjugate is implied)
    psi_k = _normalised(lam_k, psi_k, damping)

    mesh = system.mesh
    rail_w_free, rail_t_free = system.rail_dofs()
    rail_rows = np.empty(2 * mesh.rail_x.size, dtype=int)
    rail_rows[0::2], rail_rows[1::2] = rail_w_free, rail_t_free
    ok = rail_rows >= 0
    probes = {"sleeper": (system.sleepers(), mesh.sleeper_x),
              "ballast_bottom": (system.ballast_bottom(), mesh.sleeper_x)}
    sx, sop = system.soil_surface()
    if sx.size:
        probes["soil_surface"] = (sop, sx)
    from .supports import GAP_GROUP, support_gap_operator, support_residuals

    gap_op = support_gap_operator(system)  # hanging sleepers' closures (supports.py)
    if gap_op is not None:
        probes[GAP_GROUP] = (gap_op, mesh.sleeper_x[system.params.sections.hanging_indices])
    # Only the free dofs that the rail and the probes read are ever needed: the real and
    # complex shapes are formed on those rows alone (a few hundred of the n dofs).
    used = np.unique(np.concatenate([rail_rows[ok]] + [sp.csr_matrix(op).indices
                                                      for op, _ in probes.values()]))
    row_of = np.full(system.n_dofs, -1, dtype=int)
    row_of[used] = np.arange(used.size)
    probe_ops = {k: sp.csr_matrix(op)[:, used] for k, (op, _) in probes.items()}
    Phi_used = V.expand_rows(X, used)  # (n_used, m) real shapes
    # complex shapes (n_used, m_k), as two real products rather than one complex product that
    # would first copy Phi to complex
    shapes_used = Phi_used @ psi_k.real + 1j * (Phi_used @ psi_k.imag)
    rail_shapes = np.zeros((rail_rows.size, lam_k.size), dtype=complex)
    rail_shapes[ok] = shapes_used[row_of[rail_rows[ok]]]
    probe_shapes = {k: np.asarray(op @ shapes_used) for k, op in probe_ops.items()}
    probe_x = {k: np.asarray(x, dtype=float) for k, (_, x) in probes.items()}
    del shapes_used

    n_rail = rail_rows.size
    rail_residual = np.zeros((n_rail, n_rail))
    probe_residual = {k: np.zeros((op.shape[0], n_rail)) for k, op in probe_ops.items()}
    if modal.static_correction:
        # Residual flexibility G = K^-1 - Phi Omega^-2 Phi^T at the rail dofs (columns) and at
        # the rail and probe dofs (rows): the static solve is kept on the used rows only.
        lu = sla.splu(system.K.tocsc())
        cols = np.flatnonzero(ok)
        unit = sp.csc_matrix((np.ones(cols.size), (rail_rows[ok], np.arange(cols.size))),
                             shape=(system.n_dofs, cols.size)).toarray()
        static = lu.solve(unit)[used]  # (n_used, n_ok)
        if gap_op is not None:
            probe_residual.update(support_residuals(lu.solve, system.n_dofs, used, Phi_used,
                                                    w2, probe_ops))
        del unit, lu
        rail_used = Phi_used[row_of[rail_rows[ok]]]  # (n_ok, m)
        resid_cols = np.zeros((used.size, n_rail))
        resid_cols[:, cols] = static - Phi_used @ (rail_used / w2).T
        rail_residual[ok] = resid_cols[row_of[rail_rows[ok]]]
        rail_residual = 0.5 * (rail_residual + rail_residual.T)
        for k, op in probe_ops.items():
            probe_residual[k] = np.asarray(op @ resid_cols)

    rail_phi = rail_shear_ratios(system.params.rail, mesh.rail_x)
    return ModalModel(eigenvalues=lam_k, weight=weight, rail_x=mesh.rail_x.copy(),
                      rail_phi=rail_phi, rail_shapes=rail_shapes, rail_residual=rail_residual,
                      probe_shapes=probe_shapes, probe_residual=probe_residual, probe_x=probe_x,
                      n_dofs=system.n_dofs, n_real_modes=m, **counts,
                      track_length=system.params.track_length)
