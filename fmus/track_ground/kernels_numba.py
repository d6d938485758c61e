"""numba kernels of the track's step (standalone: numpy and numba only).

Loaded through :func:`railcosim_fmus.common.jit.load_kernels` (a stable copy, so numba's
on-disk cache works from an extracted FMU); the numpy code of
:mod:`railcosim_fmus.track_ground.kernels` is the reference they are tested against.
"""

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _floats(array):
    """A complex array seen as interleaved floats (re, im) (one helper: every ``view`` call
    site costs numba a fifth of a second to compile)."""
    return array.view(np.float64)


@numba.njit(cache=True, nogil=True)
def _real_dots(row, row_dx, u, v):
    """(Re row . u, Re row . v, Re row_dx . u) of complex vectors seen as interleaved floats,
    summed over the modes in order."""
    su = 0.0
    sv = 0.0
    sd = 0.0
    for a in range(0, row.size, 2):
        b = a + 1
        su += row[a] * u[a] - row[b] * u[b]
        sv += row[a] * v[a] - row[b] * v[b]
        sd += row_dx[a] * u[a] - row_dx[b] * u[b]
    return su, sv, sd


@numba.njit(cache=True, nogil=True)
def _pair_sums(rows_v, rows_dxv, wq, wqd, kv, krv, jacobian, sums, jac):
    """``modal_step``'s sums and (if ``jacobian``) Jacobian for two contacts in one pass over
    the modes instead of eight: every sum has the terms, the order and the accumulator of the
    general loops (the same bits; tested), only the loops are merged."""
    z0 = v0 = d0 = z1 = v1 = d1 = 0.0
    j000 = j001 = j010 = j011 = j100 = j101 = j110 = j111 = 0.0
    j200 = j201 = j210 = j211 = 0.0
    for a in range(0, wq.size, 2):
        b = a + 1
        r0a, r0b, r1a, r1b = rows_v[0, a], rows_v[0, b], rows_v[1, a], rows_v[1, b]
        x0a, x0b, x1a, x1b = rows_dxv[0, a], rows_dxv[0, b], rows_dxv[1, a], rows_dxv[1, b]
        ua, ub, va, vb = wq[a], wq[b], wqd[a], wqd[b]
        z0 += r0a * ua - r0b * ub
        v0 += r0a * va - r0b * vb
        d0 += x0a * ua - x0b * ub
        z1 += r1a * ua - r1b * ub
        v1 += r1a * va - r1b * vb
        d1 += x1a * ua - x1b * ub
        if jacobian:
            ka, kb, qa, qb = kv[a], kv[b], krv[a], krv[b]
            # contact j = 0: u = wk rows_0, v = wk_rate rows_0
            ua = ka * r0a - kb * r0b
            ub = ka * r0b + kb * r0a
            va = qa * r0a - qb * r0b
            vb = qa * r0b + qb * r0a
            j000 += r0a * ua - r0b * ub
            j100 += r0a * va - r0b * vb
            j200 += x0a * ua - x0b * ub
            j010 += r1a * ua - r1b * ub
            j110 += r1a * va - r1b * vb
            j210 += x1a * ua - x1b * ub
            # contact j = 1
            ua = ka * r1a - kb * r1b
            ub = ka * r1b + kb * r1a
            va = qa * r1a - qb * r1b
            vb = qa * r1b + qb * r1a
            j001 += r0a * ua - r0b * ub
            j101 += r0a * va - r0b * vb
            j201 += x0a * ua - x0b * ub
            j011 += r1a * ua - r1b * ub
            j111 += r1a * va - r1b * vb
            j211 += x1a * ua - x1b * ub
    sums[0, 0], sums[1, 0], sums[2, 0] = z0, v0, d0
    sums[0, 1], sums[1, 1], sums[2, 1] = z1, v1, d1
    if jacobian:
        jac[0, 0, 0], jac[0, 0, 1], jac[0, 1, 0], jac[0, 1, 1] = j000, j001, j010, j011
        jac[1, 0, 0], jac[1, 0, 1], jac[1, 1, 0], jac[1, 1, 1] = j100, j101, j110, j111
        jac[2, 0, 0], jac[2, 0, 1], jac[2, 1, 0], jac[2, 1, 1] = j200, j201, j210, j211


