"""Rail interpolation of a modal model at many points at once (paper Eq. 16), vectorised.

``locate_on_rail`` is the one element search and Timoshenko interpolation of the rail, for an
array of positions (``ModalModel.rail_point`` and ``receptance.rail_load_vector`` are its
single-point uses), ``ModalRail`` the modal rows, residual flexibilities and probe residuals
at located points (``ModalModel.rail_row``, ``residual_between`` and ``probe_residual_to``
batched; tested equal). The track's time stepping and the monolithic
reference use these: one call per quantity and step instead of one per point, which is what
the track FMU's step costs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .elements import (
    locate_on_line,
    timoshenko_shape_functions,
    timoshenko_shape_second_derivative,
)

if TYPE_CHECKING:  # modal.py imports this module
    from .modal import ModalModel
    from .parameters import RailParameters

__all__ = ["RailLocation", "locate_on_rail", "rail_shear_ratios", "ModalRail"]


def rail_shear_ratios(rail: RailParameters, rail_x: np.ndarray) -> np.ndarray:
    """phi = 12 E I / (kappa G A L^2) of each rail element between the nodes ``rail_x`` (m)."""
    return 12.0 * rail.bending_stiffness / (rail.shear_stiffness * np.diff(rail_x) ** 2)


@dataclass(frozen=True)
class RailLocation:
    """Rail points located on the mesh: element, rail-dof rows and shape functions.

    Attributes (P points): element (P,), dofs (P, 4) rows (w1, t1, w2, t2) of the rail-dof
    vectors, n (P, 4) Nw, dn (P, 4) dNw/dx (1/m), d2n (P, 4) d2Nw/dx2 (1/m^2).
    """

    element: np.ndarray
    dofs: np.ndarray
    n: np.ndarray
    dn: np.ndarray
    d2n: np.ndarray

    def shape(self, derivative: int) -> np.ndarray:
        return (self.n, self.dn, self.d2n)[derivative]


def locate_on_rail(rail_x: np.ndarray, rail_phi: np.ndarray, x: np.ndarray,
                   derivatives: bool = True) -> RailLocation:
    """Element search and Timoshenko shape functions for an array of positions x (m) on the
    rail nodes ``rail_x`` with the elements' ``rail_phi`` (``rail_shear_ratios``);
    ``derivatives=False``: d2n left as zeros, to save time."""
    x = np.asarray(x, dtype=float).ravel()
    if np.any(~np.isfinite(x)) or np.any(x < rail_x[0]) or np.any(x > rail_x[-1]):
        bad = x[~((x >= rail_x[0]) & (x <= rail_x[-1]))]
        raise ValueError(f"rail position x = {float(bad[0])!r} m is outside the modelled track "
                         f"[{rail_x[0]:g}, {rail_x[-1]:g}] m")
    element, xi = locate_on_line(rail_x, x)
    length = rail_x[element + 1] - rail_x[element]
    phi = rail_phi[element]
    n, dn, _ = timoshenko_shape_functions(xi, length, phi)
    d2n = timoshenko_shape_second_derivative(xi, length, phi) if derivatives else \
        np.zeros_like(n)
    dofs = 2 * element[:, None] + np.arange(4)[None, :]
    return RailLocation(element, dofs, np.atleast_2d(n), np.atleast_2d(dn), np.atleast_2d(d2n))


_FEW = 8
"""Up to this many points ``ModalRail.locate`` (without second derivatives) takes the scalar
path :func:`_locate_few`."""


def _locate_few(rail_x: np.ndarray, rail_phi: np.ndarray, x: np.ndarray) -> RailLocation:
    """``locate_on_rail(rail_x, rail_phi, x, derivatives=False)`` for a few points, bit for bit.

    The same element search (``locate_on_line``) and the same expressions of
    ``timoshenko_shape_functions``, evaluated per point on Python floats, which round every
    operation like numpy's float64 (IEEE double, same order of operations): for the two
    contacts of a track step this is several times faster than some sixty numpy operations on
    arrays of two elements (issue 15; tested equal)."""
    first, last = float(rail_x[0]), float(rail_x[-1])
    points = x.tolist()
    if not all(first <= xe <= last for xe in points):  # NaN fails too
        return locate_on_rail(rail_x, rail_phi, x, derivatives=False)  # raises, naming x
    element = np.clip(np.searchsorted(rail_x, x, side="right") - 1, 0, rail_x.size - 2)
    n_rows, dn_rows = [], []
    for e, xe in zip(element.tolist(), points, strict=True):
        left, right = float(rail_x[e]), float(rail_x[e + 1])
        xi = (xe - left) / (right - left)
        L = right - left
        phi = float(rail_phi[e])
        s = 1.0 / (1.0 + phi)
        x2, x3 = xi * xi, xi * xi * xi
        n_rows.append((s * (2 * x3 - 3 * x2 - phi * xi + 1 + phi),
                       s * L * (x3 - (2 + phi / 2) * x2 + (1 + phi / 2) * xi),
                       s * (-2 * x3 + 3 * x2 + phi * xi),
                       s * L * (x3 - (1 - phi / 2) * x2 - (phi / 2) * xi)))
        dn_rows.append((s * (6 * x2 - 6 * xi - phi) / L,
                        s * (3 * x2 - (4 + phi) * xi + (1 + phi / 2)),
                        s * (-6 * x2 + 6 * xi + phi) / L,
                        s * (3 * x2 - (2 - phi) * xi - phi / 2)))
    n = np.array(n_rows)
    dofs = 2 * element[:, None] + np.arange(4)[None, :]
    return RailLocation(element, dofs, n, np.array(dn_rows), np.zeros_like(n))


class ModalRail:
    """Rail deflection of a ``ModalModel`` at many points at once (Eq. 16).

    ``rows(loc)`` gives the complex modal rows N(x) P^wr (the paper's T of Eq. 19) with the
    conjugate-pair weight not applied; a deflection is Re(sum_n weight_n row_n q_n) plus the
    residual flexibility times the contact forces.
    """

    def __init__(self, model: ModalModel) -> None:
        self.model = model
        self.weight = np.asarray(model.weight, dtype=float)
        self.eigenvalues = np.asarray(model.eigenvalues, dtype=complex)
        # the complex shapes seen as interleaved (re, im) floats: a real contraction with the
        # real shape functions gives the same numbers 2.5 times faster than a complex one
        self._shapes_real = np.ascontiguousarray(model.rail_shapes, dtype=complex).view(float)

    def locate(self, x: np.ndarray, derivatives: bool = True) -> RailLocation:
        x = np.asarray(x, dtype=float).ravel()
        if not derivatives and 0 < x.size <= _FEW:
            return _locate_few(self.model.rail_x, self.model.rail_phi, x)
        return locate_on_rail(self.model.rail_x, self.model.rail_phi, x, derivatives)

    def rows(self, loc: RailLocation, derivative: int = 0) -> np.ndarray:
        """(P, m) complex rows of w (derivative 0), dw/dx (1) or d2w/dx2 (2)."""
        real = np.einsum("pd,pdm->pm", loc.shape(derivative), self._shapes_real[loc.dofs])
        return real.view(complex)

    def contact_rows(self, loc: RailLocation) -> tuple[np.ndarray, np.ndarray]:
        """``(rows(loc), rows(loc, 1))``, the same numbers: per point, the same sum over its
        four dofs, on the shapes' rows in place (an element's dofs w1, t1, w2, t2 are four
        consecutive rows) instead of a gathered copy of them (a third of a megabyte for two
        contacts on the paper's track)."""
        shapes = self._shapes_real
        rows = np.empty((len(loc.element), shapes.shape[1]))
        rows_dx = np.empty_like(rows)
        for p, first in enumerate(loc.dofs[:, 0].tolist()):
            block = shapes[first:first + 4]
            np.einsum("d,dm->m", loc.n[p], block, out=rows[p])
            np.einsum("d,dm->m", loc.dn[p], block, out=rows_dx[p])
        return rows.view(complex), rows_dx.view(complex)

    def contact_residuals(self, loc: RailLocation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(residual(loc, loc), residual(loc, loc, 1, 0), residual(loc, loc, 0, 1))`` from one
        gather of the residual flexibility (the same numbers)."""
        block = self.model.rail_residual[loc.dofs[:, :, None, None], loc.dofs[None, None, :, :]]
        return (np.einsum("pd,pdqe,qe->pq", loc.n, block, loc.n),
                np.einsum("pd,pdqe,qe->pq", loc.dn, block, loc.n),
                np.einsum("pd,pdqe,qe->pq", loc.n, block, loc.dn))

    def residual(self, a: RailLocation, b: RailLocation, derivative_a: int = 0,
                 derivative_b: int = 0) -> np.ndarray:
        """(Pa, Pb) residual flexibility between rail points (m/N), or its x-derivatives."""
        block = self.model.rail_residual[a.dofs[:, :, None, None], b.dofs[None, None, :, :]]
        return np.einsum("pd,pdqe,qe->pq", a.shape(derivative_a), block, b.shape(derivative_b))

    def probe_residual(self, name: str, index: int, b: RailLocation, derivative_b: int = 0
                       ) -> np.ndarray:
        """(Pb,) residual flexibility between probe ``name[index]`` and rail points (m/N)."""
        row = self.model.probe_residual[name][index]
        return np.einsum("pd,pd->p", b.shape(derivative_b), row[b.dofs])
