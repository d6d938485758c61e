"""numba kernels of the vehicle's RK4 step (standalone: numpy and numba only).

Loaded through :func:`railcosim_fmus.common.jit.load_kernels`. ``vehicle_step`` and
``vehicle_step_tangent`` are the whole step of :class:`railcosim_fmus.vehicle.stepper.StepPlan`
(its pure-Python fallback is their reference, bit for bit); ``rk4_hertz`` the RK4 substeps
alone, as :func:`railcosim_fmus.vehicle.model.reference_step` runs them. The numpy loop of
``reference_step`` is the reference of all of them (round-off: the matrix products sum in
another order).
"""

import numba
import numpy as np

# ------------------------------------------------------------------ whole step (StepPlan)
# The model's arrays come first in every kernel below: mass, stiffness, damping,
# constant_force, wheel_index (int64), hertz (one constant per wheel).


@numba.njit(cache=True, nogil=True)
def _stage(mass, stiffness, damping, constant_force, wheel_index, hertz, q, v, rail, drops,
           stage, out):
    """q'' at one RK4 stage into ``out``: rail under the wheels ``rail``, tread drop row
    ``stage`` of ``drops`` (no drop when ``drops`` has no rows); per-wheel Hertz constants."""
    ndof = q.size
    for r in range(ndof):
        acc = 0.0
        for c in range(ndof):
            acc += stiffness[r, c] * q[c]
        dmp = 0.0
        for c in range(ndof):
            dmp += damping[r, c] * v[c]
        out[r] = constant_force[r] - acc - dmp
    with_drops = drops.shape[0] > 0
    for i in range(wheel_index.size):
        j = wheel_index[i]
        compression = q[j] - rail[i]
        if with_drops:
            compression = compression - drops[stage, i]
        if compression > 0.0:
            out[j] -= hertz[i] * compression ** 1.5
    for r in range(ndof):
        out[r] = out[r] / mass[r]


@numba.njit(cache=True, nogil=True)
def _tangent_stage(mass, stiffness, damping, wheel_index, hertz, q, dq, dv, rail, drops, stage,
                   s, step_size, dout):
    """Sensitivity of q'' at one stage (tangent-linear of ``_stage``) into ``dout`` (ndof, 2n):
    columns d/d z1_j, then d/d vz1_j of the end-of-step rail inputs, with the Hertz tangent at
    the stage and d rail(s) / d z1 = 3 s^2 - 2 s^3, d rail(s) / d vz1 = H (s^3 - s^2)."""
    ndof = q.size
    n = wheel_index.size
    columns = 2 * n
    for r in range(ndof):
        for col in range(columns):
            acc = 0.0
            for c in range(ndof):
                acc += stiffness[r, c] * dq[c, col]
            dmp = 0.0
            for c in range(ndof):
                dmp += damping[r, c] * dv[c, col]
            dout[r, col] = -acc - dmp
    with_drops = drops.shape[0] > 0
    by_z = 3.0 * s * s - 2.0 * s ** 3
    by_vz = step_size * (s ** 3 - s * s)
    for i in range(n):
        j = wheel_index[i]
        compression = q[j] - rail[i]
        if with_drops:
            compression = compression - drops[stage, i]
        tangent = 1.5 * hertz[i] * np.sqrt(compression) if compression > 0.0 else 0.0
        for col in range(columns):
            sensitivity = dq[j, col]
            if col == i:
                sensitivity -= by_z
            elif col == n + i:
                sensitivity -= by_vz
            dout[j, col] -= tangent * sensitivity
    for r in range(ndof):
        for col in range(columns):
            dout[r, col] = dout[r, col] / mass[r]


@numba.njit(cache=True, nogil=True)
def _stage_rails(z0, vz0, z1, vz1, step_size, substeps):
    """Rail under each wheel at the 2 substeps + 1 stage times (start, middle, end of each
    substep; the last exactly ``z1``) of the cubic Hermite rail, (2 substeps + 1, n)."""
    n = z0.size
    rails = np.empty((2 * substeps + 1, n))
    for i in range(n):
        d0 = vz0[i] * step_size
        d1 = vz1[i] * step_size
        c2 = 3.0 * (z1[i] - z0[i]) - 2.0 * d0 - d1
        c3 = 2.0 * (z0[i] - z1[i]) + d0 + d1
        rails[0, i] = z0[i]
        for k in range(substeps):
            s = (k + 0.5) / substeps
            rails[2 * k + 1, i] = z0[i] + s * (d0 + s * (c2 + s * c3))
            if k + 1 == substeps:
                rails[2 * k + 2, i] = z1[i]
            else:
                s = (k + 1) / substeps
                rails[2 * k + 2, i] = z0[i] + s * (d0 + s * (c2 + s * c3))
    return rails