@numba.njit(cache=True, nogil=True)
def _advance(E, c0, c1, c2, q0, g0, g_prev, rows, weight, lam, force, h, hp, state, wq, wqd):
    """The per-mode update of ``modal_step`` into ``state`` (4, m): rows q, g, dg/dt, dq/dt at
    the end; with ``wq``, ``wqd`` of 2 m floats also w q and w dq/dt (as interleaved floats;
    empty: not stored). One loop shared by ``modal_step`` and ``modal_state``: the same
    operations, the same bits."""
    m = q0.size
    p = force.size
    weighted = wq.size > 0
    qv, gv, rv, dv = (_floats(state[0]), _floats(state[1]), _floats(state[2]),
                      _floats(state[3]))
    Ev, c0v, c1v, c2v = _floats(E), _floats(c0), _floats(c1), _floats(c2)
    q0v, g0v, gpv, lv = _floats(q0), _floats(g0), _floats(g_prev), _floats(lam)
    rows_v = _floats(rows)
    curved = hp > 0.0
    inv_h = 1.0 / h
    inv_hp = 1.0 / hp if curved else 0.0
    inv_hh = 1.0 / (h + hp)
    for n in range(m):
        a = 2 * n
        b = a + 1
        gr = 0.0
        gi = 0.0
        for i in range(p):
            gr += force[i] * rows_v[i, a]
            gi += force[i] * rows_v[i, b]
        sr = (gr - g0v[a]) * inv_h
        si = (gi - g0v[b]) * inv_h
        if curved:
            cr = (sr - (g0v[a] - gpv[a]) * inv_hp) * inv_hh
            ci = (si - (g0v[b] - gpv[b]) * inv_hp) * inv_hh
        else:
            cr = 0.0
            ci = 0.0
        qr = ((Ev[a] * q0v[a] - Ev[b] * q0v[b]) + (c0v[a] * g0v[a] - c0v[b] * g0v[b])
              + (c1v[a] * gr - c1v[b] * gi) + (c2v[a] * cr - c2v[b] * ci))
        qi = ((Ev[a] * q0v[b] + Ev[b] * q0v[a]) + (c0v[a] * g0v[b] + c0v[b] * g0v[a])
              + (c1v[a] * gi + c1v[b] * gr) + (c2v[a] * ci + c2v[b] * cr))
        dr = (lv[a] * qr - lv[b] * qi) + gr
        di = (lv[a] * qi + lv[b] * qr) + gi
        qv[a] = qr
        qv[b] = qi
        gv[a] = gr
        gv[b] = gi
        rv[a] = sr + cr * h
        rv[b] = si + ci * h
        dv[a] = dr
        dv[b] = di
        if weighted:
            w = weight[n]
            wq[a] = w * qr
            wq[b] = w * qi
            wqd[a] = w * dr
            wqd[b] = w * di


@numba.njit(cache=True, nogil=True)
def modal_state(E, c0, c1, c2, q0, g0, g_prev, rows, weight, lam, force, h, hp):
    """The state part of ``modal_step`` (its loop, the same bits) as one (4, m) complex array,
    rows q, g, dg/dt, dq/dt: a repeated pass's deferred state in one returned array (each
    array numba returns costs about a microsecond)."""
    state = np.empty((4, q0.size), dtype=np.complex128)
    unused = np.empty(0)
    _advance(E, c0, c1, c2, q0, g0, g_prev, rows, weight, lam, force, h, hp, state, unused,
             unused)
    return state


@numba.njit(cache=True, nogil=True)
def modal_step(E, c0, c1, c2, q0, g0, g_prev, rows, rows_dx, weight, lam, force, h, hp, wk,
               wk_rate, parts):
    """The step's per-mode arithmetic: end load g = F @ rows, the exact update of q for the
    quadratic load, the end load rate, dq/dt, and the three contractions the rail outputs need
    (rows @ (w q), rows @ (w dq/dt), rows_dx @ (w q)), real parts, as ``sums`` (3, P) (if
    ``parts`` >= 1, else zeros); with ``parts`` = 2 also their derivatives with respect to the
    end forces, ``jac`` (3, P, P): Re(rows wk rows^T), Re(rows wk_rate rows^T),
    Re(rows_dx wk rows^T), [k, i, j] = d / d F_j (else zeros). Returns (q, g, rate, qdot,
    sums, jac).

    Written on the real and imaginary parts (the complex arrays seen as interleaved floats;
    the products are those of complex multiplication) and with the sums over the modes in
    scalar accumulators, one contact (pair) at a time: a third faster than complex numbers
    with all sums in memory in one loop (measured for 2 contacts). Divisions by h, hp and
    h + hp are products with their inverses (results within an ulp of numpy's)."""
    m = q0.size
    p = force.size
    state = np.empty((4, m), dtype=np.complex128)
    wq = np.empty(2 * m)
    wqd = np.empty(2 * m)
    _advance(E, c0, c1, c2, q0, g0, g_prev, rows, weight, lam, force, h, hp, state, wq, wqd)
    q, g, rate, qdot = state[0], state[1], state[2], state[3]
    rows_v = _floats(rows)
    rows_dxv = _floats(rows_dx)
    sums = np.zeros((3, p))
    jac = np.zeros((3, p, p))
    if p == 2 and parts >= 1:
        _pair_sums(rows_v, rows_dxv, wq, wqd, _floats(wk), _floats(wk_rate), parts >= 2, sums,
                   jac)
        return q, g, rate, qdot, sums, jac
    for i in range(p if parts >= 1 else 0):
        sums[0, i], sums[1, i], sums[2, i] = _real_dots(rows_v[i], rows_dxv[i], wq, wqd)
    if parts >= 2:
        kv = _floats(wk)
        krv = _floats(wk_rate)
        u = wq  # reused: wk rows_j and wk_rate rows_j
        v = wqd
        for j in range(p):
            for n in range(m):
                a = 2 * n
                b = a + 1
                ra = rows_v[j, a]
                rb = rows_v[j, b]
                u[a] = kv[a] * ra - kv[b] * rb
                u[b] = kv[a] * rb + kv[b] * ra
                v[a] = krv[a] * ra - krv[b] * rb
                v[b] = krv[a] * rb + krv[b] * ra
            for i in range(p):
                jac[0, i, j], jac[1, i, j], jac[2, i, j] = _real_dots(rows_v[i], rows_dxv[i],
                                                                      u, v)
    return q, g, rate, qdot, sums, jac


