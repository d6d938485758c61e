"""numba kernels of the track's step (standalone: numpy and numba only).

Loaded through :func:`railcosim_fmus.common.jit.load_kernels` (a stable copy, so numba's
on-disk cache works from an extracted FMU); the numpy code of
:mod:`railcosim_fmus.track_ground.kernels` is the reference they are tested against.
"""

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def modal_step(E, c0, c1, c2, q0, g0, g_prev, rows, rows_dx, weight, lam, force, h, hp, wk,
               wk_rate, jacobian):
    """One fused pass over the modes: end load g = F @ rows, the exact update of q for the
    quadratic load, the end load rate, dq/dt, and the three contractions the rail outputs need
    (rows @ (w q), rows @ (w dq/dt), rows_dx @ (w q)), real parts; with ``jacobian``, in the
    same pass, their derivatives with respect to the end forces: Re(rows wk rows^T),
    Re(rows wk_rate rows^T), Re(rows_dx wk rows^T), (P, P) with [i, j] = d / d F_j (zeros
    without)."""
    m = q0.size
    p = force.size
    q = np.empty(m, dtype=np.complex128)
    g = np.empty(m, dtype=np.complex128)
    rate = np.empty(m, dtype=np.complex128)
    qdot = np.empty(m, dtype=np.complex128)
    z = np.zeros(p)
    vz = np.zeros(p)
    dz = np.zeros(p)
    jz = np.zeros((p, p))
    jvz = np.zeros((p, p))
    jdz = np.zeros((p, p))
    curved = hp > 0.0
    hh = h + hp
    for n in range(m):
        gn = 0j
        for i in range(p):
            gn += force[i] * rows[i, n]
        # complex / real written per component: the numbers of numpy's complex division by
        # a real (Smith's algorithm for a zero imaginary part), without its cost
        d = gn - g0[n]
        slope = complex(d.real / h, d.imag / h)
        if curved:
            d = g0[n] - g_prev[n]
            d = slope - complex(d.real / hp, d.imag / hp)
            curvature = complex(d.real / hh, d.imag / hh)
        else:
            curvature = 0j
        qn = E[n] * q0[n] + c0[n] * g0[n] + c1[n] * gn + c2[n] * curvature
        qd = lam[n] * qn + gn
        q[n] = qn
        g[n] = gn
        rate[n] = slope + curvature * h
        qdot[n] = qd
        wq = weight[n] * qn
        wqd = weight[n] * qd
        for i in range(p):
            r = rows[i, n]
            rd = rows_dx[i, n]
            z[i] += r.real * wq.real - r.imag * wq.imag
            vz[i] += r.real * wqd.real - r.imag * wqd.imag
            dz[i] += rd.real * wq.real - rd.imag * wq.imag
        if jacobian:
            for j in range(p):
                a = wk[n] * rows[j, n]
                b = wk_rate[n] * rows[j, n]
                for i in range(p):
                    r = rows[i, n]
                    rd = rows_dx[i, n]
                    jz[i, j] += r.real * a.real - r.imag * a.imag
                    jvz[i, j] += r.real * b.real - r.imag * b.imag
                    jdz[i, j] += rd.real * a.real - rd.imag * a.imag
    return q, g, rate, qdot, z, vz, dz, jz, jvz, jdz


@numba.njit(cache=True, nogil=True)
def contact_geometry(rail_x, rail_phi, shapes, residual, probe_residual, x):
    """What depends on the contact positions x alone (``dynamics.MovingLoadTrack._geometry``):
    element, Timoshenko shape functions n, dn (P, 4) (the expressions of
    ``rail._locate_few``), the modal rows of w and dw/dx from ``shapes`` (the complex rail
    shapes as interleaved floats, (2 n_nodes, 2 m)), the residual flexibility between the
    contacts and its derivatives dG/dx_i, dG/dx_j, and the residual flexibility from the
    probe points (rows of ``probe_residual``) to the contacts and its x-derivative. The
    positions must lie on the rail (checked by the caller)."""
    p = x.size
    width = shapes.shape[1]
    element = np.empty(p, dtype=np.int64)
    n = np.empty((p, 4))
    dn = np.empty((p, 4))
    last = rail_x.size - 2
    for i in range(p):
        e = np.searchsorted(rail_x, x[i], side="right") - 1
        e = min(max(e, 0), last)
        element[i] = e
        left = rail_x[e]
        right = rail_x[e + 1]
        xi = (x[i] - left) / (right - left)
        length = right - left
        phi = rail_phi[e]
        s = 1.0 / (1.0 + phi)
        x2 = xi * xi
        x3 = xi * xi * xi
        n[i, 0] = s * (2 * x3 - 3 * x2 - phi * xi + 1 + phi)
        n[i, 1] = s * length * (x3 - (2 + phi / 2) * x2 + (1 + phi / 2) * xi)
        n[i, 2] = s * (-2 * x3 + 3 * x2 + phi * xi)
        n[i, 3] = s * length * (x3 - (1 - phi / 2) * x2 - (phi / 2) * xi)
        dn[i, 0] = s * (6 * x2 - 6 * xi - phi) / length
        dn[i, 1] = s * (3 * x2 - (4 + phi) * xi + (1 + phi / 2))
        dn[i, 2] = s * (-6 * x2 + 6 * xi + phi) / length
        dn[i, 3] = s * (3 * x2 - (2 - phi) * xi - phi / 2)
    rows = np.empty((p, width))
    rows_dx = np.empty((p, width))
    for i in range(p):
        first = 2 * element[i]
        n0, n1, n2, n3 = n[i, 0], n[i, 1], n[i, 2], n[i, 3]
        d0, d1, d2, d3 = dn[i, 0], dn[i, 1], dn[i, 2], dn[i, 3]
        for c in range(width):
            s0 = shapes[first, c]
            s1 = shapes[first + 1, c]
            s2 = shapes[first + 2, c]
            s3 = shapes[first + 3, c]
            rows[i, c] = n0 * s0 + n1 * s1 + n2 * s2 + n3 * s3
            rows_dx[i, c] = d0 * s0 + d1 * s1 + d2 * s2 + d3 * s3
    flex = np.zeros((p, p))
    flex_da = np.zeros((p, p))
    flex_db = np.zeros((p, p))
    for i in range(p):
        for j in range(p):
            for d in range(4):
                for e in range(4):
                    r = residual[2 * element[i] + d, 2 * element[j] + e]
                    flex[i, j] += n[i, d] * r * n[j, e]
                    flex_da[i, j] += dn[i, d] * r * n[j, e]
                    flex_db[i, j] += n[i, d] * r * dn[j, e]
    k = probe_residual.shape[0]
    probe = np.zeros((k, p))
    probe_dx = np.zeros((k, p))
    for row in range(k):
        for i in range(p):
            for d in range(4):
                r = probe_residual[row, 2 * element[i] + d]
                probe[row, i] += r * n[i, d]
                probe_dx[row, i] += r * dn[i, d]
    return element, n, dn, rows, rows_dx, flex, flex_da, flex_db, probe, probe_dx
