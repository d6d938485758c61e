"""Direct time integration of the unreduced track-ground model under moving wheel loads.

The alternative to the modal reduction (``modal``, ``dynamics``) for long tracks (issue 14):
no eigen-solve at all. The finite-element model of ``assembly`` (or any smaller
``TrackSystem`` with the same interface, e.g. a soil-reduced one) is stepped as it is,

    M u'' + C u' + K u = f(t),   f = sum_i N(x_i)^T F_i - r^T S     (paper Eqs. 8 and 16)

(S: forces of the hanging sleepers' unilateral supports, ``supports``, r their closure rows),
by the 2-stage Radau IIA method (the default; see the end of this text) or (scheme
'trapezoidal') by the generalised-alpha method (Chung & Hulbert 1993, J. Appl. Mech.
60:371-375) with the spectral radius at infinite frequency rho (``DirectSettings.dissipation``):

    alpha_m = (2 rho - 1) / (rho + 1),  alpha_f = rho / (rho + 1),
    gamma = 1/2 - alpha_m + alpha_f,    beta = (1 - alpha_m + alpha_f)^2 / 4,
    u+ = u + h u' + h^2 ((1/2 - beta) u'' + beta u''+),
    u'+ = u' + h ((1 - gamma) u'' + gamma u''+),
    M u''_(1-alpha_m) + C u'_(1-alpha_f) + K u_(1-alpha_f) = f_(1-alpha_f),

where y_(1-alpha) = (1 - alpha) y+ + alpha y interpolates between the step's start and end
(+). rho = 1 gives alpha_m = alpha_f = 1/2, gamma = 1/2, beta = 1/4: the trapezoidal rule
(Newmark's average acceleration), second order and without numerical damping; rho < 1 damps
frequencies above about 1 / (2 h) with second order kept. Eliminating u''+ and u'+ leaves one
linear system per step with the effective stiffness

    K_eff = K + gamma / (beta h) C + (1 - alpha_m) / ((1 - alpha_f) beta h^2) M

(K + 2/h C + 4/h^2 M for rho = 1), factorised once per step size (sparse LU):

    K_eff u+ = f+ + b(state),   b = alpha_f / (1 - alpha_f) (f - K u - C u')
               + M (c_M u_p - alpha_m / (1 - alpha_f) u'') + C (c_C u_p - u'_p),

u_p = u + h u' + h^2 (1/2 - beta) u'' and u'_p = u' + h (1 - gamma) u'' the predictors,
c_M, c_C the coefficients of M and C in K_eff. The end load f+ = sum_i N(x_i+)^T F_i+ is
nonzero on the few rail dofs of the elements under the contacts, hence

    u+ = u* + sum_j K_eff^-1 e_j (N^T F+)_j,    u* = K_eff^-1 b(state),

one solve for the state's free response u* per step, and the unit responses K_eff^-1 e_j of
the rail dofs j, which change only when a contact enters a new rail element and are kept
(least recently used, per step size). Everything a master's repeated passes of one step
share is cached: the free response on (the state object, h), the set of kept columns on (the
set of rail dofs under the contacts, h; ``_ColumnSet``: never stacked into one (n, k) array)
with their rows at the contacts' rail dofs. A new step whose contacts stay in their elements
costs the one solve and no column work (scheme 'radau': new columns are solved in the free
response's SuperLU call); a repeated pass solves nothing. Scheme 'radau' also takes a pass's
rail outputs from the (4 P, k) rows block alone and computes the (n,) end state (one O(n k)
product) when it is first read (``_PendingDirectState``: next step, probes, copy), and the
compliance from the same rows block: a repeated pass and the compliance read cost O(P k).
(16 contacts on 300 bays, 22,234 dofs: a step with 3 passes 35 -> 12.6 ms, of which ~9 ms is
the free response's complex solve; a repeated pass 2 -> 0.07 ms; the compliance 9 -> 0.4 ms.)

The rail outputs are exactly affine in the end forces: rail_z = N(x+) u+ and rail_vz =
N(x+) u'+ + v N'(x+) u+ (v the contact's speed over the step), with u'+ = u'_p + gamma /
(beta h) (u+ - u_p); :meth:`DirectTrack.compliance` gives their exact derivatives. The load
between the step ends is, in effect, linear (the trapezoidal rule sees only the end loads; the
generalised-alpha method the alpha_f-weighted one).

Hanging sleepers: their supports' linear complementarity condition (``supports.solve_lcp``)
is solved at the end of each step on the closures' step compliance r K_eff^-1 r^T (statics:
r K^-1 r^T), with the closure of the trial step (supports open) on the right.

The scheme 'radau' (``DirectSettings.scheme``, the default) is the 2-stage Radau IIA method
(Hairer & Wanner 1996, Sect. IV.5; third order, L-stable, stiffly accurate) on the same
equations: the stage equations decouple in the eigen-coordinates of A^-1 into one complex
system Z e = g with Z = K + sigma C + sigma^2 M, sigma = (2 + i sqrt 2) / h, and its conjugate
(``_RadauOperator``). Z is factorised once per step size and solved once per step for the
state's free response; the contact loads enter the first stage (t + h/3) at x(t + h/3) with
the force 2/3 F + 1/3 F+ and the second (the end) at x+ with F+, so the end state is again
affine in F+, with the complex unit columns Z^-1 e_j of the rail dofs under both stage
positions. A support force is linear over the step in the same way, its complementarity
solved at the end on the Radau step's closure compliance. The bilinear transform of the
trapezoidal rule moves a frequency f to (1 / (pi h)) tan(pi f h) (+2.7 % at 900 Hz and
h = 1e-4 s), which the sharp pinned-pinned resonance of the rail turns into a receptance
error of several hundred per cent; the Radau step moves it by 0.035 % and damps it by 0.24 %
of critical (docs/track_direct.md).

Pure numpy/scipy; no FMI.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field, fields

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.linalg import get_blas_funcs

from ..common.schema import param
from .assembly import TrackSystem
from .dynamics import ArrayState, TrackOutputs, reuse_default
from .parameters import ParameterError
from .rail import locate_on_rail, rail_shear_ratios
from .supports import solve_lcp, support_gap_operator

__all__ = ["DirectSettings", "DirectState", "DirectTrack", "RADAU_A", "RADAU_NODES",
           "SCHEMES", "factorise", "generalised_alpha"]

_OPERATOR_CACHE_SIZE = 4
"""Step sizes whose factorisation is kept (a master may halve a step and come back)."""
_MIN_COLUMNS = 64
"""Unit-load responses K_eff^-1 e_j kept per step size, at least (more when one step's
contacts need more: 2 per contact are new whenever it enters a rail element)."""
_CONTACT_CACHE_SIZE = 4
"""Sets of rail dofs under the contacts whose stacked columns are kept (a step needs one;
more cover rollbacks and a contact entering a new element)."""
_FREE_CACHE_SIZE = 4
"""States whose free response is kept."""

SCHEMES = ("trapezoidal", "radau")
"""The time integrators of ``DirectSettings.scheme``."""

# The 2-stage Radau IIA method (Hairer & Wanner 1996, Sect. IV.5, Table 5.5): nodes c = (1/3,
# 1), coefficients A. A^-1 = [[3/2, 1/2], [-9/2, 5/2]] has the eigenvalues mu, conj(mu) with
# mu = 2 + i sqrt(2) and the eigenvectors p = (1, 1 + 2 sqrt(2) i), conj(p): A^-1 = P diag(mu,
# conj mu) P^-1 with P = [p, conj p]. The second eigen-stage is the conjugate of the first.
RADAU_NODES = (1.0 / 3.0, 1.0)
RADAU_A = ((5.0 / 12.0, -1.0 / 12.0), (3.0 / 4.0, 1.0 / 4.0))
_RADAU_MU = complex(2.0, math.sqrt(2.0))
_RADAU_P = np.array([[1.0, 1.0], [complex(1.0, 2.0 * math.sqrt(2.0)),
                                   complex(1.0, -2.0 * math.sqrt(2.0))]])
_RADAU_PI = np.linalg.inv(_RADAU_P)


@dataclass(frozen=True)
class DirectSettings:
    """Settings of the direct time integration (``DirectTrack``).

    Attributes:
        dissipation: rho_infinity, the spectral radius of the generalised-alpha method at
            infinite frequency (Chung & Hulbert 1993), in [0, 1]. 1 is the trapezoidal rule
            (Newmark's average acceleration), no numerical damping, the rule of the unreduced
            reference (railcosim.reference.unreduced); smaller values damp the modes above
            about 1 / (2 h), second order kept. Default 1: on a moving load over the 30-bay
            stiff track at h = 1e-4 s, 0.9 and 0.8 leave the sleeper acceleration's peak error
            as it is (-1.8 to -2.0 % against h = 1e-5 s) and raise its RMS error (7.1 % at 1,
            7.5 % at 0.8; docs/track_direct.md, "Numerical dissipation"). Used by the
            scheme 'trapezoidal' only.
        scheme: the time integrator: 'trapezoidal' (the generalised-alpha family above,
            second order) or 'radau' (the 2-stage Radau IIA method, Hairer & Wanner, Solving
            Ordinary Differential Equations II, 1996, Sect. IV.5: third order, L-stable,
            stiffly accurate; one complex factorisation per step size). Default 'radau':
            at h = 1e-4 s on the 30-bay stiff track its steady-state receptance near the
            rail's pinned-pinned resonance (400-1000 Hz) is about 10 times more accurate and a
            moving load's sleeper displacement 17 times, for 1.6-1.7 times the cost of a
            step (docs/track_direct.md, "Radau IIA").
    """

    dissipation: float = param(
        1.0, unit="1",
        doc="Spectral radius at infinite frequency of the generalised-alpha integrator "
            "(1: trapezoidal rule, no numerical damping; 0: the most)",
        source="Chung & Hulbert 1993, J. Appl. Mech. 60:371-375; 1: the smallest sleeper "
               "acceleration error of a moving load at 1e-4 s (docs/track_direct.md)")

    scheme: str = param(
        "radau", unit=None,
        doc="Time integrator of the track: 'trapezoidal' (generalised alpha, second order, "
            "damped by direct.dissipation) or 'radau' (2-stage Radau IIA, third order, "
            "L-stable)",
        source="Chung & Hulbert 1993; Hairer & Wanner 1996, Sect. IV.5; radau: at 1e-4 s "
               "the receptance near the pinned-pinned resonance 10x and a moving load's sleeper "
               "displacement 17x more accurate for 1.6-1.7x the cost per step "
               "(docs/track_direct.md)",
        choices=SCHEMES)

    def __post_init__(self) -> None:
        if not isinstance(self.scheme, str) or self.scheme not in SCHEMES:
            raise ParameterError(f"direct.scheme = {self.scheme!r}: must be one of "
                                 f"{', '.join(SCHEMES)}")
        value = self.dissipation
        if (isinstance(value, bool) or not isinstance(value, (int, float))
                or not math.isfinite(value) or not 0.0 <= value <= 1.0):
            raise ParameterError(f"direct.dissipation = {value!r}: must be a number in [0, 1] "
                                 "(1: trapezoidal rule, no numerical damping)")


def generalised_alpha(rho: float) -> tuple[float, float, float, float]:
    """(alpha_m, alpha_f, gamma, beta) of the generalised-alpha method for the spectral
    radius ``rho`` at infinite frequency (Chung & Hulbert 1993)."""
    alpha_m = (2.0 * rho - 1.0) / (rho + 1.0)
    alpha_f = rho / (rho + 1.0)
    gamma = 0.5 - alpha_m + alpha_f
    beta = 0.25 * (1.0 - alpha_m + alpha_f) ** 2
    return alpha_m, alpha_f, gamma, beta


def factorise(matrix: sp.spmatrix) -> sla.SuperLU:
    """Sparse LU of a symmetric positive-definite matrix (K, K_eff): minimum degree on
    A^T + A with diagonal pivots (in effect a Cholesky ordering; on the 1000-bay stiff track
    K_eff's factors have 5.2 M entries against 8.1 M with the MMD_ATA ordering and partial
    pivoting, and K's 5.2 M against 48 M with MMD_AT_PLUS_A and partial pivoting). Falls back
    to MMD_ATA with partial pivoting if a diagonal pivot is zero."""
    matrix = sp.csc_matrix(matrix)
    try:
        return sla.splu(matrix, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                        options={"SymmetricMode": True})
    except RuntimeError:
        return sla.splu(matrix, permc_spec="MMD_ATA")


def _freeze(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


@dataclass
class DirectState(ArrayState):
    """Explicit state of the unreduced track at one instant.

    Attributes:
        u, v, a: (n,) displacements, velocities and accelerations of the system's dofs (m,
            m/s, m/s^2; rotations rad, rad/s, rad/s^2).
        x: (P,) contact positions, m.
        force: (P,) contact forces, N (compression positive, downward on the rail).
        speed: (P,) contact speeds over the last step, m/s.
        previous_step: length of the last step, s (0 after a start from statics).
        support_force: (n_hanging,) forces of the hanging sleepers' supports, N (empty
            without hanging sleepers).
    """

    u: np.ndarray
    v: np.ndarray
    a: np.ndarray
    x: np.ndarray
    force: np.ndarray
    speed: np.ndarray
    previous_step: float = 0.0
    support_force: np.ndarray = field(default_factory=lambda: np.zeros(0))


class _PendingDirectState(DirectState):
    """A read-only ``DirectState`` whose (n,) arrays u, v, a are computed when first read, by
    ``compute() -> (u, v, a)`` (the Radau step's O(n k) product of the kept unit columns):
    a master's pass that is iterated again never pays for them. The other fields are set at
    once."""

    def __init__(self, compute: Callable[[], tuple[np.ndarray, np.ndarray, np.ndarray]],
                 **known: object) -> None:
        self.__dict__.update(known)
        self._compute: Callable[[], tuple[np.ndarray, ...]] | None = compute
        self._values: tuple[np.ndarray, ...] | None = None

    def values(self) -> tuple[np.ndarray, ...]:
        """(u, v, a), computed on the first call (read-only)."""
        if self._values is None:
            assert self._compute is not None
            values = self._compute()
            for array in values:
                array.flags.writeable = False
            self._values, self._compute = values, None
        return self._values

    @property
    def u(self) -> np.ndarray:  # type: ignore[override]
        return self.values()[0]

    @property
    def v(self) -> np.ndarray:  # type: ignore[override]
        return self.values()[1]

    @property
    def a(self) -> np.ndarray:  # type: ignore[override]
        return self.values()[2]

    @property
    def frozen(self) -> bool:
        return True

    def freeze(self) -> _PendingDirectState:
        return self

    def copy(self) -> DirectState:  # type: ignore[override]
        """A deep copy as a plain ``DirectState`` (new, writeable arrays)."""
        arrays = {f.name: np.array(getattr(self, f.name), copy=True)
                  for f in fields(self) if f.name != "previous_step"}
        return DirectState(**arrays, previous_step=float(self.previous_step))


@dataclass(frozen=True)
class _RailRows:
    """Rail points located on the free dofs: w(x_p) = n[p] @ u[dofs[p]], dw/dx with dn.
    ``columns``: the distinct free dofs touched, ``spread`` (k, P) their load per unit
    contact force (N^T)."""

    x: np.ndarray
    dofs: np.ndarray
    n: np.ndarray
    dn: np.ndarray
    columns: np.ndarray
    spread: np.ndarray

    def value(self, u: np.ndarray) -> np.ndarray:
        return np.einsum("pd,pd->p", self.n, u[self.dofs])

    def slope(self, u: np.ndarray) -> np.ndarray:
        return np.einsum("pd,pd->p", self.dn, u[self.dofs])

    def matrix(self, n_dofs: int, derivative: int = 0) -> sp.csr_matrix:
        values = self.dn if derivative else self.n
        P = self.dofs.shape[0]
        return sp.csr_matrix((values.ravel(), (np.repeat(np.arange(P), 4), self.dofs.ravel())),
                             shape=(P, n_dofs))


class _StepOperator:
    """K_eff of one step size: its factorisation, the kept unit-load columns and, with hanging
    sleepers, the closures' responses K_eff^-1 r^T and compliance r K_eff^-1 r^T."""

    def __init__(self, track: DirectTrack, h: float) -> None:
        am, af, gamma, beta = track.scheme
        self.h = h
        self.c_mass = (1.0 - am) / ((1.0 - af) * beta * h * h)
        self.c_damping = gamma / (beta * h)
        self.velocity_gain = gamma / (beta * h)  # d u'+ / d u+
        self.acceleration_gain = 1.0 / (beta * h * h)  # d u''+ / d u+
        effective = (track.K + self.c_damping * track.C + self.c_mass * track.M).tocsc()
        self.lu = factorise(effective)
        # the state's part of the right-hand side, b = B_u u + B_v u' + B_a u'' + q f with
        # q = alpha_f / (1 - alpha_f): the predictors expanded (three products, not five)
        M, C, K = track.M, track.C, track.K
        q = af / (1.0 - af)
        self.load_gain = q
        curvature = h * h * (0.5 - beta)
        self.history = tuple(sp.csr_matrix(A) for A in (
            self.c_mass * M + self.c_damping * C - q * K,
            (h * self.c_mass) * M + (h * self.c_damping - 1.0 - q) * C,
            (curvature * self.c_mass - am / (1.0 - af)) * M
            + (curvature * self.c_damping - h * (1.0 - gamma)) * C))
        self.columns: OrderedDict[int, np.ndarray] = OrderedDict()
        self.capacity = _MIN_COLUMNS
        self.solves = 0
        self.support_columns = np.zeros((track.n_dofs, 0))
        self.support_compliance = np.zeros((0, 0))
        if track.gap_rows is not None:
            self.support_columns = self.lu.solve(track.gap_rows.T.toarray())
            own = track.gap_rows @ self.support_columns
            self.support_compliance = 0.5 * (own + own.T) + np.diag(track.inv_k)

    dtype: type = float

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        self.solves += 1
        return self.lu.solve(np.asarray(rhs, dtype=self.dtype))

    def missing(self, dofs: np.ndarray) -> list[int]:
        """The free dofs of ``dofs`` whose unit column is not kept."""
        return [int(j) for j in dofs if int(j) not in self.columns]

    def store(self, dofs: list[int], solved: np.ndarray) -> None:
        """Keep the solved unit columns ``solved[:, i]`` of the dofs ``dofs[i]``."""
        for i, j in enumerate(dofs):
            self.columns[j] = _freeze(np.ascontiguousarray(solved[:, i]))

    def unit_responses(self, dofs: np.ndarray, n_dofs: int) -> _ColumnSet:
        """The columns K_eff^-1 e_j for the free dofs j = ``dofs`` (solved for those not
        kept, in one call), as a ``_ColumnSet`` of the kept (read-only) columns: not stacked
        into one (n, k) array (at 16 contacts on 300 bays that copy was ~30 MB per call)."""
        missing = self.missing(dofs)
        if missing:
            unit: np.ndarray = np.zeros((n_dofs, len(missing)), dtype=self.dtype)
            unit[missing, np.arange(len(missing))] = 1.0
            self.store(missing, self.solve(unit))
        self.capacity = max(self.capacity, 2 * len(dofs))
        for j in dofs:
            self.columns.move_to_end(int(j))
        while len(self.columns) > self.capacity:
            self.columns.popitem(last=False)
        return _ColumnSet(tuple(self.columns[int(j)] for j in dofs), n_dofs, self.dtype)


class _ColumnSet:
    """k solved columns (n,) of one step matrix, kept as they are (not stacked): ``dot`` is
    the (n, k) matrix times a k-vector, ``rows`` the (len(index), k) block of some rows."""

    def __init__(self, columns: tuple[np.ndarray, ...], n: int, dtype: type) -> None:
        self.columns = columns
        self.n = n
        self.dtype = dtype
        self.shape = (n, len(columns))
        self._rows: dict[bytes, np.ndarray] = {}

    def dot(self, coefficients: np.ndarray) -> np.ndarray:
        out = np.zeros(self.n, dtype=np.result_type(self.dtype, coefficients.dtype))
        if not self.columns:
            return out
        # in place, one pass over each column (BLAS axpy; faster than the (n, k) gemv)
        axpy = get_blas_funcs("axpy", (out,))
        same = out.dtype == self.dtype
        for column, c in zip(self.columns, coefficients.tolist(), strict=True):
            if same:
                out = axpy(column, out, a=c)
            else:
                out += c * column
        return out

    def rows(self, index: np.ndarray) -> np.ndarray:
        """The rows ``index`` of the columns, (len(index), k), kept (read-only) for the last
        few index arrays (the contacts' rail dofs: every pass of a step reads them)."""
        key = index.tobytes()
        found = self._rows.get(key)
        if found is None:
            found = (np.stack([column[index] for column in self.columns], axis=1)
                     if self.columns else np.zeros((index.size, 0), dtype=self.dtype))
            self._rows[key] = _freeze(found)
            while len(self._rows) > _CONTACT_CACHE_SIZE:
                self._rows.pop(next(iter(self._rows)))
        return found

    def map(self, operator: sp.spmatrix) -> np.ndarray:
        """operator @ (the columns stacked), column by column: (operator rows, k)."""
        if not self.columns:
            return np.zeros((operator.shape[0], 0), dtype=self.dtype)
        return np.stack([operator @ column for column in self.columns], axis=1)


class _RadauOperator(_StepOperator):
    """The 2-stage Radau IIA step of one step size h on M u'' + C u' + K u = f.

    In first-order form with the stage increments dU_i = U_i - u, dV_i = V_i - u' (i = 1, 2 at
    t + c_i h) the stage equations are dU = h A (u' 1 + dV), M (A^-1 dV) / h = f_i - K (u + dU_i)
    - C (u' + dV_i). In the eigen-coordinates of A^-1 (e = P^-1 dU, d = P^-1 dV, o = P^-1 (1,
    1), g = P^-1 (f_1, f_2); sigma_m = mu_m / h) they decouple:

        d_m = sigma_m e_m - o_m u',
        Z_m e_m = g_m - o_m K u + sigma_m o_m M u',   Z_m = K + sigma_m C + sigma_m^2 M,

    and the second pair is the conjugate of the first: ONE complex factorisation of Z = Z_1
    and one complex solve per step. The end values are the last stage's (stiffly accurate):
    u+ = u + 2 Re(P_21 e_1), u'+ = u' + 2 Re(P_21 d_1), u''+ = 2 Re(P_21 sigma_1 d_1) (the
    end stage's acceleration, from the stage equations: no mass solve).

    ``support_columns`` = Z^-1 r^T (complex); a support force S linear over the step (S_0 at
    its start, S at its end: stage loads (2/3 S_0 + 1/3 S, S)) moves the end closures by
    -W S with the real symmetric ``support_compliance`` W = r R_u + D (R_u = 2 Re(P_21 w
    Z^-1 r^T), w = P^-1_11 / 3 + P^-1_12), positive definite for a modally damped model (the
    step's response of an undamped mode to a load ramp is positive for every h omega)."""

    dtype = complex

    def __init__(self, track: DirectTrack, h: float) -> None:
        self.h = h
        self.sigma = _RADAU_MU / h
        self.end_row = complex(_RADAU_P[1, 0])
        self.stage_weights = (complex(_RADAU_PI[0, 0]), complex(_RADAU_PI[0, 1]))
        self.ones = complex(_RADAU_PI[0, 0] + _RADAU_PI[0, 1])
        self.ramp_weight = self.stage_weights[0] / 3.0 + self.stage_weights[1]
        sigma = self.sigma
        effective = (track.K.astype(complex) + sigma * track.C + (sigma * sigma) * track.M)
        self.lu = factorise(effective.tocsc())
        # the state's part of the right-hand side: - o K u + sigma o M u' (real products)
        self.history = (-self.ones, sigma * self.ones)
        self.columns = OrderedDict()
        self.capacity = _MIN_COLUMNS
        self.solves = 0
        n = track.n_dofs
        self.support_columns = np.zeros((n, 0), dtype=complex)
        self.support_compliance = np.zeros((0, 0))
        self.support_u = np.zeros((n, 0))
        self.support_v = np.zeros((n, 0))
        self.support_a = np.zeros((n, 0))
        if track.gap_rows is not None:
            self.support_columns = self.solve(track.gap_rows.T.toarray())
            weighted = self.ramp_weight * self.support_columns
            self.support_u = self.to_u(weighted)
            self.support_v = self.to_v(weighted)
            self.support_a = 2.0 * ((self.end_row * self.sigma * self.sigma) * weighted).real
            own = track.gap_rows @ self.support_u
            self.support_compliance = 0.5 * (own + own.T) + np.diag(track.inv_k)

    def to_u(self, e: np.ndarray) -> np.ndarray:
        """The end displacement of eigen-stage values e: 2 Re(P_21 e)."""
        return 2.0 * (self.end_row * e).real

    def to_v(self, e: np.ndarray) -> np.ndarray:
        """The end velocity of the load part of e (d = sigma e): 2 Re(P_21 sigma e)."""
        return 2.0 * ((self.end_row * self.sigma) * e).real


@dataclass(frozen=True)
class _Contacts:
    """What one step's end positions give with one step size: the rail rows and the solved
    columns (n, k) of their dofs, with the closures' response to them (n_hanging, k)."""

    rows: _RailRows
    solved: _ColumnSet
    closure: np.ndarray


@dataclass(frozen=True)
class _Free:
    """The free response of a state over one step: u* (loads at the end zero) and the
    predictors u_p, u'_p; ``state`` is held so that its id is not reused while cached."""

    state: DirectState
    u: np.ndarray
    u_pred: np.ndarray
    v_pred: np.ndarray


@dataclass(frozen=True)
class _RadauContacts:
    """What one Radau step's positions give: the rail rows at the end (``rows``, the outputs)
    and at the first stage (``mid``, t + h/3), the union of their free dofs ``columns`` with
    the loads per unit contact force of both stages on them (k, P), the solved complex
    columns Z^-1 e_j (n, k) and the closures' response to them (n_hanging, k)."""

    rows: _RailRows
    mid: _RailRows
    spread_mid: np.ndarray
    spread_end: np.ndarray
    solved: _ColumnSet
    closure: np.ndarray


@dataclass(frozen=True)
class _RadauFree:
    """The free response of a state over one Radau step: the end displacements, velocities
    and accelerations with the contact loads zero (the start's support forces included)."""

    state: DirectState
    u: np.ndarray
    v: np.ndarray
    a: np.ndarray


class DirectTrack:
    """Moving-load time stepping of an unreduced ``TrackSystem`` (constant data and caches
    only; no state).

    Args:
        system: the assembled track (``assembly.assemble``) or a smaller system with the same
            interface; only its M, C, K, params, mesh.rail_x and observation operators are used.
        probes: name -> probe points: 'sleeper', 'ballast_bottom' -> sleeper indices (0-based),
            'soil_surface' -> soil-surface node indices, 'rail' -> positions x (m).
        settings: ``DirectSettings`` (default: its defaults).
        reuse: keep the free response, the contacts' columns and the unit-load columns
            across calls and compute the probe outputs when first read (default:
            ``dynamics.reuse_default``); False recomputes everything but the factorisations
            in every call (same numbers to round-off).
    """

    def __init__(self, system: TrackSystem, probes: dict[str, np.ndarray] | None = None,
                 settings: DirectSettings | None = None, reuse: bool | None = None) -> None:
        self.system = system
        self.settings = settings if settings is not None else DirectSettings()
        if not isinstance(self.settings, DirectSettings):
            raise TypeError(f"settings must be a DirectSettings, got {type(settings).__name__}")
        self.reuse = reuse_default() if reuse is None else bool(reuse)
        self.scheme = generalised_alpha(float(self.settings.dissipation))
        """(alpha_m, alpha_f, gamma, beta) of the generalised-alpha method (scheme
        'trapezoidal'; not used by 'radau')."""
        self.radau = self.settings.scheme == "radau"
        """True for the 2-stage Radau IIA integrator (``DirectSettings.scheme``)."""
        self.M, self.C, self.K = (sp.csr_matrix(A) for A in (system.M, system.C, system.K))
        n = self.K.shape[0]
        self._n = n
        mesh = system.mesh
        self.rail_x = np.asarray(mesh.rail_x, dtype=float)
        self.rail_phi = rail_shear_ratios(system.params.rail, self.rail_x)
        w_free, t_free = system.rail_dofs()
        self._free_of_rail_dof = np.empty(2 * self.rail_x.size, dtype=int)
        self._free_of_rail_dof[0::2], self._free_of_rail_dof[1::2] = w_free, t_free
        soil_x, soil_op = system.soil_surface()
        self.soil_surface_x = np.asarray(soil_x, dtype=float)
        # hanging sleepers: closure rows, gaps and contact compliances
        hanging = system.params.sections.hanging_sleepers
        self.gap_rows = support_gap_operator(system)
        self.gap = np.array([s.gap for s in hanging], dtype=float)
        self.inv_k = np.array([0.0 if s.contact_stiffness == 0 else 1.0 / s.contact_stiffness
                               for s in hanging], dtype=float)
        # probe rows, all groups stacked
        groups: dict[str, sp.csr_matrix] = {}
        for name, idx in (probes or {}).items():
            if name == "rail":
                loc = self._rows(np.atleast_1d(np.asarray(idx, dtype=float)), "probe rail x")
                groups[name] = loc.matrix(n)
                continue
            operators = {"sleeper": system.sleepers, "ballast_bottom": system.ballast_bottom,
                         "soil_surface": lambda: soil_op}
            if name not in operators:
                raise ValueError(f"probe group {name!r} is not known (allowed: rail, "
                                 f"{', '.join(operators)})")
            op = operators[name]()
            idx = np.atleast_1d(np.asarray(idx, dtype=int))
            if idx.size and (idx.min() < 0 or idx.max() >= op.shape[0]):
                raise ValueError(f"probe {name!r} index out of range 0..{op.shape[0] - 1}: "
                                 f"{idx.tolist()}")
            groups[name] = sp.csr_matrix(op[idx])
        self._probe_slices: dict[str, slice] = {}
        start = 0
        for name, rows in groups.items():
            self._probe_slices[name] = slice(start, start + rows.shape[0])
            start += rows.shape[0]
        self._probe_rows = sp.vstack(list(groups.values())).tocsr() if groups else \
            sp.csr_matrix((0, n))
        self._operators: OrderedDict[float, _StepOperator] = OrderedDict()
        self._static_lu: sla.SuperLU | None = None
        self._static_support: tuple[np.ndarray, np.ndarray] | None = None
        self._blocks: OrderedDict[tuple[bytes, float], tuple[_ColumnSet, np.ndarray]] = \
            OrderedDict()
        self._free: OrderedDict[tuple[int, float], _Free | _RadauFree] = OrderedDict()
        self._rows_cache: OrderedDict[bytes, _RailRows] = OrderedDict()
        self._radau_kept: OrderedDict[tuple[bytes, bytes, float], _RadauContacts] = \
            OrderedDict()
        self._active: dict[tuple[bytes, float], np.ndarray] = {}
        self.factorisations = 0
        """K_eff factorisations made (one per step size in use)."""

    # ------------------------------------------------------------------ properties
    @property
    def n_dofs(self) -> int:
        return self._n

    @property
    def solves(self) -> int:
        """Calls of the K_eff solves so far (free responses and batches of unit columns)."""
        return sum(op.solves for op in self._operators.values())

    # ------------------------------------------------------------------ rail geometry
    def _rows(self, x: np.ndarray, what: str = "contact") -> _RailRows:
        x = np.asarray(x, dtype=float).ravel()
        try:
            loc = locate_on_rail(self.rail_x, self.rail_phi, x, derivatives=False)
        except ValueError:
            for i, xi in enumerate(x):
                if not (math.isfinite(xi) and self.rail_x[0] <= xi <= self.rail_x[-1]):
                    raise ValueError(f"{what}[{i + 1}].x = {float(xi)!r} m is outside the "
                                     f"modelled track [{self.rail_x[0]:g}, "
                                     f"{self.rail_x[-1]:g}] m") from None
            raise
        cols = self._free_of_rail_dof[loc.dofs]
        fixed = cols < 0
        n = np.where(fixed, 0.0, loc.n)
        dn = np.where(fixed, 0.0, loc.dn)
        cols = np.where(fixed, 0, cols)
        columns, inverse = np.unique(cols[~fixed], return_inverse=True)
        spread = np.zeros((columns.size, x.size))
        p_index = np.broadcast_to(np.arange(x.size)[:, None], cols.shape)[~fixed]
        np.add.at(spread, (inverse, p_index), n[~fixed])
        for array in (n, dn, cols, columns, spread):
            array.flags.writeable = False
        return _RailRows(_freeze(x.copy()), cols, n, dn, columns, spread)

    def _located(self, x: np.ndarray) -> _RailRows:
        x = np.asarray(x, dtype=float)
        if not self.reuse:
            return self._rows(x)
        key = x.tobytes()
        found = self._rows_cache.get(key)
        if found is None:
            found = self._rows(x)
            self._rows_cache[key] = found
            if len(self._rows_cache) > _CONTACT_CACHE_SIZE:
                self._rows_cache.popitem(last=False)
        return found

    def rail_load(self, x: np.ndarray, force: np.ndarray) -> np.ndarray:
        """(n,) consistent load sum_i N(x_i)^T F_i on the free dofs."""
        rows = self._located(x)
        f = np.zeros(self._n)
        f[rows.columns] = rows.spread @ np.asarray(force, dtype=float)
        return f

    # ------------------------------------------------------------------ operators
    def _operator(self, h: float) -> _StepOperator:
        op = self._operators.get(h)
        if op is None:
            op = _RadauOperator(self, h) if self.radau else _StepOperator(self, h)
            self.factorisations += 1
            self._operators[h] = op
            if len(self._operators) > _OPERATOR_CACHE_SIZE:
                self._operators.popitem(last=False)
        else:
            self._operators.move_to_end(h)
        return op

    def _contacts_at(self, x: np.ndarray, op: _StepOperator) -> _Contacts:
        rows = self._located(x)
        # the stacked columns depend on the set of rail dofs only, which stays the same while
        # no contact enters a new element (28 steps in 29 at 200 km/h and 1e-4 s)
        return _Contacts(rows, *self._column_block(rows.columns, op, float))

    def _column_block(self, columns: np.ndarray, op: _StepOperator, dtype: type
                      ) -> tuple[_ColumnSet, np.ndarray]:
        """(step-matrix responses to unit loads on the rail dofs ``columns``, (n, c), their
        closure rows of the hanging sleepers), kept per (columns, h) while reused."""
        key = (columns.tobytes(), op.h)
        block = self._blocks.get(key) if self.reuse else None
        if block is None:
            if self.reuse:
                solved = op.unit_responses(columns, self._n)
            else:
                unit = np.zeros((self._n, columns.size), dtype=dtype)
                unit[columns, np.arange(columns.size)] = 1.0
                stacked = _freeze(op.solve(unit))
                solved = _ColumnSet(tuple(_freeze(np.ascontiguousarray(stacked[:, i]))
                                          for i in range(columns.size)), self._n, dtype)
            closure = (solved.map(self.gap_rows) if self.gap_rows is not None
                       else np.zeros((0, columns.size), dtype=dtype))
            block = (solved, _freeze(np.asarray(closure)))
            if self.reuse:
                self._blocks[key] = block
                if len(self._blocks) > _CONTACT_CACHE_SIZE:
                    self._blocks.popitem(last=False)
        else:
            self._blocks.move_to_end(key)
        return block

    def _free_response(self, state: DirectState, op: _StepOperator) -> _Free:
        key = (id(state), op.h)
        if self.reuse:
            found = self._free.get(key)
            if isinstance(found, _Free) and found.state is state and state.frozen:
                self._free.move_to_end(key)
                return found
        _, af, gamma, beta = self.scheme
        h = op.h
        u, v, a = state.u, state.v, state.a
        u_pred = u + h * v + (h * h * (0.5 - beta)) * a
        v_pred = v + (h * (1.0 - gamma)) * a
        B_u, B_v, B_a = op.history
        rhs = B_u @ u + B_v @ v + B_a @ a
        if af != 0.0:
            # the start load: the equilibrium at the start enters with alpha_f
            rows = self._located(state.x)
            rhs[rows.columns] += op.load_gain * (rows.spread @ state.force)
            if self.gap_rows is not None and state.support_force.size:
                rhs -= op.load_gain * (self.gap_rows.T @ state.support_force)
        found = _Free(state, _freeze(op.solve(rhs)), _freeze(u_pred), _freeze(v_pred))
        if self.reuse and state.frozen:
            self._free[key] = found
            if len(self._free) > _FREE_CACHE_SIZE:
                self._free.popitem(last=False)
        return found

    def _radau_contacts(self, x_mid: np.ndarray, x_end: np.ndarray,
                        op: _StepOperator) -> _RadauContacts:
        key = (x_mid.tobytes(), x_end.tobytes(), op.h)
        if self.reuse:
            # every pass of a step and its compliance read come here with the same positions
            kept = self._radau_kept.get(key)
            if kept is not None:
                self._radau_kept.move_to_end(key)
                return kept
        rows = self._located(x_end)  # first: an end off the track is named by its own x
        mid = self._located(x_mid)
        columns = np.union1d(mid.columns, rows.columns)
        spreads = []
        for located in (mid, rows):
            spread = np.zeros((columns.size, located.spread.shape[1]))
            spread[np.searchsorted(columns, located.columns)] = located.spread
            spreads.append(_freeze(spread))
        found = _RadauContacts(rows, mid, spreads[0], spreads[1],
                               *self._column_block(columns, op, complex))
        if self.reuse:
            self._radau_kept[key] = found
            if len(self._radau_kept) > _CONTACT_CACHE_SIZE:
                self._radau_kept.popitem(last=False)
        return found

    def _radau_kept_free(self, state: DirectState, op: _RadauOperator) -> _RadauFree | None:
        found = self._free.get((id(state), op.h)) if self.reuse else None
        if isinstance(found, _RadauFree) and found.state is state and state.frozen:
            self._free.move_to_end((id(state), op.h))
            return found
        return None

    def _radau_free(self, state: DirectState, op: _RadauOperator,
                    columns: list[int] | None = None) -> _RadauFree:
        """The free response of ``state`` over the step (kept per (state, h) while reused);
        the unit columns of the free dofs ``columns`` are solved in the same call (one
        SuperLU call: each column's numbers are those of a call of its own)."""
        key = (id(state), op.h)
        found = self._radau_kept_free(state, op)
        if found is not None:
            return found
        k_gain, m_gain = op.history
        rhs = k_gain * (self.K @ state.u) + m_gain * (self.M @ state.v)
        if self.gap_rows is not None and state.support_force.size:
            # the start's support forces enter the first stage with 2/3 (linear over the step)
            rhs = rhs - (op.stage_weights[0] * 2.0 / 3.0) * (self.gap_rows.T @ state.support_force)
        if columns:
            block = np.zeros((self._n, 1 + len(columns)), dtype=complex)
            block[:, 0] = rhs
            block[columns, 1 + np.arange(len(columns))] = 1.0
            solved = op.solve(block)
            op.store(columns, solved[:, 1:])
            e = np.ascontiguousarray(solved[:, 0])
        else:
            e = op.solve(rhs)
        d = op.sigma * e - op.ones * state.v
        found = _RadauFree(state, _freeze(state.u + op.to_u(e)),
                           _freeze(state.v + 2.0 * (op.end_row * d).real),
                           _freeze(2.0 * ((op.end_row * op.sigma) * d).real))
        if self.reuse and state.frozen:
            self._free[key] = found
            if len(self._free) > _FREE_CACHE_SIZE:
                self._free.popitem(last=False)
        return found

    def _radau_step(self, state: DirectState, x_end: np.ndarray, force_end: np.ndarray,
                    h: float) -> tuple[DirectState, TrackOutputs]:
        """The Radau IIA step (``_RadauOperator``): the contacts at x(t + h/3) with the force
        2/3 F_0 + 1/3 F+ in the first stage, at x+ with F+ in the second (positions and
        forces linear over the step)."""
        op = self._operator(h)
        assert isinstance(op, _RadauOperator)
        x_mid = state.x + (x_end - state.x) / 3.0
        new_columns: list[int] = []
        if (self.reuse and (x_mid.tobytes(), x_end.tobytes(), h) not in self._radau_kept
                and self._radau_kept_free(state, op) is None):
            # a contact entering a rail element: its new unit columns with the free response
            # (a SuperLU call costs ~6 ms + ~3.5 ms per right-hand side at 22,234 dofs)
            end = self._located(x_end)  # first: an end off the track is named by its own x
            columns = np.union1d(self._located(x_mid).columns, end.columns)
            new_columns = op.missing(columns)
        free = self._radau_free(state, op, new_columns)
        contacts = self._radau_contacts(x_mid, x_end, op)
        w1, w2 = op.stage_weights
        mid_force = (2.0 / 3.0) * state.force + (1.0 / 3.0) * force_end
        load = w1 * (contacts.spread_mid @ mid_force) + w2 * (contacts.spread_end @ force_end)
        # the loads' part of the end values: y = P_21 e_load, u = 2 Re(y), u' = 2 Re(sigma y),
        # u'' = 2 Re(sigma^2 y)
        coefficients = op.end_row * load
        speed = (x_end - state.x) / h
        if self.gap_rows is None and self.reuse:
            # the outputs from the contacts' rail dofs alone ((4 P, k) block); the (n,) end
            # state when first read (the next step, the probes, a copy): a master's repeated
            # pass of this step costs O(P k), not O(n k)
            rows = contacts.rows
            index = rows.dofs.ravel()
            y_rows = contacts.solved.rows(index) @ coefficients
            u_rows = (free.u[index] + 2.0 * y_rows.real).reshape(rows.dofs.shape)
            v_rows = (free.v[index] + 2.0 * (op.sigma * y_rows).real).reshape(rows.dofs.shape)
            rail_z = np.einsum("pd,pd->p", rows.n, u_rows)
            rail_vz = (np.einsum("pd,pd->p", rows.n, v_rows)
                       + speed * np.einsum("pd,pd->p", rows.dn, u_rows))

            def end_values() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
                y = contacts.solved.dot(coefficients)
                sy = op.sigma * y
                return (free.u + 2.0 * y.real, free.v + 2.0 * sy.real,
                        free.a + 2.0 * (op.sigma * sy).real)

            pending = _PendingDirectState(
                end_values, x=rows.x, force=_freeze(force_end.copy()), speed=_freeze(speed),
                previous_step=h, support_force=_freeze(np.zeros(0)))
            return pending, self._outputs(pending, rail_z, rail_vz)
        y = contacts.solved.dot(coefficients)
        sy = op.sigma * y
        u = free.u + 2.0 * y.real
        v = free.v + 2.0 * sy.real
        a = free.a + 2.0 * (op.sigma * sy).real
        support = np.zeros(0)
        if self.gap_rows is not None:
            support = solve_lcp(op.support_compliance, self.gap - self.gap_rows @ u)
            u = u - op.support_u @ support
            v = v - op.support_v @ support
            a = a - op.support_a @ support
            self._active[(contacts.rows.x.tobytes(), h)] = _freeze(support > 0)
            while len(self._active) > _CONTACT_CACHE_SIZE:
                self._active.pop(next(iter(self._active)))
        new = DirectState(u=u, v=v, a=a, x=contacts.rows.x, force=force_end.copy(),
                          speed=speed, previous_step=h, support_force=support).freeze()
        return new, self.outputs(new)

    def _radau_compliance(self, x: np.ndarray, speed: np.ndarray, h: float
                          ) -> tuple[np.ndarray, np.ndarray]:
        op = self._operator(h)
        assert isinstance(op, _RadauOperator)
        x = np.asarray(x, dtype=float).ravel()
        speed = np.broadcast_to(np.asarray(speed, dtype=float), x.shape)
        contacts = self._radau_contacts(x - (2.0 / 3.0) * h * speed, x, op)
        rows = contacts.rows
        w1, w2 = op.stage_weights
        per_force = (w1 / 3.0) * contacts.spread_mid + w2 * contacts.spread_end  # (k, P)
        index = rows.dofs.ravel()
        # the end values' response on the contacts' rail dofs only, (4 P, P), complex
        response = contacts.solved.rows(index) @ per_force
        d_u, d_v = op.to_u(response), op.to_v(response)
        active = self._active.get((rows.x.tobytes(), h))
        if active is not None and active.any():
            closed = np.linalg.solve(op.support_compliance[np.ix_(active, active)],
                                     op.to_u(contacts.closure[active] @ per_force))
            d_u = d_u - op.support_u[index][:, active] @ closed
            d_v = d_v - op.support_v[index][:, active] @ closed
        shape = rows.dofs.shape + (-1,)
        d_u, d_v = d_u.reshape(shape), d_v.reshape(shape)
        d_z = np.einsum("pd,pdq->pq", rows.n, d_u)
        d_vz = (np.einsum("pd,pdq->pq", rows.n, d_v)
                + speed[:, None] * np.einsum("pd,pdq->pq", rows.dn, d_u))
        return d_z, d_vz

    # ------------------------------------------------------------------ outputs
    def outputs(self, state: DirectState) -> TrackOutputs:
        """Outputs of a state: rail deflection N(x) u under each contact and its total
        derivative N(x) u' + v N'(x) u; probes {group: {'z', 'v', 'a'}} (and, with hanging
        sleepers, 'support': closures, their rates and accelerations, and 'force')."""
        rows = self._located(state.x)
        rail_z = rows.value(state.u)
        rail_vz = rows.value(state.v) + state.speed * rows.slope(state.u)
        return self._outputs(state, rail_z, rail_vz)

    def _outputs(self, state: DirectState, rail_z: np.ndarray, rail_vz: np.ndarray
                 ) -> TrackOutputs:
        if not self._probe_slices and self.gap_rows is None:
            return TrackOutputs(rail_z=rail_z, rail_vz=rail_vz)

        def probes() -> dict[str, dict[str, np.ndarray]]:
            values = self._probe_rows @ np.column_stack([state.u, state.v, state.a])
            out = {name: {"z": values[cut, 0], "v": values[cut, 1], "a": values[cut, 2]}
                   for name, cut in self._probe_slices.items()}
            if self.gap_rows is not None:
                closure = self.gap_rows @ np.column_stack([state.u, state.v, state.a])
                out["support"] = {"z": closure[:, 0], "v": closure[:, 1], "a": closure[:, 2],
                                  "force": np.array(state.support_force, copy=True)}
            return out

        if self.reuse:
            return TrackOutputs(rail_z=rail_z, rail_vz=rail_vz, probe_source=probes)
        return TrackOutputs(rail_z=rail_z, rail_vz=rail_vz, probes=probes())

    # ------------------------------------------------------------------ transitions
    def static_state(self, x: np.ndarray, force: np.ndarray,
                     speed: float | np.ndarray = 0.0) -> DirectState:
        """Static equilibrium K u = sum_i N(x_i)^T F_i (with the hanging sleepers' supports
        solved on r K^-1 r^T), u' = u'' = 0; ``speed`` (m/s) is recorded for rail_vz before
        the first step. The state is read-only."""
        x = np.array(x, dtype=float, copy=True).ravel()
        force = np.array(force, dtype=float, copy=True).ravel()
        if x.shape != force.shape:
            raise ValueError(f"{x.size} contact positions but {force.size} forces")
        if not np.all(np.isfinite(force)):
            raise ValueError(f"contact forces must be finite, got {force.tolist()}")
        if self._static_lu is None:
            self._static_lu = factorise(self.K.tocsc())
        u = self._static_lu.solve(self.rail_load(x, force))
        support = np.zeros(0)
        if self.gap_rows is not None:
            if self._static_support is None:
                columns = self._static_lu.solve(self.gap_rows.T.toarray())
                own = self.gap_rows @ columns
                self._static_support = (columns, 0.5 * (own + own.T) + np.diag(self.inv_k))
            columns, compliance = self._static_support
            support = solve_lcp(compliance, self.gap - self.gap_rows @ u)
            u = u - columns @ support
        zeros = np.zeros_like(u)
        return DirectState(u=u, v=zeros, a=zeros.copy(), x=x, force=force,
                           speed=np.broadcast_to(np.asarray(speed, dtype=float),
                                                 x.shape).copy(),
                           previous_step=0.0, support_force=support).freeze()

    def step(self, state: DirectState, x_end: np.ndarray, force_end: np.ndarray, h: float
             ) -> tuple[DirectState, TrackOutputs]:
        """Advance ``state`` by h to contacts at ``x_end`` (m) with forces ``force_end`` (N)
        at the end of the step. Returns (new read-only state, outputs there); ``state`` is not
        changed. ValueError for a contact off the track or a non-positive or non-finite h."""
        if not (isinstance(h, (int, float, np.floating)) and math.isfinite(h) and h > 0):
            raise ValueError(f"step size h = {h!r} s: must be a finite positive number")
        h = float(h)
        x_end = np.asarray(x_end, dtype=float).ravel()
        force_end = np.asarray(force_end, dtype=float).ravel()
        if x_end.shape != state.x.shape or force_end.shape != state.x.shape:
            raise ValueError(f"{x_end.size} positions and {force_end.size} forces for "
                             f"{state.x.size} contacts")
        if not np.all(np.isfinite(force_end)):
            raise ValueError(f"contact forces must be finite, got {force_end.tolist()}")
        if self.radau:
            return self._radau_step(state, x_end, force_end, h)
        op = self._operator(h)
        contacts = self._contacts_at(x_end, op)
        free = self._free_response(state, op)
        load = contacts.rows.spread @ force_end
        u = free.u + contacts.solved.dot(load)
        support = np.zeros(0)
        if self.gap_rows is not None:
            trial = self.gap_rows @ free.u + contacts.closure @ load
            support = solve_lcp(op.support_compliance, self.gap - trial)
            u = u - op.support_columns @ support
            # the supports closed at the end of this step, for ``compliance``
            self._active[(contacts.rows.x.tobytes(), h)] = _freeze(support > 0)
            while len(self._active) > _CONTACT_CACHE_SIZE:
                self._active.pop(next(iter(self._active)))
        a = op.acceleration_gain * (u - free.u_pred)
        v = free.v_pred + op.velocity_gain * (u - free.u_pred)
        new = DirectState(u=u, v=v, a=a, x=contacts.rows.x, force=force_end.copy(),
                          speed=(x_end - state.x) / h, previous_step=h,
                          support_force=support).freeze()
        return new, self.outputs(new)

    def compliance(self, x: np.ndarray, speed: np.ndarray, h: float, hp: float
                   ) -> tuple[np.ndarray, np.ndarray]:
        """(d rail_z / d F, d rail_vz / d F), (P, P) with [i, j] = d output_i / d F_j (m/N,
        m/(s N)), of the step of length h that ended with the contacts at ``x`` (m), moving
        at ``speed`` (m/s) over it: N K_eff^-1 N^T and gamma / (beta h) N K_eff^-1 N^T +
        v_i N'_i K_eff^-1 N^T. ``hp`` (the step before) does not enter (a one-step method);
        it is accepted for the interface of ``compliance.StepCompliance.matrices``. Scheme
        'radau': the derivatives of the Radau step's end values, the first stage's positions
        taken as x - 2/3 h speed. With
        hanging sleepers: the compliance with the supports as they are (open, or closed with
        their contact compliance) at the end of the last step to ``x`` with h, if it was
        taken; else with open supports."""
        h = float(h)
        if self.radau:
            return self._radau_compliance(x, speed, h)
        op = self._operator(h)
        contacts = self._contacts_at(np.asarray(x, dtype=float), op)
        rows = contacts.rows
        speed = np.broadcast_to(np.asarray(speed, dtype=float), rows.x.shape)
        index = rows.dofs.ravel()
        # K_eff^-1 N^T on the contacts' rail dofs only, (P, 4, P)
        response = contacts.solved.rows(index) @ rows.spread
        active = self._active.get((rows.x.tobytes(), h))
        if active is not None and active.any():
            # closed supports: S_A = C_AA^-1 (closure_A - gap_A), their load -r_A^T S_A
            closed = np.linalg.solve(op.support_compliance[np.ix_(active, active)],
                                     contacts.closure[active] @ rows.spread)
            response = response - op.support_columns[index][:, active] @ closed
        response = response.reshape(rows.dofs.shape + (-1,))
        d_z = np.einsum("pd,pdq->pq", rows.n, response)
        d_dx = np.einsum("pd,pdq->pq", rows.dn, response)
        d_vz = op.velocity_gain * d_z + speed[:, None] * d_dx
        return d_z, d_vz
