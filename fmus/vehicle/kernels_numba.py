"""numba kernel of the vehicle's RK4 step (standalone: numpy and numba only).

Loaded through :func:`railcosim_fmus.common.jit.load_kernels`; the numpy loop of
:func:`railcosim_fmus.vehicle.model.step` is the reference it is tested against.
"""

import numba
import numpy as np


@numba.njit(cache=True, nogil=True, inline="always")
def _accelerations(mass, stiffness, damping, constant_force, wheel_index, hertz_constant, q, v,
                   rail, out):
    ndof = q.size
    for r in range(ndof):
        acc = 0.0
        for c in range(ndof):
            acc += stiffness[r, c] * q[c]
        dmp = 0.0
        for c in range(ndof):
            dmp += damping[r, c] * v[c]
        out[r] = constant_force[r] - acc - dmp
    for i in range(wheel_index.size):
        j = wheel_index[i]
        compression = q[j] - rail[i]
        if compression > 0.0:
            out[j] -= hertz_constant * compression ** 1.5
    for r in range(ndof):
        out[r] = out[r] / mass[r]


@numba.njit(cache=True, nogil=True)
def rk4_hertz(mass, stiffness, damping, constant_force, wheel_index, hertz_constant, c0, c1,
              c2, c3, end_z, q0, v0, substeps, step_size):
    """Fixed-substep classical RK4 of M q'' = f - K q - C q' - H^T F(H q - rail(t)) with the
    Hertz law and the rail on the cubic c0 + c1 s + c2 s^2 + c3 s^3 (s = fraction of the
    step), ending exactly at ``end_z``. Returns (q, q') at the end."""
    n = c0.size
    ndof = q0.size
    h = step_size / substeps
    q = q0.copy()
    v = v0.copy()
    a1 = np.empty(ndof)
    a2 = np.empty(ndof)
    a3 = np.empty(ndof)
    a4 = np.empty(ndof)
    q2 = np.empty(ndof)
    v2 = np.empty(ndof)
    q3 = np.empty(ndof)
    v3 = np.empty(ndof)
    q4 = np.empty(ndof)
    v4 = np.empty(ndof)
    rail_start = np.empty(n)
    rail_mid = np.empty(n)
    rail_end = np.empty(n)
    for i in range(n):
        rail_end[i] = c0[i]
    half = 0.5 * h
    sixth = h / 6.0
    for k in range(substeps):
        s_mid = (k + 0.5) / substeps
        s_end = (k + 1) / substeps
        for i in range(n):
            rail_start[i] = rail_end[i]
            rail_mid[i] = c0[i] + s_mid * (c1[i] + s_mid * (c2[i] + s_mid * c3[i]))
            if k + 1 == substeps:
                rail_end[i] = end_z[i]
            else:
                rail_end[i] = c0[i] + s_end * (c1[i] + s_end * (c2[i] + s_end * c3[i]))
        _accelerations(mass, stiffness, damping, constant_force, wheel_index, hertz_constant,
                       q, v, rail_start, a1)
        for r in range(ndof):
            q2[r] = q[r] + half * v[r]
            v2[r] = v[r] + half * a1[r]
        _accelerations(mass, stiffness, damping, constant_force, wheel_index, hertz_constant,
                       q2, v2, rail_mid, a2)
        for r in range(ndof):
            q3[r] = q[r] + half * v2[r]
            v3[r] = v[r] + half * a2[r]
        _accelerations(mass, stiffness, damping, constant_force, wheel_index, hertz_constant,
                       q3, v3, rail_mid, a3)
        for r in range(ndof):
            q4[r] = q[r] + h * v3[r]
            v4[r] = v[r] + h * a3[r]
        _accelerations(mass, stiffness, damping, constant_force, wheel_index, hertz_constant,
                       q4, v4, rail_end, a4)
        for r in range(ndof):
            q[r] = q[r] + sixth * (v[r] + 2.0 * v2[r] + 2.0 * v3[r] + v4[r])
            v[r] = v[r] + sixth * (a1[r] + 2.0 * a2[r] + 2.0 * a3[r] + a4[r])
    return q, v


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
def _stage_rails(z0, vz0, z1, vz1, step_size, substeps, rails):
    """Rail under each wheel at the 2 substeps + 1 stage times (start, middle, end of each
    substep; the last exactly ``z1``) of the cubic Hermite rail, into ``rails``."""
    n = z0.size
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
    rails = np.empty((2 * substeps + 1, n))
    _stage_rails(z0, vz0, z1, vz1, step_size, substeps, rails)
    h = step_size / substeps
    half = 0.5 * h
    sixth = h / 6.0
    q = q0.copy()
    v = v0.copy()
    a1 = np.empty(ndof)
    a2 = np.empty(ndof)
    a3 = np.empty(ndof)
    a4 = np.empty(ndof)
    q2 = np.empty(ndof)
    v2 = np.empty(ndof)
    q3 = np.empty(ndof)
    v3 = np.empty(ndof)
    q4 = np.empty(ndof)
    v4 = np.empty(ndof)
    for k in range(substeps):
        _stage(mass, stiffness, damping, constant_force, wheel_index, hertz, q, v,
               rails[2 * k], drops, 2 * k, a1)
        for r in range(ndof):
            q2[r] = q[r] + half * v[r]
            v2[r] = v[r] + half * a1[r]
        _stage(mass, stiffness, damping, constant_force, wheel_index, hertz, q2, v2,
               rails[2 * k + 1], drops, 2 * k + 1, a2)
        for r in range(ndof):
            q3[r] = q[r] + half * v2[r]
            v3[r] = v[r] + half * a2[r]
        _stage(mass, stiffness, damping, constant_force, wheel_index, hertz, q3, v3,
               rails[2 * k + 1], drops, 2 * k + 1, a3)
        for r in range(ndof):
            q4[r] = q[r] + h * v3[r]
            v4[r] = v[r] + h * a3[r]
        _stage(mass, stiffness, damping, constant_force, wheel_index, hertz, q4, v4,
               rails[2 * k + 2], drops, 2 * k + 2, a4)
        for r in range(ndof):
            q[r] = q[r] + sixth * (v[r] + 2.0 * v2[r] + 2.0 * v3[r] + v4[r])
            v[r] = v[r] + sixth * (a1[r] + 2.0 * a2[r] + 2.0 * a3[r] + a4[r])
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
           last, a1)
    for r in range(ndof):
        result[2 * ndof + 2 * n + r] = a1[r]
    return result


