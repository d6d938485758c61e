"""Fixed-point acceleration of the interface iteration, and the interface predictor.

Pure numpy, no FMI. Each accelerator proposes the next iterate x_{k+1} from the current
iterate x_k and its image G(x_k) under one pass of the coupled slaves; the residual is
r_k = G(x_k) - x_k. The master works in scaled variables (each interface variable divided by
its tolerance scale), so that forces in N and displacements in m weigh alike.

- `ConstantRelaxation`: x_{k+1} = x_k + omega r_k (omega = 1: plain fixed point).
- `Aitken`: dynamic under-relaxation, omega_k = -omega_{k-1} r_{k-1}.(r_k - r_{k-1}) /
  |r_k - r_{k-1}|^2 (Irons-Tuck / Kuettler-Wall); the last omega of a step starts the next.
- `IQNILS`: interface quasi-Newton with an inverse Jacobian from least squares (Degroote,
  Bathe and Vierendeels 2009): with V the residual differences and W the differences of the
  images, c = argmin |V c + r_k| and x_{k+1} = G(x_k) + W c; secant pairs of the last
  `reuse_steps` accepted steps are kept (IQN-ILS(q)), filtered for linear dependence.
- `JacobianIQN` ('newton'): IQN-ILS on top of a prior Jacobian J of G that the master assembles
  from the FMUs' declared step Jacobians (`railcosim_orchestrator.jacobian`): the secant pairs
  give the inverse of the residual's Jacobian on their span, (J - I)^-1 the rest, so the first
  update of a step is Newton's x - (J - I)^-1 r; a prior that does not reduce the residual is
  dropped for the rest of the step (plain IQN-ILS).
"""

from __future__ import annotations

import functools
import math
from collections import deque
from collections.abc import Sequence
from typing import Any, cast

import numpy as np

_GUFUNCS: Any = None  # the gufuncs behind np.linalg.lstsq / solve, called without the wrapper
try:
    import numpy.linalg._linalg as _numpy_linalg
    from numpy.linalg import _umath_linalg

    _LSTSQ_ERROR = _numpy_linalg._raise_linalgerror_lstsq  # type: ignore[attr-defined]
    _SINGULAR_ERROR = _numpy_linalg._raise_linalgerror_singular  # type: ignore[attr-defined]
    _GUFUNCS = _umath_linalg
except (ImportError, AttributeError):  # pragma: no cover - another numpy: its wrappers then
    pass
_ERROR_STATE: Any = None  # numpy's error-state context variable and its maker (np.errstate's)
try:
    from numpy._core import _ufunc_config

    _ERROR_STATE = (_ufunc_config._extobj_contextvar,  # type: ignore[attr-defined]
                    _ufunc_config._make_extobj)  # type: ignore[attr-defined]
    # private numpy internals: tried once here with the arguments used below, so that a numpy
    # whose internals differ takes np.errstate instead of failing in a step
    _ERROR_STATE[1](call=None, invalid="call", over="ignore", divide="ignore",
                    under="ignore")
except Exception:  # noqa: BLE001 - another numpy: np.errstate then  # pragma: no cover
    _ERROR_STATE = None
_EPS = float(np.finfo(float).eps)
_QUICK_ROWS = 8
"""Up to this many unknowns the IQN-ILS filter's decisions are worked out in Python floats."""
_DECISION_BAND = 1e-10
"""|rest| / |column| this close to the filter tolerance: numpy decides (`_kept_quickly`)."""
_NORM_RANGE = (1e-150, 1e150)


