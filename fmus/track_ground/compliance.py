"""Step compliance of the modal track: d rail_z / d F and d rail_vz / d F over one step.

For a given state at the start of a step and given contact positions at its end, the track's
outputs at the end of the step are affine in the contact forces at the end of the step
(:mod:`railcosim_fmus.track_ground.dynamics`): the modal load g = sum_j rows_j F_j at the end
enters the exact update of each modal equation linearly,

    q_n(t + h) = E_n q_n + c0_n g_n(t) + c1_n g_n(t + h) + c2_n kappa_n,

with the load curvature kappa = ((g(t + h) - g(t)) / h - (g(t) - g(t - hp)) / hp) / (h + hp)
of the quadratic through the step before (hp = 0 after a start from statics: no curvature
term). Hence d q_n / d F_j = k_n rows_jn with k_n = c1_n + c2_n / (h (h + hp)) (c1_n for
hp = 0), and, with w_n the conjugate-pair weights, G the residual flexibility between the
contacts and v_i the contact speeds over the step:

    d rail_z_i / d F_j  = Re(sum_n rows_in w_n k_n rows_jn) + G_ij
    d rail_vz_i / d F_j = Re(sum_n rows_in w_n (lambda_n k_n + 1) rows_jn)
                          + G_ij r + dG_ij/dt + v_i Re(sum_n rows'_in w_n k_n rows_jn)

where r = d(dF/dt)/dF at the end of the step, 1/h + 1/(h + hp) (1/h for hp = 0), from the
force interpolant's end slope, and dG_ij/dt = v_i dG/dx_i + v_j dG/dx_j. These are exact
(the derivatives of the very arithmetic the step does, to round-off): the irregularity
under a wheel depends on its position only. Pure numpy; no FMI.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .kernels import modal_jacobian_numpy

if TYPE_CHECKING:  # dynamics.py imports this module
    from .dynamics import MovingLoadTrack

__all__ = ["StepCompliance", "assemble_compliance"]


def assemble_compliance(modal: tuple[np.ndarray, np.ndarray, np.ndarray], flex: np.ndarray,
                        flex_da: np.ndarray, flex_db: np.ndarray, speed: np.ndarray, h: float,
                        hp: float) -> tuple[np.ndarray, np.ndarray]:
    """(d rail_z / d F, d rail_vz / d F) from the modal parts ``modal`` =
    (Re(rows w k rows^T), Re(rows w (lambda k + 1) rows^T), Re(rows' w k rows^T))
    (:func:`.kernels.modal_jacobian_numpy`), the residual flexibility G between the contacts
    and its x-derivatives dG/dx_i, dG/dx_j, the contact speeds (m/s) and the step sizes (s)."""
    d_zm, d_vzm, d_dzm = modal
    flex_rate = speed[:, None] * flex_da + flex_db * speed[None, :]
    force_rate_gain = 1.0 / h + (1.0 / (h + hp) if hp > 0 else 0.0)
    d_z = d_zm + flex
    d_vz = d_vzm + flex * force_rate_gain + flex_rate + speed[:, None] * d_dzm
    return d_z, d_vz


class StepCompliance:
    """The step compliance of a ``MovingLoadTrack`` (constant data only; the modal gains are
    the track's, cached per step size pair)."""

    def __init__(self, track: MovingLoadTrack) -> None:
        self.track = track

    def matrices(self, x: np.ndarray, speed: np.ndarray, h: float, hp: float
                 ) -> tuple[np.ndarray, np.ndarray]:
        """(d rail_z / d F, d rail_vz / d F), each (n, n) with [i, j] = d output_i / d F_j
        (m/N, m/(s N)), for the step of length h (after one of length hp; 0 after statics)
        that ended with the contacts at ``x`` (m), moving at ``speed`` over it (m/s) (a
        ``TrackState``'s x and speed)."""
        geo = self.track.geometry(np.asarray(x, dtype=float))
        wk, wk_rate = self.track.gains(float(h), float(hp))
        modal = modal_jacobian_numpy(geo.rows, geo.rows_dx, wk, wk_rate)
        return assemble_compliance(modal, geo.flex, geo.flex_da, geo.flex_db,
                                   np.asarray(speed, dtype=float), float(h), float(hp))
