"""The track step's per-mode arithmetic: numba kernel when available, numpy otherwise.

:func:`modal_step_numpy` is the reference: the very operations ``MovingLoadTrack.step`` and
its outputs did before the kernel existed, so without numba the numbers are unchanged bit for
bit (the modal load's sum over the contacts is written out in einsum's order,
:func:`contact_load`). The compiled kernel (``kernels_numba.modal_step``) does the same per
mode in one loop (one pass over memory instead of about twenty array operations); its sums run
in another order, so it agrees with numpy to round-off (tested to 1e-12 relative).
``RAILCOSIM_NUMBA=0`` forces numpy (:mod:`railcosim_fmus.common.jit`).

:func:`modal_jacobian_numpy` gives the modal parts of the step compliance (the derivatives of
the three contractions with respect to the end forces, :mod:`.compliance`); the compiled
``modal_step_jacobian`` computes them in the same loop as the step (for a few contacts they
cost less than a third of it), so a first pass at new positions also has the step's Jacobian;
``first_pass`` adds the rail outputs and the step compliance assembled from them in the same
call (the track's first pass at new positions in one kernel call, issue 15 session 8).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np

from ..common.jit import load_kernels

__all__ = ["contact_load", "modal_step_numpy", "modal_jacobian_numpy", "probe_outputs_numpy",
           "compiled_modal_step", "compiled_modal_step_jacobian", "compiled_modal_state",
           "compiled_contact_geometry", "compiled_first_pass"]


def contact_load(force: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """g = sum_i force_i rows_i, (m,) complex: ``np.einsum("i,im->m", force, rows)`` bit for bit
    (signed zeros included: the sum starts from zero and adds the contacts in order, as
    einsum's loop does) at a third of its cost for two contacts (issue 15; tested)."""
    g = force[0] * rows[0]
    g += 0.0  # einsum's sum starts from +0: -0 becomes +0
    for i in range(1, len(force)):
        g += force[i] * rows[i]
    return g


def modal_step_numpy(E: np.ndarray, c0: np.ndarray, c1: np.ndarray, c2: np.ndarray,
                     q0: np.ndarray, g0: np.ndarray, g_prev: np.ndarray, rows: np.ndarray,
                     rows_dx: np.ndarray, weight: np.ndarray, lam: np.ndarray,
                     force: np.ndarray, h: float, hp: float
                     ) -> tuple[np.ndarray, ...]:
    """Modal update of one step and the modal parts of the rail outputs.

    Args: E, c0, c1, c2: (m,) step coefficients (``exponential_step_coefficients``,
    ``quadratic_step_coefficient``); q0, g0, g_prev: (m,) modal state, load at the step start
    and at the start of the previous step; rows, rows_dx: (P, m) modal rows of the contacts at
    the step end and their x-slopes; weight, lam: (m,) conjugate-pair weights and eigenvalues;
    force: (P,) end forces, N; h, hp: this and the previous step, s (hp = 0: linear load).

    Returns (q, g, dg/dt, dq/dt at the end; Re rows @ (w q), Re rows @ (w dq/dt),
    Re rows_dx @ (w q)).
    """
    g = contact_load(force, rows)
    slope = (g - g0) / h
    if hp > 0:
        curvature = (slope - (g0 - g_prev) / hp) / (h + hp)
    else:
        curvature = np.zeros_like(g)
    q = E * q0 + c0 * g0 + c1 * g + c2 * curvature
    rate = slope + curvature * h
    qdot = lam * q + g
    wq = weight * q
    wqdot = weight * qdot
    return (q, g, rate, qdot, (rows @ wq).real, (rows @ wqdot).real, (rows_dx @ wq).real)


def modal_jacobian_numpy(rows: np.ndarray, rows_dx: np.ndarray, wk: np.ndarray,
                         wk_rate: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Derivatives of the step's three modal contractions with respect to the end forces,
    (P, P) each with [i, j] = d / d F_j: Re(rows wk rows^T) (of Re rows @ (w q)),
    Re(rows wk_rate rows^T) (of Re rows @ (w dq/dt)), Re(rows_dx wk rows^T) (of
    Re rows_dx @ (w q)); wk = w k and wk_rate = w (lambda k + 1) with k = dq/dg at the end
    (:meth:`.dynamics.MovingLoadTrack.gains`)."""
    return (((rows * wk) @ rows.T).real, ((rows * wk_rate) @ rows.T).real,
            ((rows_dx * wk) @ rows.T).real)


def probe_outputs_numpy(prows: np.ndarray, q: np.ndarray, qdot: np.ndarray, rate: np.ndarray,
                        lam: np.ndarray, resid: np.ndarray, resid_dx: np.ndarray,
                        force: np.ndarray, force_rate: np.ndarray, speed: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The probe outputs (z m, v m/s, a m/s^2), (k,) each, of a state: the modal part from the
    weighted probe rows ``prows`` (k, m) and q, dq/dt, dg/dt (``rate``), the residual part
    from the residual flexibilities to the contacts ``resid`` (k, P) and their x-derivatives
    ``resid_dx`` with the contact forces, force rates and speeds (P,) (its acceleration term,
    which needs d2F/dt2, left out). numpy only: a compiled loop with the sums over the modes
    in order was slower than BLAS here (42 against 31 us for 6 points and 2,116 modes)."""
    qddot = lam * qdot + rate
    z = (prows @ q).real + resid @ force
    v = (prows @ qdot).real + resid @ force_rate + resid_dx @ (speed * force)
    a = (prows @ qddot).real
    return z, v, a


def _forces(force: np.ndarray) -> np.ndarray:
    """The end forces as the kernels' one argument type: a new writeable float array. A
    read-only one (a repeated pass's) would be another signature to numba, loaded or compiled
    at its first call inside the run instead of at initialisation (issue 15)."""
    return np.array(force, dtype=float)


def _compiled_module() -> ModuleType | None:
    """``kernels_numba`` through the stable on-disk copy (:mod:`..common.jit`), or None."""
    return load_kernels(Path(__file__).with_name("kernels_numba.py"), "track")


def compiled_modal_step() -> Callable[..., tuple[np.ndarray, ...]] | None:
    """The numba kernel with the signature of :func:`modal_step_numpy`, or None."""
    module = _compiled_module()
    if module is None:
        return None
    kernel = module.modal_step

    def modal_step(E, c0, c1, c2, q0, g0, g_prev, rows, rows_dx, weight, lam, force, h, hp):
        # wk, wk_rate unused without the Jacobian: any complex arrays of the modes
        q, g, rate, qdot, sums, _ = kernel(
            E, c0, c1, c2, q0, g0, g_prev, rows, rows_dx, weight, lam,
            _forces(force), float(h), float(hp), E, E, 1)
        return q, g, rate, qdot, sums[0], sums[1], sums[2]

    return modal_step


def compiled_modal_state() -> Callable[..., tuple[np.ndarray, ...]] | None:
    """The numba kernel with the arguments of :func:`modal_step_numpy` giving only the state
    part of its result, (q, g, dg/dt, dq/dt) (read-only: rows of one array, the kernel's one
    result: ``kernels_numba.modal_state``, the loop of ``modal_step``, the same bits), or
    None."""
    module = _compiled_module()
    if module is None:
        return None
    kernel = module.modal_state

    def modal_state(E, c0, c1, c2, q0, g0, g_prev, rows, rows_dx, weight, lam, force, h, hp):
        state = kernel(E, c0, c1, c2, q0, g0, g_prev, rows, weight, lam, _forces(force),
                       float(h), float(hp))
        state.setflags(write=False)  # its rows (views) are read-only too
        return tuple(state)

    return modal_state


def compiled_modal_step_jacobian() -> Callable[..., tuple[np.ndarray, ...]] | None:
    """The numba kernel of :func:`modal_step_numpy` followed by :func:`modal_jacobian_numpy`
    in one loop (arguments of the first, then wk, wk_rate; returns the seven outputs of the
    first and the three of the second), or None."""
    module = _compiled_module()
    if module is None:
        return None
    kernel = module.modal_step

    def modal_step_jacobian(E, c0, c1, c2, q0, g0, g_prev, rows, rows_dx, weight, lam, force,
                            h, hp, wk, wk_rate):
        q, g, rate, qdot, sums, jac = kernel(
            E, c0, c1, c2, q0, g0, g_prev, rows, rows_dx, weight, lam,
            _forces(force), float(h), float(hp), wk, wk_rate, 2)
        return q, g, rate, qdot, sums[0], sums[1], sums[2], jac[0], jac[1], jac[2]

    return modal_step_jacobian


def compiled_contact_geometry() -> Callable[..., tuple[np.ndarray, ...]] | None:
    """The numba kernel ``contact_geometry(rail_x, rail_phi, shapes, residual,
    probe_residual, x)`` (``kernels_numba.py``): the contacts' element, rail dofs, shape
    functions, modal rows and residual flexibilities in one call, the numbers of
    ``MovingLoadTrack._geometry``'s numpy path to round-off; or None."""
    module = _compiled_module()
    return None if module is None else module.contact_geometry



def compiled_first_pass() -> Callable[..., tuple[np.ndarray, ...]] | None:
    """The numba kernel ``first_pass`` (``kernels_numba.py``): the step of
    :func:`modal_step_numpy` with its Jacobian, the rail outputs and the step compliance in one
    call, arguments (those of :func:`modal_step_numpy`, wk, wk_rate, flex, flex_da, flex_db,
    speed, force_rate, parts: 2 with the Jacobian, 1 without), returning (q, g, dg/dt,
    dq/dt, (rail_z, rail_vz) stacked (2P,), their (2P, P) Jacobian or zeros); or None.
    ``force``, ``speed`` and ``force_rate`` must be writeable float arrays (one signature,
    compiled at initialisation)."""
    module = _compiled_module()
    return None if module is None else module.first_pass