def least_squares(v: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.linalg.lstsq(v, b, rcond=None)[0] for a real matrix v (m x n, m, n >= 1) and a
    vector b, bit for bit: the same LAPACK routine with the same rcond (eps max(m, n)) and the
    same floating-point error handling, without the wrapper's checks and conversions (they cost
    about 9 of its 16 us on the master's few unknowns)."""
    if _GUFUNCS is None or v.dtype != np.float64 or b.dtype != np.float64:
        return np.linalg.lstsq(v, b, rcond=None)[0]
    m, n = v.shape
    if _ERROR_STATE is None:
        with np.errstate(call=_LSTSQ_ERROR, invalid="call", over="ignore",
                         divide="ignore", under="ignore"):
            x = _GUFUNCS.lstsq(v, b[:, np.newaxis], _EPS * max(n, m),
                               signature="ddd->ddid")[0]
        return x[:, 0]
    # what np.errstate(...) does on entry and exit, without its Python object (1.9 -> 0.5 us)
    variable, make = _ERROR_STATE
    token = variable.set(make(call=_LSTSQ_ERROR, invalid="call", over="ignore",
                              divide="ignore", under="ignore"))
    try:
        x = _GUFUNCS.lstsq(v, b[:, np.newaxis], _EPS * max(n, m), signature="ddd->ddid")[0]
    finally:
        variable.reset(token)
    return x[:, 0]


def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.linalg.solve(a, b) for a real square matrix a and a vector b, bit for bit (the same
    LAPACK gesv and error handling: a singular a is a LinAlgError), without the wrapper."""
    if _GUFUNCS is None or a.dtype != np.float64 or b.dtype != np.float64 or \
            a.ndim != 2 or b.ndim != 1 or a.shape[0] != a.shape[1]:
        return np.linalg.solve(a, b)
    if _ERROR_STATE is None:
        with np.errstate(call=_SINGULAR_ERROR, invalid="call", over="ignore",
                         divide="ignore", under="ignore"):
            return _GUFUNCS.solve1(a, b, signature="dd->d")
    variable, make = _ERROR_STATE  # np.errstate's entry and exit (see least_squares)
    token = variable.set(make(call=_SINGULAR_ERROR, invalid="call", over="ignore",
                              divide="ignore", under="ignore"))
    try:
        return _GUFUNCS.solve1(a, b, signature="dd->d")
    finally:
        variable.reset(token)


@functools.lru_cache(maxsize=8)
def _identity(n: int) -> np.ndarray:
    """np.eye(n), made once per size (read only: the master's few sizes are reused every
    step)."""
    identity = np.eye(n)
    identity.flags.writeable = False
    return identity


def _norm(vector: np.ndarray) -> float:
    """np.linalg.norm of a real vector, bit for bit (sqrt of its dot product)."""
    return math.sqrt(vector.dot(vector))


class ConstantRelaxation:
    """Fixed relaxation factor `relaxation` (1.0: plain fixed-point iteration)."""

    name = "constant"

    def __init__(self, relaxation: float = 1.0):
        self.relaxation = relaxation

    def start_step(self) -> None:
        pass

    def update(self, x: np.ndarray, image: np.ndarray) -> np.ndarray:
        return x + self.relaxation * (image - x)

    def accept_step(self) -> None:
        pass

    def discard_step(self) -> None:
        pass

    def forget(self) -> None:
        pass

    def snapshot(self) -> object:
        return None

    def restore(self, snapshot: object) -> None:
        pass


class Aitken:
    """Aitken dynamic relaxation; the factor is carried over from step to step."""

    name = "aitken"

    def __init__(self, initial_relaxation: float = 0.5, smallest: float = 1e-4,
                 largest: float = 10.0):
        self.initial_relaxation = initial_relaxation
        self.smallest = smallest
        self.largest = largest
        self.relaxation = initial_relaxation
        self._previous_residual: np.ndarray | None = None

    def start_step(self) -> None:
        self._previous_residual = None

    def update(self, x: np.ndarray, image: np.ndarray) -> np.ndarray:
        residual = image - x
        if self._previous_residual is not None:
            change = residual - self._previous_residual
            denominator = float(change @ change)
            if denominator > 0.0:
                omega = -self.relaxation * float(self._previous_residual @ change) / denominator
                magnitude = min(max(abs(omega), self.smallest), self.largest)
                self.relaxation = magnitude if omega >= 0 else -magnitude
        self._previous_residual = residual
        return x + self.relaxation * residual

    def accept_step(self) -> None:
        pass

    def discard_step(self) -> None:
        pass

    def forget(self) -> None:
        self.relaxation = self.initial_relaxation

    def snapshot(self) -> object:
        return self.relaxation

    def restore(self, snapshot: object) -> None:
        self.relaxation = float(snapshot)  # type: ignore[arg-type]
        self._previous_residual = None


class IQNILS:
    """Interface quasi-Newton, inverse Jacobian by least squares, reuse of `reuse_steps`."""

    name = "iqn-ils"

    def __init__(self, initial_relaxation: float = 0.5, reuse_steps: int = 2,
                 filter_tolerance: float = 1e-8):
        self.initial_relaxation = initial_relaxation
        self.reuse_steps = reuse_steps
        self.filter_tolerance = filter_tolerance
        self._old: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=max(reuse_steps, 1))
        self._residuals: list[np.ndarray] = []
        self._images: list[np.ndarray] = []

    def start_step(self) -> None:
        self._residuals = []
        self._images = []

    def _columns(self, reuse: bool = True) -> tuple[np.ndarray, np.ndarray] | None:
        """Difference columns, newest first: this step's, then the reused steps' (if
        `reuse`)."""
        v_cols: list[np.ndarray] = []
        w_cols: list[np.ndarray] = []
        for k in range(len(self._residuals) - 1, 0, -1):
            v_cols.append(self._residuals[k] - self._residuals[k - 1])
            w_cols.append(self._images[k] - self._images[k - 1])
        if reuse and self.reuse_steps > 0:
            for v_old, w_old in reversed(self._old):
                v_cols.extend(v_old.T)
                w_cols.extend(w_old.T)
        if not v_cols:
            return None
        return np.array(v_cols).T, np.array(w_cols).T

    def _filter(self, v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Keep the newest columns that are numerically independent (Gram-Schmidt filter).

        The columns kept are all the filter decides: for a few unknowns they are found with
        Python floats (`_kept_quickly`, several times faster than numpy on 4-element
        columns), with numpy as before whenever a decision could differ."""
        keep = self._kept_quickly(v) if v.shape[0] <= _QUICK_ROWS else None
        if keep is None:
            keep = self._kept(v)
        if keep == list(range(v.shape[1])):
            # every column kept: v and w as they are (made for this update, used read-only;
            # v[:, keep] would be a copy of the same values with the same strides)
            return v, w
        return v[:, keep], w[:, keep]

    def _kept(self, v: np.ndarray) -> list[int]:
        """The filter's columns by numpy (modified Gram-Schmidt, twice).

        Norms as sqrt(c . c): what np.linalg.norm computes for a real vector, bit for bit,
        without its dispatch (a few microseconds per call on these 4-element columns)."""
        basis: list[np.ndarray] = []
        keep: list[int] = []
        for j in range(v.shape[1]):
            if len(basis) >= v.shape[0]:
                break  # a full basis: no later column is independent
            column = v[:, j]
            flat = column.ravel(order="K")  # as np.linalg.norm: the same dot product
            norm = math.sqrt(flat.dot(flat))
            if norm == 0.0:
                continue
            rest = column.copy()
            for _ in range(2):  # twice is enough for orthogonality in floating point
                for q in basis:
                    rest -= (q @ rest) * q
            rest_norm = math.sqrt(rest.dot(rest))
            if rest_norm > self.filter_tolerance * norm:
                basis.append(rest / rest_norm)
                keep.append(j)
        return keep

    def _kept_quickly(self, v: np.ndarray) -> list[int] | None:
        """`_kept`'s columns by the same algorithm in Python floats, or None where a decision
        could differ from numpy's: a column whose independence ratio |rest| / |column| lies
        within _DECISION_BAND of the tolerance (the two roundings differ by about 1e-15 in
        that ratio: a few eps for vectors of this length), a norm outside [1e-150, 1e150]
        (underflow, overflow) or a value that is not finite. The decisions are then
        numpy's, so the columns kept, hence the update, are the same bit for bit."""
        tolerance = self.filter_tolerance
        rows = v.shape[0]
        basis: list[list[float]] = []
        keep: list[int] = []
        for j, column in enumerate(v.T.tolist()):
            if len(basis) >= rows:
                break  # every later column is skipped on both paths
            norm = math.sqrt(sum([c * c for c in column]))
            if not _NORM_RANGE[0] < norm < _NORM_RANGE[1]:
                if norm == 0.0 and not any(column):
                    continue  # exactly zero: skipped on both paths
                return None
            rest = column
            for _ in range(2):
                for q in basis:
                    dot = sum([a * b for a, b in zip(q, rest, strict=True)])
                    rest = [r - dot * a for r, a in zip(rest, q, strict=True)]
            rest_norm = math.sqrt(sum([r * r for r in rest]))
            ratio = rest_norm / norm
            if abs(ratio - tolerance) <= _DECISION_BAND:
                return None
            if ratio > tolerance:
                basis.append([r / rest_norm for r in rest])
                keep.append(j)
        return keep

    def update(self, x: np.ndarray, image: np.ndarray) -> np.ndarray:
        residual = image - x
        self._residuals.append(residual)
        self._images.append(image.copy())
        columns = self._columns()
        if columns is not None:
            v, w = self._filter(*columns)
            if v.shape[1] > 0:
                coefficients = least_squares(v, -residual)
                return image + w @ coefficients
        return x + self.initial_relaxation * residual

    def accept_step(self) -> None:
        if self.reuse_steps == 0 or len(self._residuals) < 2:
            return
        v = np.array([self._residuals[k] - self._residuals[k - 1]
                      for k in range(len(self._residuals) - 1, 0, -1)]).T
        w = np.array([self._images[k] - self._images[k - 1]
                      for k in range(len(self._images) - 1, 0, -1)]).T
        self._old.append((v, w))

    def discard_step(self) -> None:
        self._residuals = []
        self._images = []

    def forget(self) -> None:
        """Drop reused secant pairs (e.g. when the step size, hence the Jacobian, changes)."""
        self._old.clear()

    def snapshot(self) -> object:
        return [(v.copy(), w.copy()) for v, w in self._old]

    def restore(self, snapshot: object) -> None:
        self._old.clear()
        for v, w in cast("list[tuple[np.ndarray, np.ndarray]]", snapshot):  # from snapshot()
            self._old.append((v.copy(), w.copy()))
        self.start_step()


class JacobianIQN(IQNILS):
    """IQN-ILS with a prior Jacobian of the fixed-point map (Newton where it is exact).

    `set_jacobian(J, complete)` gives d G / d x for the current step (scaled variables). Each
    update solves c = argmin |V c + r| over the secant columns and takes
    x + (W - V) c + (J - I)^-1 e with e = -r - V c, the part of -r outside the columns: with
    no column yet that is Newton's step, and on the columns' span the measured secants win.
    Without a prior it is IQN-ILS. A complete prior replaces the secant pairs of earlier steps
    (they are not reused); an incomplete one (blocks missing) keeps them, as IQN-ILS does.
    The prior is dropped for the rest of a step (IQN-ILS from there on) when an update made
    with it does not reduce the residual, or when J - I is singular; `fallbacks` counts that.
    """

    name = "newton"

    def __init__(self, initial_relaxation: float = 0.5, reuse_steps: int = 2,
                 filter_tolerance: float = 1e-8):
        super().__init__(initial_relaxation, reuse_steps, filter_tolerance)
        self._prior: np.ndarray | None = None
        self._complete = False
        self._previous_norm = math.inf
        self._used_prior = False
        self.fallbacks = 0
        self.newton_updates = 0

    def start_step(self) -> None:
        super().start_step()
        self._prior = None
        self._complete = False
        self._previous_norm = math.inf
        self._used_prior = False

    def set_jacobian(self, jacobian: np.ndarray | None, complete: bool = False) -> None:
        """The prior d G / d x for this step (scaled variables), or None."""
        # (logical_and.reduce: what .all() reduces with, without its Python layer)
        if jacobian is None or not np.logical_and.reduce(np.isfinite(jacobian), axis=None):
            self._prior = None
            return
        self._prior = np.asarray(jacobian, dtype=float) - _identity(len(jacobian))
        self._complete = complete

    @property
    def has_prior(self) -> bool:
        return self._prior is not None

    def _drop_prior(self) -> None:
        self._prior = None
        self.fallbacks += 1

    def update(self, x: np.ndarray, image: np.ndarray) -> np.ndarray:
        residual = image - x
        norm = _norm(residual)
        if self._prior is not None and self._used_prior and norm >= self._previous_norm:
            self._drop_prior()  # the last update with the prior made things worse
        self._previous_norm = norm
        self._used_prior = False
        if self._prior is None:
            return super().update(x, image)
        self._residuals.append(residual)
        self._images.append(image.copy())
        columns = self._columns(reuse=not self._complete)
        rest = -residual
        step = None  # zero: the Newton part below is added to 0.0 (as to np.zeros_like(x))
        if columns is not None:
            v, w = self._filter(*columns)
            if v.shape[1] > 0:
                coefficients = least_squares(v, -residual)
                rest = -residual - v @ coefficients
                step = (w - v) @ coefficients
        try:
            newton = solve(self._prior, rest)
            step = newton + 0.0 if step is None else step + newton
        except np.linalg.LinAlgError:
            self._drop_prior()
            self._residuals.pop()
            self._images.pop()
            return super().update(x, image)
        self.newton_updates += 1
        self._used_prior = True
        return x + step


def make_accelerator(name: str, initial_relaxation: float, reuse_steps: int):
    """The accelerator named in CouplingSettings.acceleration ('auto' is resolved by the
    master: 'newton' where FMUs declare step Jacobians, else 'iqn-ils')."""
    if name == "newton":
        return JacobianIQN(initial_relaxation, reuse_steps)
    if name == "iqn-ils":
        return IQNILS(initial_relaxation, reuse_steps)
    if name == "aitken":
        return Aitken(initial_relaxation)
    if name == "constant":
        return ConstantRelaxation(initial_relaxation)
    raise ValueError(f"unknown acceleration {name!r}")


def extrapolate(times: Sequence[float], values: Sequence[np.ndarray], time: float,
                order: int) -> np.ndarray:
    """Polynomial (Lagrange) extrapolation of `values` at `times` to `time`.

    Uses the last min(order, len - 1) + 1 points, so the order builds up at the start of a
    run. Times need not be equally spaced (the step size changes).
    """
    used = min(order, len(times) - 1) + 1
    ts = list(times)[-used:]
    ys = list(values)[-used:]
    if used == 3:  # the default order, written out: the same operations as the loop below
        (t0, t1, t2), (y0, y1, y2) = ts, ys
        w0 = (time - t1) / (t0 - t1) * ((time - t2) / (t0 - t2))
        w1 = (time - t0) / (t1 - t0) * ((time - t2) / (t1 - t2))
        w2 = (time - t0) / (t2 - t0) * ((time - t1) / (t2 - t1))
        return (0.0 + w0 * np.asarray(y0, dtype=float) + w1 * np.asarray(y1, dtype=float)
                + w2 * np.asarray(y2, dtype=float))
    result: np.ndarray | None = None
    for i, (ti, yi) in enumerate(zip(ts, ys, strict=True)):
        weight = 1.0
        for j, tj in enumerate(ts):
            if j != i:
                weight *= (time - tj) / (ti - tj)
        term = weight * np.asarray(yi, dtype=float)
        # 0.0 + the first term: what adding it to zeros gives (-0.0 becomes 0.0)
        result = 0.0 + term if result is None else result + term
    assert result is not None  # at least one point
    return result
