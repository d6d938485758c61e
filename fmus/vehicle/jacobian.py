"""Step Jacobian of the vehicle: d force / d rail_z and d force / d rail_vz over one step.

The vehicle FMU steps Eq. 1 with fixed-substep RK4 while the rail under each wheel follows
the cubic Hermite curve from its values at the start of the step (kept in the state) to the
end-of-step inputs z1, v1 (:mod:`railcosim_fmus.vehicle.model`):

    r(s) = z0 + s H v0 + s^2 (3 (z1 - z0) - 2 H v0 - H v1) + s^3 (2 (z0 - z1) + H v0 + H v1),

so d r(s) / d z1 = 3 s^2 - 2 s^3 and d r(s) / d v1 = H (s^3 - s^2) (s the fraction of the
step). The contact force at the end is F = F_H(wheel_z - z1 - drop) with the Hertz tangent
k = dF_H/d(delta), hence

    d F_i / d z1_j = k_i (d wheel_z_i / d z1_j - delta_ij),
    d F_i / d v1_j = k_i d wheel_z_i / d v1_j.

The wheel displacement's sensitivities come from the tangent-linear RK4: the same substeps
and stage times as the step, each stage's acceleration differentiated with the Hertz tangent
at that stage (d a = M^-1 (-K d q - C d q' - H^T k (d wheel_z - d r))). The result is the
exact derivative of the discrete step map, to round-off (tested against central differences
of real steps). The positions contact[i].x do not depend on any input. Pure numpy; no FMI.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import cast

import numpy as np

from .contact import contact_compression
from .model import RailMotion, VehicleModel, VehicleState, substep_count

__all__ = ["step_jacobian", "StepJacobianRecord"]


def _rail_sensitivity(s: float, n: int, step_size: float) -> np.ndarray:
    """(n, 2n) d r(s) / d (z1, v1) of the Hermite rail at fraction s of the step."""
    sens = np.zeros((n, 2 * n))
    diagonal = np.arange(n)
    sens[diagonal, diagonal] = 3.0 * s * s - 2.0 * s**3
    sens[diagonal, n + diagonal] = step_size * (s**3 - s * s)
    return sens


def step_jacobian(model: VehicleModel, state: VehicleState, rail: RailMotion, step_size: float,
                  wheel_profile: Callable[[float], np.ndarray] | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(d F / d rail_z, d F / d rail_vz) at the end of the step from ``state`` with the rail
    moving as ``rail`` (its end values are the inputs), each (n, n) with [i, j] =
    d F_i / d input_j (N/m, N s/m); ``wheel_profile`` as in ``model.step``."""
    n = model.wheelset_count
    wheel = model.wheel_index
    law = model.contact_law
    mass = np.asarray(model.mass)
    stiffness, damping = np.asarray(model.stiffness), np.asarray(model.damping)
    substeps = substep_count(model, step_size)
    h = step_size / substeps
    z0, d0 = np.asarray(rail.start_z, float), np.asarray(rail.start_vz, float) * step_size
    z1, d1 = np.asarray(rail.end_z, float), np.asarray(rail.end_vz, float) * step_size
    coefficients = (z0, d0, 3.0 * (z1 - z0) - 2.0 * d0 - d1, 2.0 * (z0 - z1) + d0 + d1)

    def rail_at(s: float) -> np.ndarray:
        if s == 1.0:
            return z1
        c0, c1, c2, c3 = coefficients
        return c0 + s * (c1 + s * (c2 + s * c3))

    def derivative(q, v, dq, dv, s, drop):
        """Acceleration and its sensitivity at one stage."""
        rail_z = rail_at(s)
        compression = contact_compression(q[wheel], rail_z, wheel_profile=drop)
        force = law.force(compression)
        tangent = np.asarray(law.tangent(compression), dtype=float)
        generalised = np.asarray(model.constant_force) - stiffness @ q - damping @ v
        generalised[wheel] -= force
        d_generalised = -stiffness @ dq - damping @ dv
        d_generalised[wheel] -= tangent[:, None] * (dq[wheel] - _rail_sensitivity(
            s, n, step_size))
        return generalised / mass, d_generalised / mass[:, None]

    q = np.array(state.positions, dtype=float)
    v = np.array(state.velocities, dtype=float)
    dq = np.zeros((q.size, 2 * n))
    dv = np.zeros((q.size, 2 * n))
    for k in range(substeps):
        s0, sm, s1 = k / substeps, (k + 0.5) / substeps, (k + 1) / substeps
        if k + 1 == substeps:
            s1 = 1.0
        if wheel_profile is None:
            drops: tuple[np.ndarray | None, ...] = (None, None, None)
        else:
            drops = tuple(wheel_profile((k + f) / substeps) for f in (0.0, 0.5, 1.0))
        a1, da1 = derivative(q, v, dq, dv, s0, drops[0])
        q2, v2 = q + 0.5 * h * v, v + 0.5 * h * a1
        dq2, dv2 = dq + 0.5 * h * dv, dv + 0.5 * h * da1
        a2, da2 = derivative(q2, v2, dq2, dv2, sm, drops[1])
        q3, v3 = q + 0.5 * h * v2, v + 0.5 * h * a2
        dq3, dv3 = dq + 0.5 * h * dv2, dv + 0.5 * h * da2
        a3, da3 = derivative(q3, v3, dq3, dv3, sm, drops[1])
        q4, v4 = q + h * v3, v + h * a3
        dq4, dv4 = dq + h * dv3, dv + h * da3
        a4, da4 = derivative(q4, v4, dq4, dv4, s1, drops[2])
        q = q + (h / 6.0) * (v + 2.0 * v2 + 2.0 * v3 + v4)
        v = v + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        dq = dq + (h / 6.0) * (dv + 2.0 * dv2 + 2.0 * dv3 + dv4)
        dv = dv + (h / 6.0) * (da1 + 2.0 * da2 + 2.0 * da3 + da4)
    drop_end = None if wheel_profile is None else wheel_profile(1.0)
    compression = contact_compression(q[wheel], z1, wheel_profile=drop_end)
    tangent = np.asarray(law.tangent(compression), dtype=float)
    d_force = tangent[:, None] * (dq[wheel] - _rail_sensitivity(1.0, n, step_size))
    return d_force[:, :n], d_force[:, n:]


