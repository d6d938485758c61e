"""Compiled run of the monolithic modal reference (numba; issue 15).

A standalone module (imports numpy and numba only) that ``railcosim.reference.monolithic``
loads through ``railcosim_fmus.common.jit.load_kernels`` (a stable on-disk copy, so numba's
cache survives). It integrates the same DAE with the same three-stage Radau IIA steps, the
same breakpoints and step ends, the same Newton iteration and the same outputs as
``MonolithicSolver.run`` (the numpy path, kept as the fallback and the check), with the modal
algebra rearranged (same mathematics, round-off differences only):

* the Radau stage operator of mode n, with z = h lambda_n, is the rational function
  (I - z A)^-1 A = (A + z (A^2 - a1 A) + z^2 det(A) I) / D(z),
  D(z) = det(I - z A) = 1 - a1 z + c2 z^2 - det(A) z^3 (a1 = tr A, c2 = (a1^2 - tr A^2) / 2;
  Cayley-Hamilton), and (I - z A)^-1 1 = (1 + z s1 + z^2 s2) / D(z). Every modal quantity
  of the step is therefore a real combination of P = 1/D, z/D, z^2/D;
* the track's dynamic flexibility between stage points a = (k, i), b = (l, j) is
  h (A_kl S0_ab + N1_kl S1_ab + delta_kl det(A) S2_ab) + residual, with the symmetric
  S_r,ab = Re sum_n weight_n row_a,n row_b,n (z^r / D)_n: one pass over the modes of real
  dot products instead of complex (m, 3, 3, n) products.

Complex arrays are passed as separate real and imaginary parts (contiguous: the mode loops
vectorise). Only the mode loops use reassociating arithmetic (``_FAST``); the schedule, the
Newton iteration and the small solves round as numpy does.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_FAST = {"reassoc", "contract", "nsz"}
"""fastmath flags of the mode loops: sums may be reassociated (vectorised)."""

OK = 0
NO_CONVERGENCE = 1
SINGULAR = 2


# ------------------------------------------------------------------ small dense algebra
@njit(cache=True, error_model="numpy")
def _solve(a, b):
    """x with a x = b (Gaussian elimination, partial pivoting); a (N, N), b (N, K); a, b are
    overwritten. Returns (x, ok)."""
    size = a.shape[0]
    cols = b.shape[1]
    for c in range(size):
        pivot = c
        best = abs(a[c, c])
        for r in range(c + 1, size):
            if abs(a[r, c]) > best:
                best = abs(a[r, c])
                pivot = r
        if best == 0.0:
            return b, False
        if pivot != c:
            for j in range(size):
                a[c, j], a[pivot, j] = a[pivot, j], a[c, j]
            for j in range(cols):
                b[c, j], b[pivot, j] = b[pivot, j], b[c, j]
        inv = 1.0 / a[c, c]
        for r in range(c + 1, size):
            f = a[r, c] * inv
            if f != 0.0:
                for j in range(c + 1, size):
                    a[r, j] -= f * a[c, j]
                for j in range(cols):
                    b[r, j] -= f * b[c, j]
    for c in range(size - 1, -1, -1):
        inv = 1.0 / a[c, c]
        for j in range(cols):
            s = b[c, j]
            for k in range(c + 1, size):
                s -= a[c, k] * b[k, j]
            b[c, j] = s * inv
    return b, True


# ------------------------------------------------------------------ rail and irregularity
@njit(cache=True, error_model="numpy")
def _locate(rail_x, rail_phi, x, dofs, nw, dnw):
    """Element search and Timoshenko shape functions (w and dw/dx) at the points x, as
    ``locate_on_rail``: dofs (P, 4) rail-dof rows, nw, dnw (P, 4)."""
    last = rail_x.size - 2
    for p in range(x.size):
        xe = x[p]
        e = np.searchsorted(rail_x, xe, side="right") - 1
        e = min(max(e, 0), last)
        left = rail_x[e]
        right = rail_x[e + 1]
        length = right - left
        xi = (xe - left) / length
        phi = rail_phi[e]
        s = 1.0 / (1.0 + phi)
        x2 = xi * xi
        x3 = xi * xi * xi
        nw[p, 0] = s * (2 * x3 - 3 * x2 - phi * xi + 1 + phi)
        nw[p, 1] = s * length * (x3 - (2 + phi / 2) * x2 + (1 + phi / 2) * xi)
        nw[p, 2] = s * (-2 * x3 + 3 * x2 + phi * xi)
        nw[p, 3] = s * length * (x3 - (1 - phi / 2) * x2 - (phi / 2) * xi)
        dnw[p, 0] = s * (6 * x2 - 6 * xi - phi) / length
        dnw[p, 1] = s * (3 * x2 - (4 + phi) * xi + (1 + phi / 2))
        dnw[p, 2] = s * (-6 * x2 + 6 * xi + phi) / length
        dnw[p, 3] = s * (3 * x2 - (2 - phi) * xi - phi / 2)
        for d in range(4):
            dofs[p, d] = 2 * e + d


@njit(cache=True, error_model="numpy")
def _spline(knots, coef, scale, offset, x, derivative):
    """scale * (d/dx)^derivative of the cubic spline (knots, coef (4, K-1), highest power
    first, as scipy's PPoly) at x + offset; derivative 0 or 1."""
    u = x + offset
    i = np.searchsorted(knots, u, side="right") - 1
    i = min(max(i, 0), knots.size - 2)
    s = u - knots[i]
    if derivative == 0:
        return scale * (((coef[0, i] * s + coef[1, i]) * s + coef[2, i]) * s + coef[3, i])
    return scale * ((3.0 * coef[0, i] * s + 2.0 * coef[1, i]) * s + coef[2, i])


@njit(cache=True, error_model="numpy")
def _residual(res, dofs_a, sh_a, dofs_b, sh_b):
    """sum_{d,e} sh_a[d] res[dofs_a[d], dofs_b[e]] sh_b[e] (one pair of points)."""
    total = 0.0
    for d in range(4):
        row = 0.0
        for e in range(4):
            row += res[dofs_a[d], dofs_b[e]] * sh_b[e]
        total += sh_a[d] * row
    return total


@njit(cache=True, error_model="numpy")
def _probe_residual(row, dofs_b, sh_b):
    total = 0.0
    for e in range(4):
        total += sh_b[e] * row[dofs_b[e]]
    return total


# ------------------------------------------------------------------ mode loops
@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _rows(sh_re, sh_im, dofs, nw, rows_re, rows_im):
    """Modal rows of the located points: rows[p] = sum_d nw[p, d] shapes[dofs[p, d]]."""
    m = sh_re.shape[1]
    for p in range(dofs.shape[0]):
        d0, d1, d2, d3 = dofs[p, 0], dofs[p, 1], dofs[p, 2], dofs[p, 3]
        w0, w1, w2, w3 = nw[p, 0], nw[p, 1], nw[p, 2], nw[p, 3]
        # one output array per loop (vectorised: see _stage_factors)
        out = rows_re[p]
        for k in range(m):
            out[k] = (w0 * sh_re[d0, k] + w1 * sh_re[d1, k] + w2 * sh_re[d2, k]
                      + w3 * sh_re[d3, k])
        out = rows_im[p]
        for k in range(m):
            out[k] = (w0 * sh_im[d0, k] + w1 * sh_im[d1, k] + w2 * sh_im[d2, k]
                      + w3 * sh_im[d3, k])


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _stage_factors(h, lam_re, lam_im, a1, c2, d3, p_re, p_im):
    """Per mode: P_r = z^r / D(z) (r = 0, 1, 2; z = h lambda) into p.
    (Loops of few arrays each: numba cannot tell that arrays do not overlap, and the
    vectoriser checks only a few pairs of them at run time.)"""
    m = lam_re.size
    p0r, p0i = p_re[0], p_im[0]
    for k in range(m):
        zr = h * lam_re[k]
        zi = h * lam_im[k]
        z2r = zr * zr - zi * zi
        z2i = 2.0 * zr * zi
        z3r = z2r * zr - z2i * zi
        z3i = z2r * zi + z2i * zr
        dr = 1.0 - a1 * zr + c2 * z2r - d3 * z3r
        di = -a1 * zi + c2 * z2i - d3 * z3i
        inv = 1.0 / (dr * dr + di * di)
        p0r[k] = dr * inv
        p0i[k] = -di * inv
    for r in range(1, 3):
        pr, pi = p_re[r - 1], p_im[r - 1]
        outr, outi = p_re[r], p_im[r]
        for k in range(m):
            zr = h * lam_re[k]
            zi = h * lam_im[k]
            outr[k] = zr * pr[k] - zi * pi[k]
        for k in range(m):
            zr = h * lam_re[k]
            zi = h * lam_im[k]
            outi[k] = zr * pi[k] + zi * pr[k]


_SLOTS = 32
"""Step sizes whose vehicle stage inverse the run keeps: the steps repeat a few sizes (on the
paper case 145 distinct ones in 4,886 steps; 32 slots serve 95 % of the steps)."""

_CHUNK = 256
"""Modes per block of the step's reductions (their operands stay in the L1 cache)."""


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _reductions(n, rows_re, rows_im, weight, q_re, q_im, p_re, p_im, v_re, v_im, free, flex):
    """Over the modes, for the stage points a, b (a = k n + i):
    free[r, a] = Re sum w row_a q P_r and flex[r, a, b] = Re sum w row_a row_b P_r (b >= a;
    r = 2 only for points of the same stage), in blocks of _CHUNK modes; v = weight P (the
    general loops, for other than two wheels)."""
    points = rows_re.shape[0]
    m = rows_re.shape[1]
    free[:] = 0.0
    flex[:] = 0.0
    wq_re = np.empty(_CHUNK)
    wq_im = np.empty(_CHUNK)
    for c0 in range(0, m, _CHUNK):
        c1 = min(c0 + _CHUNK, m)
        for k in range(c0, c1):
            wq_re[k - c0] = weight[k] * q_re[k]
            wq_im[k - c0] = weight[k] * q_im[k]
        p0r, p1r, p2r = p_re[0, c0:c1], p_re[1, c0:c1], p_re[2, c0:c1]
        p0i, p1i, p2i = p_im[0, c0:c1], p_im[1, c0:c1], p_im[2, c0:c1]
        v0r, v1r, v2r = v_re[0, c0:c1], v_re[1, c0:c1], v_re[2, c0:c1]
        v0i, v1i, v2i = v_im[0, c0:c1], v_im[1, c0:c1], v_im[2, c0:c1]
        size = c1 - c0
        for a in range(points):
            ar = rows_re[a, c0:c1]
            ai = rows_im[a, c0:c1]
            f0 = 0.0
            f1 = 0.0
            f2 = 0.0
            for k in range(size):
                xr = ar[k] * wq_re[k] - ai[k] * wq_im[k]
                xi = ar[k] * wq_im[k] + ai[k] * wq_re[k]
                f0 += xr * p0r[k] - xi * p0i[k]
                f1 += xr * p1r[k] - xi * p1i[k]
                f2 += xr * p2r[k] - xi * p2i[k]
            free[0, a] += f0
            free[1, a] += f1
            free[2, a] += f2
            for b in range(a, points):
                br = rows_re[b, c0:c1]
                bi = rows_im[b, c0:c1]
                g0 = 0.0
                g1 = 0.0
                g2 = 0.0
                if a // n == b // n:
                    for k in range(size):
                        tr = ar[k] * br[k] - ai[k] * bi[k]
                        ti = ar[k] * bi[k] + ai[k] * br[k]
                        g0 += tr * v0r[k] - ti * v0i[k]
                        g1 += tr * v1r[k] - ti * v1i[k]
                        g2 += tr * v2r[k] - ti * v2i[k]
                else:
                    for k in range(size):
                        tr = ar[k] * br[k] - ai[k] * bi[k]
                        ti = ar[k] * bi[k] + ai[k] * br[k]
                        g0 += tr * v0r[k] - ti * v0i[k]
                        g1 += tr * v1r[k] - ti * v1i[k]
                flex[0, a, b] += g0
                flex[1, a, b] += g1
                flex[2, a, b] += g2


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _reductions2_r01(rows_re, rows_im, q_re, q_im, weight, p_re, p_im, free, flex):
    """:func:`_reductions` of r = 0 and 1 for two wheels (six stage points, the bogie): all
    those sums in one pass over the modes, written out so that numba vectorises the loop with
    the accumulators in registers (about three times as fast as the general loops); the
    weights applied in the loop (no weighted copy of P: less memory per step)."""
    r0, r1, r2, r3, r4, r5 = (rows_re[0], rows_re[1], rows_re[2], rows_re[3], rows_re[4],
                              rows_re[5])
    i0, i1, i2, i3, i4, i5 = (rows_im[0], rows_im[1], rows_im[2], rows_im[3], rows_im[4],
                              rows_im[5])
    v0r, v0i = p_re[0], p_im[0]
    v1r, v1i = p_re[1], p_im[1]
    f0_0 = f0_1 = f0_2 = f0_3 = f0_4 = f0_5 = f1_0 = f1_1 = 0.0
    f1_2 = f1_3 = f1_4 = f1_5 = g0_00 = g0_01 = g0_02 = g0_03 = 0.0
    g0_04 = g0_05 = g0_11 = g0_12 = g0_13 = g0_14 = g0_15 = g0_22 = 0.0
    g0_23 = g0_24 = g0_25 = g0_33 = g0_34 = g0_35 = g0_44 = g0_45 = 0.0
    g0_55 = g1_00 = g1_01 = g1_02 = g1_03 = g1_04 = g1_05 = g1_11 = 0.0
    g1_12 = g1_13 = g1_14 = g1_15 = g1_22 = g1_23 = g1_24 = g1_25 = 0.0
    g1_33 = g1_34 = g1_35 = g1_44 = g1_45 = g1_55 = 0.0
    for k in range(q_re.size):
        wk = weight[k]
        qr = q_re[k]
        qi = q_im[k]
        w0r = wk * v0r[k]
        w0i = wk * v0i[k]
        x0r = qr * w0r - qi * w0i
        x0i = qr * w0i + qi * w0r
        w1r = wk * v1r[k]
        w1i = wk * v1i[k]
        x1r = qr * w1r - qi * w1i
        x1i = qr * w1i + qi * w1r
        a0r = r0[k]
        a0i = i0[k]
        a1r = r1[k]
        a1i = i1[k]
        a2r = r2[k]
        a2i = i2[k]
        a3r = r3[k]
        a3i = i3[k]
        a4r = r4[k]
        a4i = i4[k]
        a5r = r5[k]
        a5i = i5[k]
        f0_0 += a0r * x0r - a0i * x0i
        f0_1 += a1r * x0r - a1i * x0i
        f0_2 += a2r * x0r - a2i * x0i
        f0_3 += a3r * x0r - a3i * x0i
        f0_4 += a4r * x0r - a4i * x0i
        f0_5 += a5r * x0r - a5i * x0i
        f1_0 += a0r * x1r - a0i * x1i
        f1_1 += a1r * x1r - a1i * x1i
        f1_2 += a2r * x1r - a2i * x1i
        f1_3 += a3r * x1r - a3i * x1i
        f1_4 += a4r * x1r - a4i * x1i
        f1_5 += a5r * x1r - a5i * x1i
        tr = a0r * a0r - a0i * a0i
        ti = a0r * a0i + a0i * a0r
        g0_00 += tr * w0r - ti * w0i
        g1_00 += tr * w1r - ti * w1i
        tr = a0r * a1r - a0i * a1i
        ti = a0r * a1i + a0i * a1r
        g0_01 += tr * w0r - ti * w0i
        g1_01 += tr * w1r - ti * w1i
        tr = a0r * a2r - a0i * a2i
        ti = a0r * a2i + a0i * a2r
        g0_02 += tr * w0r - ti * w0i
        g1_02 += tr * w1r - ti * w1i
        tr = a0r * a3r - a0i * a3i
        ti = a0r * a3i + a0i * a3r
        g0_03 += tr * w0r - ti * w0i
        g1_03 += tr * w1r - ti * w1i
        tr = a0r * a4r - a0i * a4i
        ti = a0r * a4i + a0i * a4r
        g0_04 += tr * w0r - ti * w0i
        g1_04 += tr * w1r - ti * w1i
        tr = a0r * a5r - a0i * a5i
        ti = a0r * a5i + a0i * a5r
        g0_05 += tr * w0r - ti * w0i
        g1_05 += tr * w1r - ti * w1i
        tr = a1r * a1r - a1i * a1i
        ti = a1r * a1i + a1i * a1r
        g0_11 += tr * w0r - ti * w0i
        g1_11 += tr * w1r - ti * w1i
        tr = a1r * a2r - a1i * a2i
        ti = a1r * a2i + a1i * a2r
        g0_12 += tr * w0r - ti * w0i
        g1_12 += tr * w1r - ti * w1i
        tr = a1r * a3r - a1i * a3i
        ti = a1r * a3i + a1i * a3r
        g0_13 += tr * w0r - ti * w0i
        g1_13 += tr * w1r - ti * w1i
        tr = a1r * a4r - a1i * a4i
        ti = a1r * a4i + a1i * a4r
        g0_14 += tr * w0r - ti * w0i
        g1_14 += tr * w1r - ti * w1i
        tr = a1r * a5r - a1i * a5i
        ti = a1r * a5i + a1i * a5r
        g0_15 += tr * w0r - ti * w0i
        g1_15 += tr * w1r - ti * w1i
        tr = a2r * a2r - a2i * a2i
        ti = a2r * a2i + a2i * a2r
        g0_22 += tr * w0r - ti * w0i
        g1_22 += tr * w1r - ti * w1i
        tr = a2r * a3r - a2i * a3i
        ti = a2r * a3i + a2i * a3r
        g0_23 += tr * w0r - ti * w0i
        g1_23 += tr * w1r - ti * w1i
        tr = a2r * a4r - a2i * a4i
        ti = a2r * a4i + a2i * a4r
        g0_24 += tr * w0r - ti * w0i
        g1_24 += tr * w1r - ti * w1i
        tr = a2r * a5r - a2i * a5i
        ti = a2r * a5i + a2i * a5r
        g0_25 += tr * w0r - ti * w0i
        g1_25 += tr * w1r - ti * w1i
        tr = a3r * a3r - a3i * a3i
        ti = a3r * a3i + a3i * a3r
        g0_33 += tr * w0r - ti * w0i
        g1_33 += tr * w1r - ti * w1i
        tr = a3r * a4r - a3i * a4i
        ti = a3r * a4i + a3i * a4r
        g0_34 += tr * w0r - ti * w0i
        g1_34 += tr * w1r - ti * w1i
        tr = a3r * a5r - a3i * a5i
        ti = a3r * a5i + a3i * a5r
        g0_35 += tr * w0r - ti * w0i
        g1_35 += tr * w1r - ti * w1i
        tr = a4r * a4r - a4i * a4i
        ti = a4r * a4i + a4i * a4r
        g0_44 += tr * w0r - ti * w0i
        g1_44 += tr * w1r - ti * w1i
        tr = a4r * a5r - a4i * a5i
        ti = a4r * a5i + a4i * a5r
        g0_45 += tr * w0r - ti * w0i
        g1_45 += tr * w1r - ti * w1i
        tr = a5r * a5r - a5i * a5i
        ti = a5r * a5i + a5i * a5r
        g0_55 += tr * w0r - ti * w0i
        g1_55 += tr * w1r - ti * w1i
    free[0, 0] = f0_0
    free[0, 1] = f0_1
    free[0, 2] = f0_2
    free[0, 3] = f0_3
    free[0, 4] = f0_4
    free[0, 5] = f0_5
    flex[0, 0, 0] = g0_00
    flex[0, 0, 1] = g0_01
    flex[0, 0, 2] = g0_02
    flex[0, 0, 3] = g0_03
    flex[0, 0, 4] = g0_04
    flex[0, 0, 5] = g0_05
    flex[0, 1, 1] = g0_11
    flex[0, 1, 2] = g0_12
    flex[0, 1, 3] = g0_13
    flex[0, 1, 4] = g0_14
    flex[0, 1, 5] = g0_15
    flex[0, 2, 2] = g0_22
    flex[0, 2, 3] = g0_23
    flex[0, 2, 4] = g0_24
    flex[0, 2, 5] = g0_25
    flex[0, 3, 3] = g0_33
    flex[0, 3, 4] = g0_34
    flex[0, 3, 5] = g0_35
    flex[0, 4, 4] = g0_44
    flex[0, 4, 5] = g0_45
    flex[0, 5, 5] = g0_55
    free[1, 0] = f1_0
    free[1, 1] = f1_1
    free[1, 2] = f1_2
    free[1, 3] = f1_3
    free[1, 4] = f1_4
    free[1, 5] = f1_5
    flex[1, 0, 0] = g1_00
    flex[1, 0, 1] = g1_01
    flex[1, 0, 2] = g1_02
    flex[1, 0, 3] = g1_03
    flex[1, 0, 4] = g1_04
    flex[1, 0, 5] = g1_05
    flex[1, 1, 1] = g1_11
    flex[1, 1, 2] = g1_12
    flex[1, 1, 3] = g1_13
    flex[1, 1, 4] = g1_14
    flex[1, 1, 5] = g1_15
    flex[1, 2, 2] = g1_22
    flex[1, 2, 3] = g1_23
    flex[1, 2, 4] = g1_24
    flex[1, 2, 5] = g1_25
    flex[1, 3, 3] = g1_33
    flex[1, 3, 4] = g1_34
    flex[1, 3, 5] = g1_35
    flex[1, 4, 4] = g1_44
    flex[1, 4, 5] = g1_45
    flex[1, 5, 5] = g1_55


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _reductions2_r2(rows_re, rows_im, q_re, q_im, weight, p_re, p_im, free, flex):
    """:func:`_reductions` of r = 2 for two wheels (same-stage pairs; see
    _reductions2_r01)."""
    r0, r1, r2, r3, r4, r5 = (rows_re[0], rows_re[1], rows_re[2], rows_re[3], rows_re[4],
                              rows_re[5])
    i0, i1, i2, i3, i4, i5 = (rows_im[0], rows_im[1], rows_im[2], rows_im[3], rows_im[4],
                              rows_im[5])
    v2r, v2i = p_re[2], p_im[2]
    f2_0 = f2_1 = f2_2 = f2_3 = f2_4 = f2_5 = g2_00 = g2_01 = 0.0
    g2_11 = g2_22 = g2_23 = g2_33 = g2_44 = g2_45 = g2_55 = 0.0
    for k in range(q_re.size):
        wk = weight[k]
        qr = q_re[k]
        qi = q_im[k]
        w2r = wk * v2r[k]
        w2i = wk * v2i[k]
        x2r = qr * w2r - qi * w2i
        x2i = qr * w2i + qi * w2r
        a0r = r0[k]
        a0i = i0[k]
        a1r = r1[k]
        a1i = i1[k]
        a2r = r2[k]
        a2i = i2[k]
        a3r = r3[k]
        a3i = i3[k]
        a4r = r4[k]
        a4i = i4[k]
        a5r = r5[k]
        a5i = i5[k]
        f2_0 += a0r * x2r - a0i * x2i
        f2_1 += a1r * x2r - a1i * x2i
        f2_2 += a2r * x2r - a2i * x2i
        f2_3 += a3r * x2r - a3i * x2i
        f2_4 += a4r * x2r - a4i * x2i
        f2_5 += a5r * x2r - a5i * x2i
        tr = a0r * a0r - a0i * a0i
        ti = a0r * a0i + a0i * a0r
        g2_00 += tr * w2r - ti * w2i
        tr = a0r * a1r - a0i * a1i
        ti = a0r * a1i + a0i * a1r
        g2_01 += tr * w2r - ti * w2i
        tr = a1r * a1r - a1i * a1i
        ti = a1r * a1i + a1i * a1r
        g2_11 += tr * w2r - ti * w2i
        tr = a2r * a2r - a2i * a2i
        ti = a2r * a2i + a2i * a2r
        g2_22 += tr * w2r - ti * w2i
        tr = a2r * a3r - a2i * a3i
        ti = a2r * a3i + a2i * a3r
        g2_23 += tr * w2r - ti * w2i
        tr = a3r * a3r - a3i * a3i
        ti = a3r * a3i + a3i * a3r
        g2_33 += tr * w2r - ti * w2i
        tr = a4r * a4r - a4i * a4i
        ti = a4r * a4i + a4i * a4r
        g2_44 += tr * w2r - ti * w2i
        tr = a4r * a5r - a4i * a5i
        ti = a4r * a5i + a4i * a5r
        g2_45 += tr * w2r - ti * w2i
        tr = a5r * a5r - a5i * a5i
        ti = a5r * a5i + a5i * a5r
        g2_55 += tr * w2r - ti * w2i
    free[2, 0] = f2_0
    free[2, 1] = f2_1
    free[2, 2] = f2_2
    free[2, 3] = f2_3
    free[2, 4] = f2_4
    free[2, 5] = f2_5
    flex[2, 0, 0] = g2_00
    flex[2, 0, 1] = g2_01
    flex[2, 1, 1] = g2_11
    flex[2, 2, 2] = g2_22
    flex[2, 2, 3] = g2_23
    flex[2, 3, 3] = g2_33
    flex[2, 4, 4] = g2_44
    flex[2, 4, 5] = g2_45
    flex[2, 5, 5] = g2_55


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _advance(q_re, q_im, rows_re, rows_im, forces, p_re, p_im, h, n, s1_last, s2_last,
             a_last, n1_last, d3):
    """q at the step end: (P + s1 Pz + s2 Pz2) q + h (P sum_l A_2l g_l + Pz sum_l N1_2l g_l
    + Pz2 det(A) g_2), g_l = sum_j row_lj F_lj the stage loads."""
    m = q_re.size
    for k in range(m):
        g0r = 0.0
        g0i = 0.0
        g1r = 0.0
        g1i = 0.0
        g2r = 0.0
        g2i = 0.0
        for j in range(n):
            f0 = forces[0, j]
            f1 = forces[1, j]
            f2 = forces[2, j]
            g0r += rows_re[j, k] * f0
            g0i += rows_im[j, k] * f0
            g1r += rows_re[n + j, k] * f1
            g1i += rows_im[n + j, k] * f1
            g2r += rows_re[2 * n + j, k] * f2
            g2i += rows_im[2 * n + j, k] * f2
        ar = h * (a_last[0] * g0r + a_last[1] * g1r + a_last[2] * g2r)
        ai = h * (a_last[0] * g0i + a_last[1] * g1i + a_last[2] * g2i)
        br = h * (n1_last[0] * g0r + n1_last[1] * g1r + n1_last[2] * g2r)
        bi = h * (n1_last[0] * g0i + n1_last[1] * g1i + n1_last[2] * g2i)
        cr = h * d3 * g2r
        ci = h * d3 * g2i
        mr = p_re[0, k] + s1_last * p_re[1, k] + s2_last * p_re[2, k]
        mi = p_im[0, k] + s1_last * p_im[1, k] + s2_last * p_im[2, k]
        qr = q_re[k]
        qi = q_im[k]
        q_re[k] = (mr * qr - mi * qi + p_re[0, k] * ar - p_im[0, k] * ai
                   + p_re[1, k] * br - p_im[1, k] * bi + p_re[2, k] * cr - p_im[2, k] * ci)
        q_im[k] = (mr * qi + mi * qr + p_re[0, k] * ai + p_im[0, k] * ar
                   + p_re[1, k] * bi + p_im[1, k] * br + p_re[2, k] * ci + p_im[2, k] * cr)


# ------------------------------------------------------------------ one output snapshot
@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _modal_rates(lam_re, lam_im, weight, q_re, q_im, rows_re, rows_im, dx_re, dx_im, force,
                 speed, qd_re, qd_im, deflection, rate):
    """qdot = lambda q + rows^T F into qd; Re(w rows q) into deflection and
    Re(w (rows qdot + v rows_dx q)) into rate."""
    n = force.size
    m = q_re.size
    # simple loops of one output each (vectorised)
    for k in range(m):
        qd_re[k] = lam_re[k] * q_re[k] - lam_im[k] * q_im[k]
    for k in range(m):
        qd_im[k] = lam_re[k] * q_im[k] + lam_im[k] * q_re[k]
    for i in range(n):
        f = force[i]
        row_re, row_im = rows_re[i], rows_im[i]
        for k in range(m):
            qd_re[k] += row_re[k] * f
        for k in range(m):
            qd_im[k] += row_im[k] * f
    if n == 2:  # both wheels in one pass
        r0r, r0i, r1r, r1i = rows_re[0], rows_im[0], rows_re[1], rows_im[1]
        x0r, x0i, x1r, x1i = dx_re[0], dx_im[0], dx_re[1], dx_im[1]
        d0 = d1 = e0 = e1 = 0.0
        for k in range(m):
            w = weight[k]
            qr = q_re[k]
            qi = q_im[k]
            pr = qd_re[k]
            pi = qd_im[k]
            d0 += w * (r0r[k] * qr - r0i[k] * qi)
            d1 += w * (r1r[k] * qr - r1i[k] * qi)
            e0 += w * (r0r[k] * pr - r0i[k] * pi + speed * (x0r[k] * qr - x0i[k] * qi))
            e1 += w * (r1r[k] * pr - r1i[k] * pi + speed * (x1r[k] * qr - x1i[k] * qi))
        deflection[0] = d0
        deflection[1] = d1
        rate[0] = e0
        rate[1] = e1
        return
    for i in range(n):
        d = 0.0
        r = 0.0
        for k in range(m):
            w = weight[k]
            d += w * (rows_re[i, k] * q_re[k] - rows_im[i, k] * q_im[k])
            r += w * (rows_re[i, k] * qd_re[k] - rows_im[i, k] * qd_im[k]
                      + speed * (dx_re[i, k] * q_re[k] - dx_im[i, k] * q_im[k]))
        deflection[i] = d
        rate[i] = r


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _modal_accelerations(lam_re, lam_im, qd_re, qd_im, rows_re, rows_im, dx_re, dx_im, force,
                         force_rate, speed, qdd_re, qdd_im):
    """qddot = lambda qdot + sum_i (rows_i Fdot_i + v rows_dx_i F_i)."""
    n = force.size
    m = qd_re.size
    for k in range(m):
        qdd_re[k] = lam_re[k] * qd_re[k] - lam_im[k] * qd_im[k]
    for k in range(m):
        qdd_im[k] = lam_re[k] * qd_im[k] + lam_im[k] * qd_re[k]
    for i in range(n):
        a = force_rate[i]
        b = speed * force[i]
        row_re, row_im, rdx_re, rdx_im = rows_re[i], rows_im[i], dx_re[i], dx_im[i]
        for k in range(m):
            qdd_re[k] += row_re[k] * a + rdx_re[k] * b
        for k in range(m):
            qdd_im[k] += row_im[k] * a + rdx_im[k] * b


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _shape_values(sh_re, sh_im, q_re, q_im, qd_re, qd_im, qdd_re, qdd_im, out):
    """Re(shape q), Re(shape qdot), Re(shape qddot) of each (weighted) probe shape (two
    shapes, the usual count, in one pass)."""
    if sh_re.shape[0] == 2:
        ar, ai, br, bi = sh_re[0], sh_im[0], sh_re[1], sh_im[1]
        a0 = a1 = a2 = b0 = b1 = b2 = 0.0
        for k in range(q_re.size):
            a0 += ar[k] * q_re[k] - ai[k] * q_im[k]
            a1 += ar[k] * qd_re[k] - ai[k] * qd_im[k]
            a2 += ar[k] * qdd_re[k] - ai[k] * qdd_im[k]
            b0 += br[k] * q_re[k] - bi[k] * q_im[k]
            b1 += br[k] * qd_re[k] - bi[k] * qd_im[k]
            b2 += br[k] * qdd_re[k] - bi[k] * qdd_im[k]
        out[0, 0] = a0
        out[0, 1] = a1
        out[0, 2] = a2
        out[1, 0] = b0
        out[1, 1] = b1
        out[1, 2] = b2
        return
    for p in range(sh_re.shape[0]):
        a = 0.0
        b = 0.0
        c = 0.0
        for k in range(q_re.size):
            sr = sh_re[p, k]
            si = sh_im[p, k]
            a += sr * q_re[k] - si * q_im[k]
            b += sr * qd_re[k] - si * qd_im[k]
            c += sr * qdd_re[k] - si * qdd_im[k]
        out[p, 0] = a
        out[p, 1] = b
        out[p, 2] = c


@njit(cache=True, error_model="numpy")
def _snapshot(row, t, q_re, q_im, y, force, model, vehicle, geometry, work, outputs):
    """Every output at time t into row ``row`` of ``outputs`` (as MonolithicSolver.snapshot)."""
    (lam_re, lam_im, weight, sh_re, sh_im, rail_x, rail_phi, rail_res, knots, coef, scale,
     offset, has_profile) = model
    (mass, stiffness, damping, constant_force, wheel_index, hertz) = vehicle
    (x10, speed, t0, offsets, probe_dofs, probe_n, probe_re, probe_im, sleeper_re, sleeper_im,
     sleeper_res, soil_re, soil_im, soil_res, soil_w) = geometry
    (rows_re, rows_im, dx_re, dx_im, qd_re, qd_im, qdd_re, qdd_im) = work
    (o_time, o_x, o_force, o_compression, o_deflection, o_irregularity, o_rail_vz,
     o_positions, o_velocities, o_accelerations, o_probes) = outputs
    n = force.size
    d = mass.size
    x = np.empty(n)
    for i in range(n):
        x[i] = x10 + speed * (t - t0) + offsets[i]
    dofs = np.empty((n, 4), dtype=np.int64)
    nw = np.empty((n, 4))
    dnw = np.empty((n, 4))
    _locate(rail_x, rail_phi, x, dofs, nw, dnw)
    _rows(sh_re, sh_im, dofs, nw, rows_re[:n], rows_im[:n])
    _rows(sh_re, sh_im, dofs, dnw, dx_re[:n], dx_im[:n])
    flex = np.empty((n, n))
    flex_rate = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            flex[i, j] = _residual(rail_res, dofs[i], nw[i], dofs[j], nw[j])
            flex_rate[i, j] = speed * (_residual(rail_res, dofs[i], dnw[i], dofs[j], nw[j])
                                       + _residual(rail_res, dofs[i], nw[i], dofs[j], dnw[j]))
    irregularity = np.zeros(n)
    irregularity_rate = np.zeros(n)
    if has_profile:
        for i in range(n):
            irregularity[i] = _spline(knots, coef, scale, offset, x[i], 0)
            irregularity_rate[i] = speed * _spline(knots, coef, scale, offset, x[i], 1)
    deflection = np.empty(n)
    rate = np.empty(n)
    _modal_rates(lam_re, lam_im, weight, q_re, q_im, rows_re[:n], rows_im[:n], dx_re[:n],
                 dx_im[:n], force, speed, qd_re, qd_im, deflection, rate)
    compression = np.empty(n)
    tangent = np.empty(n)
    for i in range(n):
        for j in range(n):
            deflection[i] += flex[i, j] * force[j]
            rate[i] += flex_rate[i, j] * force[j]
        rate[i] += irregularity_rate[i]
        compression[i] = y[wheel_index[i]] - deflection[i] - irregularity[i]
        tangent[i] = 1.5 * hertz[i] * math.sqrt(max(compression[i], 0.0))
    system = np.empty((n, n))
    rhs = np.empty((n, 1))
    for i in range(n):
        for j in range(n):
            system[i, j] = (1.0 if i == j else 0.0) + tangent[i] * flex[i, j]
        rhs[i, 0] = tangent[i] * (y[d + wheel_index[i]] - rate[i])
    solution, _ = _solve(system, rhs)
    force_rate = solution[:, 0].copy()
    _modal_accelerations(lam_re, lam_im, qd_re, qd_im, rows_re[:n], rows_im[:n], dx_re[:n],
                         dx_im[:n], force, force_rate, speed, qdd_re, qdd_im)
    o_time[row] = t
    for i in range(n):
        o_x[row, i] = x[i]
        o_force[row, i] = force[i]
        o_compression[row, i] = compression[i]
        o_deflection[row, i] = deflection[i]
        o_irregularity[row, i] = irregularity[i]
        vz = rate[i]
        for j in range(n):
            vz += flex[i, j] * force_rate[j]
        o_rail_vz[row, i] = vz
    for a in range(d):
        o_positions[row, a] = y[a]
        o_velocities[row, a] = y[d + a]
        g = constant_force[a]
        for b in range(d):
            g -= stiffness[a, b] * y[b] + damping[a, b] * y[d + b]
        o_accelerations[row, a] = g
    for i in range(n):
        o_accelerations[row, wheel_index[i]] -= force[i]
    for a in range(d):
        o_accelerations[row, a] /= mass[a]
    # probes: rail above the sleeper and rail (fixed points), sleeper, ballast bottom, soil
    values = np.empty((probe_re.shape[0], 3))
    _shape_values(probe_re, probe_im, q_re, q_im, qd_re, qd_im, qdd_re, qdd_im, values)
    for p in range(probe_re.shape[0]):
        z = values[p, 0]
        vz = values[p, 1]
        for j in range(n):
            res = _residual(rail_res, probe_dofs[p], probe_n[p], dofs[j], nw[j])
            res_rate = speed * _residual(rail_res, probe_dofs[p], probe_n[p], dofs[j], dnw[j])
            z += res * force[j]
            vz += res * force_rate[j] + res_rate * force[j]
        group = 0 if p == 0 else 3
        o_probes[row, group, 0] = z
        o_probes[row, group, 1] = vz
        o_probes[row, group, 2] = values[p, 2]
    values = np.empty((sleeper_re.shape[0], 3))
    _shape_values(sleeper_re, sleeper_im, q_re, q_im, qd_re, qd_im, qdd_re, qdd_im, values)
    for p in range(sleeper_re.shape[0]):
        z = values[p, 0]
        vz = values[p, 1]
        for j in range(n):
            res = _probe_residual(sleeper_res[p], dofs[j], nw[j])
            res_rate = speed * _probe_residual(sleeper_res[p], dofs[j], dnw[j])
            z += res * force[j]
            vz += res * force_rate[j] + res_rate * force[j]
        o_probes[row, 1 + p, 0] = z
        o_probes[row, 1 + p, 1] = vz
        o_probes[row, 1 + p, 2] = values[p, 2]
    for c in range(3):
        o_probes[row, 4, c] = 0.0
    if soil_re.shape[0] > 0:
        values = np.empty((soil_re.shape[0], 3))
        _shape_values(soil_re, soil_im, q_re, q_im, qd_re, qd_im, qdd_re, qdd_im, values)
        for p in range(soil_re.shape[0]):
            z = values[p, 0]
            vz = values[p, 1]
            for j in range(n):
                res = _probe_residual(soil_res[p], dofs[j], nw[j])
                res_rate = speed * _probe_residual(soil_res[p], dofs[j], dnw[j])
                z += res * force[j]
                vz += res * force_rate[j] + res_rate * force[j]
            o_probes[row, 4, 0] += soil_w[p] * z
            o_probes[row, 4, 1] += soil_w[p] * vz
            o_probes[row, 4, 2] += soil_w[p] * values[p, 2]


# ------------------------------------------------------------------ the run
@njit(cache=True, error_model="numpy")
def _extrapolate(radau_c, h_prev, previous, h, out):
    """Stage forces of the next step from the last step's collocation polynomial."""
    for k in range(3):
        tau = radau_c[k] * h
        for i in range(previous.shape[1]):
            out[k, i] = 0.0
        for a in range(3):
            basis = 1.0
            for b in range(3):
                if a != b:
                    na = (radau_c[a] - 1.0) * h_prev
                    nb = (radau_c[b] - 1.0) * h_prev
                    basis *= (tau - nb) / (na - nb)
            for i in range(previous.shape[1]):
                out[k, i] += basis * previous[a, i]
        for i in range(previous.shape[1]):
            out[k, i] = max(out[k, i], 0.0)


@njit(cache=True, error_model="numpy")
def run(times, breaks, max_step, tolerance, max_iterations, q_re, q_im, y, force, radau,
        model, vehicle, stepping, geometry, outputs, stats):
    """Integrate from the initial state (q, y, force at times[0], changed in place) over
    the output times; snapshots into ``outputs`` (row 0 the initial state), per output
    interval (Newton iterations, largest final scaled correction) into ``stats``; vehicle
    (mass, stiffness, damping, constant force, wheel dofs, Hertz constant of each wheel),
    stepping (J, b, E of y' = J y + b + E F).

    Returns (status, steps, newton iterations, failing time, last correction):
    status OK, NO_CONVERGENCE or SINGULAR."""
    radau_c, radau_a, a1, c2, d3, n1, s1, s2 = radau
    (lam_re, lam_im, weight, sh_re, sh_im, rail_x, rail_phi, rail_res, knots, coef, scale,
     offset, has_profile) = model
    wheel_index, hertz = vehicle[4], vehicle[5]
    jac, bvec, evec = stepping
    x10, speed, t0, offsets = geometry[0], geometry[1], geometry[2], geometry[3]
    n = force.size
    m = lam_re.size
    d2 = jac.shape[0]
    points = 3 * n
    rows_re = np.empty((points, m))
    rows_im = np.empty((points, m))
    dx_re = np.empty((n, m))
    dx_im = np.empty((n, m))
    p_re = np.empty((3, m))
    p_im = np.empty((3, m))
    sums_free = np.empty((3, points))
    sums_flex = np.empty((3, points, points))
    v_re = np.empty((3, m))
    v_im = np.empty((3, m))
    qd_re = np.empty(m)
    qd_im = np.empty(m)
    qdd_re = np.empty(m)
    qdd_im = np.empty(m)
    work = (rows_re, rows_im, dx_re, dx_im, qd_re, qd_im, qdd_re, qdd_im)
    _snapshot(0, times[0], q_re, q_im, y, force, model, vehicle, geometry, work,
              outputs)

    x = np.empty(points)
    dofs = np.empty((points, 4), dtype=np.int64)
    nw = np.empty((points, 4))
    dnw = np.empty((points, 4))
    guess = np.empty((3, n))
    for k in range(3):
        guess[k] = force
    stage_forces = np.empty((3, n))
    has_previous = False
    h_prev = 0.0
    t = times[0]
    steps = 0
    newton_total = 0
    free_rail = np.empty(points)
    flex = np.empty((points, points))
    size = 3 * d2
    slot_h = np.full(_SLOTS, np.nan)
    slot_inverse = np.empty((_SLOTS, size, size))
    slot_forced = np.empty((_SLOTS, size, points))
    next_slot = 0
    start = np.empty(size)
    unforced = np.empty(size)
    free = np.empty(points)
    compliance = np.empty((points, points))
    current = np.empty(points)
    jmat = np.empty((points, points))
    resid = np.empty((points, 1))
    for k in range(1, times.size):
        t_a = times[k - 1]
        t_b = times[k]
        sliver = 1e-3 * min(max_step, t_b - t_a)
        lo = np.searchsorted(breaks, t_a + sliver, side="right")
        hi = np.searchsorted(breaks, t_b - sliver, side="left")
        edge_count = 2 + max(hi - lo, 0)
        edges = np.empty(edge_count)
        edges[0] = t_a
        for e in range(lo, hi):
            edges[1 + e - lo] = breaks[e]
        edges[edge_count - 1] = t_b
        iterations = 0
        worst = 0.0
        for e in range(edge_count - 1):
            e0 = edges[e]
            e1 = edges[e + 1]
            count = max(1, math.ceil((e1 - e0) / max_step - 1e-9))
            for j in range(count):
                end = e1 if j + 1 == count else e0 + (e1 - e0) * (j + 1) / count
                h = end - t
                if has_previous:
                    _extrapolate(radau_c, h_prev, stage_forces, h, guess)
                # ---- one Radau IIA step of size h
                for s in range(3):
                    ts = t + h * radau_c[s]
                    for i in range(n):
                        x[s * n + i] = x10 + speed * (ts - t0) + offsets[i]
                _locate(rail_x, rail_phi, x, dofs, nw, dnw)
                _rows(sh_re, sh_im, dofs, nw, rows_re, rows_im)
                _stage_factors(h, lam_re, lam_im, a1, c2, d3, p_re, p_im)
                if n == 2:
                    _reductions2_r01(rows_re, rows_im, q_re, q_im, weight, p_re, p_im,
                                     sums_free, sums_flex)
                    _reductions2_r2(rows_re, rows_im, q_re, q_im, weight, p_re, p_im, sums_free,
                                    sums_flex)
                else:
                    for r in range(3):
                        for kk in range(m):
                            v_re[r, kk] = weight[kk] * p_re[r, kk]
                            v_im[r, kk] = weight[kk] * p_im[r, kk]
                    _reductions(n, rows_re, rows_im, weight, q_re, q_im, p_re, p_im, v_re,
                                v_im, sums_free, sums_flex)
                for a in range(points):
                    sa = a // n
                    free_rail[a] = (sums_free[0, a] + s1[sa] * sums_free[1, a]
                                    + s2[sa] * sums_free[2, a])
                    for b in range(a, points):
                        sb = b // n
                        f0 = sums_flex[0, a, b]
                        f1 = sums_flex[1, a, b]
                        ab = radau_a[sa, sb] * f0 + n1[sa, sb] * f1
                        ba = radau_a[sb, sa] * f0 + n1[sb, sa] * f1
                        if sa == sb:
                            f2 = d3 * sums_flex[2, a, b]
                            ab += f2
                            ba += f2
                            res = _residual(rail_res, dofs[a], nw[a], dofs[b], nw[b])
                            flex[a, b] = h * ab + res
                            flex[b, a] = h * ba + _residual(rail_res, dofs[b], nw[b], dofs[a],
                                                            nw[a])
                        else:
                            flex[a, b] = h * ab
                            flex[b, a] = h * ba
                # vehicle stage equations: (I - h A (x) J) Y = 1 (x) y0 + h (A 1) (x) b
                #                                              + h (A (x) E) F
                # Y = inverse (1 (x) y0 + h (A 1) (x) b) + forced F: the inverse and the
                # forced part depend on h alone (kept for the last _SLOTS step sizes)
                slot = -1
                for c in range(_SLOTS):
                    if slot_h[c] == h:
                        slot = c
                        break
                if slot < 0:
                    system = np.empty((size, size))
                    rhs = np.zeros((size, size + points))
                    for s in range(3):
                        for r in range(d2):
                            row = s * d2 + r
                            rhs[row, row] = 1.0
                            for col in range(3):
                                for c in range(d2):
                                    system[row, col * d2 + c] = (
                                        (1.0 if (col == s and c == r) else 0.0)
                                        - h * radau_a[s, col] * jac[r, c])
                                for i in range(n):
                                    rhs[row, size + col * n + i] = h * radau_a[s, col] * \
                                        evec[r, i]
                    solution, ok = _solve(system, rhs)
                    if not ok:
                        return SINGULAR, steps, newton_total, t, 0.0
                    slot = next_slot
                    next_slot = (next_slot + 1) % _SLOTS
                    slot_h[slot] = h
                    slot_inverse[slot] = solution[:, :size]
                    slot_forced[slot] = solution[:, size:]
                inverse = slot_inverse[slot]
                forced = slot_forced[slot]
                for s in range(3):
                    arow = radau_a[s, 0] + radau_a[s, 1] + radau_a[s, 2]
                    for r in range(d2):
                        start[s * d2 + r] = y[r] + h * arow * bvec[r]
                for r in range(size):
                    value = 0.0
                    for c in range(size):
                        value += inverse[r, c] * start[c]
                    unforced[r] = value
                # Newton iteration on the stage forces (solve_contact_forces)
                for s in range(3):
                    for i in range(n):
                        a = s * n + i
                        wheel = s * d2 + wheel_index[i]
                        irr = 0.0
                        if has_profile:
                            irr = _spline(knots, coef, scale, offset, x[a], 0)
                        free[a] = unforced[wheel] - free_rail[a] - irr
                        for b in range(points):
                            compliance[a, b] = forced[wheel, b] - flex[a, b]
                for s in range(3):
                    for i in range(n):
                        current[s * n + i] = max(guess[s, i], 0.0)
                converged = False
                scaled = math.inf
                its = 0
                for it in range(1, max_iterations + 1):
                    its = it
                    for a in range(points):
                        c = free[a]
                        for b in range(points):
                            c += compliance[a, b] * current[b]
                        cp = max(c, 0.0)
                        ch = hertz[a % n]
                        root = math.sqrt(cp)
                        resid[a, 0] = current[a] - ch * cp * root
                        tangent = 1.5 * ch * root
                        for b in range(points):
                            jmat[a, b] = (1.0 if a == b else 0.0) - tangent * compliance[a, b]
                    correction, ok = _solve(jmat, resid)
                    if not ok:
                        return SINGULAR, steps, newton_total, t, 0.0
                    biggest = 0.0
                    for a in range(points):
                        current[a] = max(current[a] - correction[a, 0], 0.0)
                        biggest = max(biggest, abs(correction[a, 0]))
                    scaled = biggest / tolerance
                    if scaled <= 1.0:
                        converged = True
                        break
                if not converged:
                    return NO_CONVERGENCE, steps, newton_total, t, scaled * tolerance
                for s in range(3):
                    for i in range(n):
                        stage_forces[s, i] = current[s * n + i]
                _advance(q_re, q_im, rows_re, rows_im, stage_forces, p_re, p_im, h, n,
                         s1[2], s2[2], radau_a[2], n1[2], d3)
                for r in range(d2):
                    value = unforced[2 * d2 + r]
                    for b in range(points):
                        value += forced[2 * d2 + r, b] * current[b]
                    y[r] = value
                for i in range(n):
                    force[i] = stage_forces[2, i]
                t = end
                h_prev = h
                has_previous = True
                steps += 1
                iterations += its
                worst = max(worst, scaled)
        newton_total += iterations
        stats[k - 1, 0] = iterations
        stats[k - 1, 1] = worst
        _snapshot(k, t, q_re, q_im, y, force, model, vehicle, geometry, work,
                  outputs)
    return OK, steps, newton_total, t, 0.0