@numba.njit(cache=True, nogil=True)
def _rk4(mass, stiffness, damping, constant_force, wheel_index, hertz, rails, drops, q, v,
         substeps, step_size, dq, dv):
    """The RK4 substeps of ``rk4_hertz`` on ``q``, ``v`` in place (stage times and sums as
    there), and, if ``dq`` has columns, the tangent-linear RK4 of the sensitivities ``dq``,
    ``dv`` (ndof, 2n) in place alongside."""
    ndof = q.size
    columns = dq.shape[1]
    h = step_size / substeps
    sixth = h / 6.0
    qs = np.empty((4, ndof))  # stage positions, velocities and accelerations
    vs = np.empty((4, ndof))
    accs = np.empty((4, ndof))
    dqs = np.empty((4, ndof, columns))
    dvs = np.empty((4, ndof, columns))
    daccs = np.empty((4, ndof, columns))
    for k in range(substeps):
        for st in range(4):
            row = 2 * k + (st + 1) // 2  # stage times: start, middle, middle, end
            if st == 0:
                factor = 0.0
                s = k / substeps
            elif st < 3:
                factor = 0.5 * h
                s = (k + 0.5) / substeps
            else:
                factor = h
                s = 1.0 if k + 1 == substeps else (k + 1) / substeps
            for r in range(ndof):
                if st == 0:
                    qs[0, r] = q[r]
                    vs[0, r] = v[r]
                else:
                    qs[st, r] = q[r] + factor * vs[st - 1, r]
                    vs[st, r] = v[r] + factor * accs[st - 1, r]
                for col in range(columns):
                    if st == 0:
                        dqs[0, r, col] = dq[r, col]
                        dvs[0, r, col] = dv[r, col]
                    else:
                        dqs[st, r, col] = dq[r, col] + factor * dvs[st - 1, r, col]
                        dvs[st, r, col] = dv[r, col] + factor * daccs[st - 1, r, col]
            _stage(mass, stiffness, damping, constant_force, wheel_index, hertz, qs[st], vs[st],
                   rails[row], drops, row, accs[st])
            if columns:
                _tangent_stage(mass, stiffness, damping, wheel_index, hertz, qs[st], dqs[st],
                               dvs[st], rails[row], drops, row, s, step_size, daccs[st])
        for r in range(ndof):
            q[r] = q[r] + sixth * (vs[0, r] + 2.0 * vs[1, r] + 2.0 * vs[2, r] + vs[3, r])
            v[r] = v[r] + sixth * (accs[0, r] + 2.0 * accs[1, r] + 2.0 * accs[2, r]
                                   + accs[3, r])
            for col in range(columns):
                dq[r, col] = dq[r, col] + sixth * (
                    dvs[0, r, col] + 2.0 * dvs[1, r, col] + 2.0 * dvs[2, r, col]
                    + dvs[3, r, col])
                dv[r, col] = dv[r, col] + sixth * (
                    daccs[0, r, col] + 2.0 * daccs[1, r, col] + 2.0 * daccs[2, r, col]
                    + daccs[3, r, col])