class StepJacobianRecord:
    """The last completed step of a vehicle FMU and its Jacobian, computed when first asked
    for (the FMU core records each step; the master reads the Jacobian once per step)."""

    def __init__(self, n: int) -> None:
        self._n = n
        self._step: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None
        self._matrices: tuple[np.ndarray, np.ndarray] | None = None
        self._values: list[float] | None = None

    def record(self, model: VehicleModel, state: VehicleState, rail: RailMotion,
               step_size: float, wheel_profile: Callable[[float], np.ndarray] | None) -> None:
        """Keep copies of a step's data (the caller's arrays may change afterwards)."""
        state = VehicleState(np.array(state.positions, dtype=float),
                             np.array(state.velocities, dtype=float))
        rail = RailMotion(*(np.array(getattr(rail, name), dtype=float)
                            for name in ("start_z", "start_vz", "end_z", "end_vz")))
        self.record_lazy(lambda: step_jacobian(model, state, rail, step_size, wheel_profile))

    def record_lazy(self, compute: Callable[[], tuple[np.ndarray, np.ndarray]]) -> None:
        """Record a step by the function that computes its matrices (called when first
        asked for; it must only read data nobody changes afterwards)."""
        self._step = compute
        self._matrices = None
        self._values = None

    def snapshot(self) -> object:
        """For the FMU state: the recorded step (never modified, so shared)."""
        return (self._step, self._matrices, self._values)

    def restore(self, snapshot: object) -> None:
        if snapshot is None:  # a snapshot from before the record existed
            self._step, self._matrices, self._values = None, None, None
            return
        self._step, self._matrices, self._values = cast(
            "tuple[Callable[[], tuple[np.ndarray, np.ndarray]] | None, "
            "tuple[np.ndarray, np.ndarray] | None, list[float] | None]", snapshot)

    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(d F / d rail_z, d F / d rail_vz) of the last step (zeros before the first)."""
        if self._matrices is None:
            if self._step is None:
                zeros = np.zeros((self._n, self._n))
                return zeros, zeros
            self._matrices = self._step()
        return self._matrices

    def values(self) -> list[float]:
        """The two matrices as one list of Python floats, row by row, d/d rail_z first (the
        getters' cache)."""
        if self._values is None:
            d_z, d_vz = self.matrices()
            # (the arrays' own ravel: np.ravel's Python wrapper costs as much again)
            self._values = d_z.ravel().tolist() + d_vz.ravel().tolist()
        return self._values