@numba.njit(cache=True, nogil=True)
def contact_geometry(rail_x, rail_phi, shapes, residual, probe_residual, x):
    """What depends on the contact positions x alone (``dynamics.MovingLoadTrack._geometry``):
    element, its rail dofs (P, 4) (2 element + 0..3), Timoshenko shape functions n, dn (P, 4)
    (the expressions of ``rail._locate_few``), the modal rows of w and dw/dx from ``shapes``
    (the complex rail shapes as interleaved floats, (2 n_nodes, 2 m)), the residual
    flexibility between the contacts and its derivatives dG/dx_i, dG/dx_j, and the residual
    flexibility from the probe points (rows of ``probe_residual``) to the contacts and its
    x-derivative. The positions must lie on the rail (checked by the caller)."""
    p = x.size
    width = shapes.shape[1]
    element = np.empty(p, dtype=np.int64)
    dofs = np.empty((p, 4), dtype=np.int64)
    n = np.empty((p, 4))
    dn = np.empty((p, 4))
    last = rail_x.size - 2
    for i in range(p):
        e = np.searchsorted(rail_x, x[i], side="right") - 1
        e = min(max(e, 0), last)
        element[i] = e
        for d in range(4):
            dofs[i, d] = 2 * e + d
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
    return element, dofs, n, dn, rows, rows_dx, flex, flex_da, flex_db, probe, probe_dx


@numba.njit(cache=True, nogil=True)
def first_pass(E, c0, c1, c2, q0, g0, g_prev, rows, rows_dx, weight, lam, force, h, hp, wk,
               wk_rate, flex, flex_da, flex_db, speed, force_rate, parts):
    """``modal_step`` (``parts`` 1, or 2 with its Jacobian), then the step's rail outputs (and
    with ``parts`` = 2 its compliance) assembled from them (``dynamics.MovingLoadTrack.
    _outputs`` and ``compliance.assemble_compliance``, the same expressions element by
    element) with the residual flexibility between the contacts ``flex`` and its
    x-derivatives, the contact speeds and end force rates. Returns (q, g, rate, qdot,
    response, stacked): response (2P,) rail_z then rail_vz, stacked (2P, P) their
    derivatives with respect to the end forces (zeros with ``parts`` = 1). The compliance is
    the numpy expressions' bit for bit; the products G F are summed over the contacts in
    order (numpy's matmul may fuse them: the same to round-off)."""
    q, g, rate, qdot, sums, jac = modal_step(E, c0, c1, c2, q0, g0, g_prev, rows, rows_dx,
                                             weight, lam, force, h, hp, wk, wk_rate, parts)
    p = force.size
    response = np.empty(2 * p)
    stacked = np.zeros((2 * p, p))
    gain = 1.0 / h + (1.0 / (h + hp) if hp > 0.0 else 0.0)
    for i in range(p):
        z = 0.0
        vr = 0.0
        vf = 0.0
        for j in range(p):
            flex_rate = speed[i] * flex_da[i, j] + flex_db[i, j] * speed[j]
            z += flex[i, j] * force[j]
            vr += flex[i, j] * force_rate[j]
            vf += flex_rate * force[j]
            if parts >= 2:
                stacked[i, j] = jac[0, i, j] + flex[i, j]
                stacked[p + i, j] = ((jac[1, i, j] + flex[i, j] * gain) + flex_rate
                                     + speed[i] * jac[2, i, j])
        response[i] = sums[0, i] + z
        response[p + i] = ((sums[1, i] + vr) + vf) + speed[i] * sums[2, i]
    return q, g, rate, qdot, response, stacked