@numba.njit(cache=True, nogil=True)
def vehicle_step(mass, stiffness, damping, constant_force, wheel_index, hertz, z0, vz0, z1,
                 vz1, drops, q0, v0, substeps, step_size):
    """One whole communication step: the RK4 substeps of ``rk4_hertz`` (per-wheel Hertz
    constants, optional tread drops per stage) and the outputs at the end with the rail at
    ``z1``. Returns [q, q', F, delta, q'', status]: status 0, or 1 (non-finite rail inputs,
    nothing computed) or 2 (non-finite state at the end)."""
    n = z0.size
    ndof = q0.size
    result = np.zeros(3 * ndof + 2 * n + 1)
    for i in range(n):
        if not (np.isfinite(z0[i]) and np.isfinite(vz0[i]) and np.isfinite(z1[i])
                and np.isfinite(vz1[i])):
            result[-1] = 1.0
            return result
    rails = _stage_rails(z0, vz0, z1, vz1, step_size, substeps)
    q = q0.copy()
    v = v0.copy()
    no_columns = np.empty((ndof, 0))
    _rk4(mass, stiffness, damping, constant_force, wheel_index, hertz, rails, drops, q, v,
         substeps, step_size, no_columns, no_columns)
    for r in range(ndof):
        if not (np.isfinite(q[r]) and np.isfinite(v[r])):
            result[-1] = 2.0
            return result
        result[r] = q[r]
        result[ndof + r] = v[r]
    last = 2 * substeps
    for i in range(n):
        compression = q[wheel_index[i]] - z1[i]
        if drops.shape[0] > 0:
            compression = compression - drops[last, i]
        result[2 * ndof + i] = hertz[i] * compression ** 1.5 if compression > 0.0 else 0.0
        result[2 * ndof + n + i] = compression
    _stage(mass, stiffness, damping, constant_force, wheel_index, hertz, q, v, z1, drops,
           last, result[2 * ndof + 2 * n:3 * ndof + 2 * n])
    return result


@numba.njit(cache=True, nogil=True)
def vehicle_step_tangent(mass, stiffness, damping, constant_force, wheel_index, hertz, z0, vz0,
                         z1, vz1, drops, q0, v0, substeps, step_size):
    """d F / d (z1, vz1) at the end of ``vehicle_step`` with the same arguments, (n, 2n): the
    tangent-linear RK4 along the step (railcosim_fmus.vehicle.jacobian.step_jacobian)."""
    n = z0.size
    ndof = q0.size
    rails = _stage_rails(z0, vz0, z1, vz1, step_size, substeps)
    q = q0.copy()
    v = v0.copy()
    dq = np.zeros((ndof, 2 * n))
    dv = np.zeros((ndof, 2 * n))
    _rk4(mass, stiffness, damping, constant_force, wheel_index, hertz, rails, drops, q, v,
         substeps, step_size, dq, dv)
    result = np.zeros((n, 2 * n))
    last = 2 * substeps
    for i in range(n):
        j = wheel_index[i]
        compression = q[j] - z1[i]
        if drops.shape[0] > 0:
            compression = compression - drops[last, i]
        tangent = 1.5 * hertz[i] * np.sqrt(compression) if compression > 0.0 else 0.0
        for col in range(2 * n):
            result[i, col] = tangent * (dq[j, col] - (1.0 if col == i else 0.0))
    return result


@numba.njit(cache=True, nogil=True)
def rk4_hertz(mass, stiffness, damping, constant_force, wheel_index, hertz_constant, c0, c1,
              c2, c3, end_z, q0, v0, substeps, step_size):
    """Fixed-substep classical RK4 of M q'' = f - K q - C q' - H^T F(H q - rail(t)) with the
    Hertz law and the rail on the cubic c0 + c1 s + c2 s^2 + c3 s^3 (s = fraction of the
    step), ending exactly at ``end_z``. Returns (q, q') at the end (the substeps of
    ``vehicle_step``, one constant for all wheels)."""
    n = c0.size
    rails = np.empty((2 * substeps + 1, n))
    for i in range(n):
        rails[0, i] = c0[i]
        for k in range(substeps):
            s = (k + 0.5) / substeps
            rails[2 * k + 1, i] = c0[i] + s * (c1[i] + s * (c2[i] + s * c3[i]))
            if k + 1 == substeps:
                rails[2 * k + 2, i] = end_z[i]
            else:
                s = (k + 1) / substeps
                rails[2 * k + 2, i] = c0[i] + s * (c1[i] + s * (c2[i] + s * c3[i]))
    q = q0.copy()
    v = v0.copy()
    no_columns = np.empty((q.size, 0))
    _rk4(mass, stiffness, damping, constant_force, wheel_index, np.full(n, hertz_constant),
         rails, np.empty((0, n)), q, v, substeps, step_size, no_columns, no_columns)
    return q, v