@numba.njit(cache=True, nogil=True)
def _tangent_stage(mass, stiffness, damping, wheel_index, hertz, q, dq, dv, rail, drops, stage,
                   s, step_size, dout):
    """Sensitivity of q'' at one stage (tangent-linear of ``_stage``) into ``dout`` (ndof, 2n):
    columns d/d z1_j, then d/d vz1_j of the end-of-step rail inputs."""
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
def vehicle_step_tangent(mass, stiffness, damping, constant_force, wheel_index, hertz, z0, vz0,
                         z1, vz1, drops, q0, v0, substeps, step_size):
    """d F / d (z1, vz1) at the end of ``vehicle_step`` with the same arguments, (n, 2n): the
    tangent-linear RK4 along the step (railcosim_fmus.vehicle.jacobian.step_jacobian)."""
    n = z0.size
    ndof = q0.size
    columns = 2 * n
    rails = np.empty((2 * substeps + 1, n))
    _stage_rails(z0, vz0, z1, vz1, step_size, substeps, rails)
    h = step_size / substeps
    half = 0.5 * h
    sixth = h / 6.0
    q = q0.copy()
    v = v0.copy()
    dq = np.zeros((ndof, columns))
    dv = np.zeros((ndof, columns))
    a1 = np.empty(ndof)
    a2 = np.empty(ndof)
    a3 = np.empty(ndof)
    a4 = np.empty(ndof)
    q2 = np.empty(ndof)
    v2 = np.empty(ndof)
    q3 = np.empty(ndof)
    v3 = np.empty(ndof)
    q4 = np.empty(ndof)
    v4 = np.empty(ndof)
    da1 = np.empty((ndof, columns))
    da2 = np.empty((ndof, columns))
    da3 = np.empty((ndof, columns))
    da4 = np.empty((ndof, columns))
    dq2 = np.empty((ndof, columns))
    dv2 = np.empty((ndof, columns))
    dq3 = np.empty((ndof, columns))
    dv3 = np.empty((ndof, columns))
    dq4 = np.empty((ndof, columns))
    dv4 = np.empty((ndof, columns))
    for k in range(substeps):
        s0 = k / substeps
        sm = (k + 0.5) / substeps
        s1 = 1.0 if k + 1 == substeps else (k + 1) / substeps
        _stage(mass, stiffness, damping, constant_force, wheel_index, hertz, q, v,
               rails[2 * k], drops, 2 * k, a1)
        _tangent_stage(mass, stiffness, damping, wheel_index, hertz, q, dq, dv, rails[2 * k],
                       drops, 2 * k, s0, step_size, da1)
        for r in range(ndof):
            q2[r] = q[r] + half * v[r]
            v2[r] = v[r] + half * a1[r]
            for col in range(columns):
                dq2[r, col] = dq[r, col] + half * dv[r, col]
                dv2[r, col] = dv[r, col] + half * da1[r, col]
        _stage(mass, stiffness, damping, constant_force, wheel_index, hertz, q2, v2,
               rails[2 * k + 1], drops, 2 * k + 1, a2)
        _tangent_stage(mass, stiffness, damping, wheel_index, hertz, q2, dq2, dv2,
                       rails[2 * k + 1], drops, 2 * k + 1, sm, step_size, da2)
        for r in range(ndof):
            q3[r] = q[r] + half * v2[r]
            v3[r] = v[r] + half * a2[r]
            for col in range(columns):
                dq3[r, col] = dq[r, col] + half * dv2[r, col]
                dv3[r, col] = dv[r, col] + half * da2[r, col]
        _stage(mass, stiffness, damping, constant_force, wheel_index, hertz, q3, v3,
               rails[2 * k + 1], drops, 2 * k + 1, a3)
        _tangent_stage(mass, stiffness, damping, wheel_index, hertz, q3, dq3, dv3,
                       rails[2 * k + 1], drops, 2 * k + 1, sm, step_size, da3)
        for r in range(ndof):
            q4[r] = q[r] + h * v3[r]
            v4[r] = v[r] + h * a3[r]
            for col in range(columns):
                dq4[r, col] = dq[r, col] + h * dv3[r, col]
                dv4[r, col] = dv[r, col] + h * da3[r, col]
        _stage(mass, stiffness, damping, constant_force, wheel_index, hertz, q4, v4,
               rails[2 * k + 2], drops, 2 * k + 2, a4)
        _tangent_stage(mass, stiffness, damping, wheel_index, hertz, q4, dq4, dv4,
                       rails[2 * k + 2], drops, 2 * k + 2, s1, step_size, da4)
        for r in range(ndof):
            q[r] = q[r] + sixth * (v[r] + 2.0 * v2[r] + 2.0 * v3[r] + v4[r])
            v[r] = v[r] + sixth * (a1[r] + 2.0 * a2[r] + 2.0 * a3[r] + a4[r])
            for col in range(columns):
                dq[r, col] = dq[r, col] + sixth * (
                    dv[r, col] + 2.0 * dv2[r, col] + 2.0 * dv3[r, col] + dv4[r, col])
                dv[r, col] = dv[r, col] + sixth * (
                    da1[r, col] + 2.0 * da2[r, col] + 2.0 * da3[r, col] + da4[r, col])
    result = np.zeros((n, columns))
    last = 2 * substeps
    for i in range(n):
        j = wheel_index[i]
        compression = q[j] - z1[i]
        if drops.shape[0] > 0:
            compression = compression - drops[last, i]
        tangent = 1.5 * hertz[i] * np.sqrt(compression) if compression > 0.0 else 0.0
        for col in range(columns):
            sensitivity = dq[j, col] - (1.0 if col == i else 0.0)
            result[i, col] = tangent * sensitivity
    return result
