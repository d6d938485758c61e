"""Element matrices: Rayleigh-Timoshenko beam, 2-node rod, 4-node bilinear plane-strain quad;
locating points on a line of nodes and the linear interpolation along it.

Each matrix function returns dense element matrices in the element's local dof order. Sign
convention of the whole model: z (and the beam deflection w) positive downward, x along the
track, beam rotation theta = dw/dx in the Euler-Bernoulli limit (shear strain gamma = w' - theta).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "timoshenko_shape_functions",
    "timoshenko_beam",
    "rod",
    "plane_strain_elasticity",
    "quad4",
    "locate_on_line",
    "linear_interpolation",
]

# 4-point Gauss-Legendre on [0, 1]: exact for polynomials of degree 7 (products of the cubic
# beam shape functions are degree 6).
_g, _w = np.polynomial.legendre.leggauss(4)
_GAUSS_X = 0.5 * (_g + 1.0)
_GAUSS_W = 0.5 * _w


def timoshenko_shape_functions(xi: np.ndarray | float, length: float, phi: float
                               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Interdependent interpolation of a Timoshenko beam element.

    Shape functions that solve the static Timoshenko equations exactly (Friedman & Kosmatka
    1993, Computers & Structures 47:473-481), so the element is exact in statics and its
    consistent mass converges to Timoshenko theory; for phi -> 0 they are the cubic Hermite
    functions of the paper's Section 3.1.

    Args:
        xi: local coordinate(s) x / L in [0, 1].
        length: element length L, m.
        phi: 12 E I / (kappa G A L^2), dimensionless.

    Returns:
        (Nw, dNw/dx, Ntheta): arrays of shape (..., 4) for dofs (w1, theta1, w2, theta2), so
        that w(x) = Nw @ u and theta(x) = Ntheta @ u. dNw/dx is in 1/m (for the w dofs) and
        dimensionless (for the theta dofs).
    """
    xi = np.asarray(xi, dtype=float)
    L = length
    s = 1.0 / (1.0 + phi)
    x2, x3 = xi * xi, xi * xi * xi
    nw = np.stack([
        s * (2 * x3 - 3 * x2 - phi * xi + 1 + phi),
        s * L * (x3 - (2 + phi / 2) * x2 + (1 + phi / 2) * xi),
        s * (-2 * x3 + 3 * x2 + phi * xi),
        s * L * (x3 - (1 - phi / 2) * x2 - (phi / 2) * xi),
    ], axis=-1)
    dnw = np.stack([
        s * (6 * x2 - 6 * xi - phi) / L,
        s * (3 * x2 - (4 + phi) * xi + (1 + phi / 2)),
        s * (-6 * x2 + 6 * xi + phi) / L,
        s * (3 * x2 - (2 - phi) * xi - phi / 2),
    ], axis=-1)
    nt = np.stack([
        s * 6 * (x2 - xi) / L,
        s * (3 * x2 - (4 + phi) * xi + 1 + phi),
        -s * 6 * (x2 - xi) / L,
        s * (3 * x2 - (2 - phi) * xi),
    ], axis=-1)
    return nw, dnw, nt


def timoshenko_shape_second_derivative(xi: np.ndarray | float, length: float, phi: float
                                       ) -> np.ndarray:
    """d^2 Nw / dx^2 of ``timoshenko_shape_functions``, shape (..., 4), 1/m^2 and 1/m."""
    xi = np.asarray(xi, dtype=float)
    L = length
    s = 1.0 / (1.0 + phi)
    return np.stack([
        s * (12 * xi - 6) / L**2,
        s * (6 * xi - (4 + phi)) / L,
        s * (-12 * xi + 6) / L**2,
        s * (6 * xi - (2 - phi)) / L,
    ], axis=-1)


def timoshenko_beam(length: float, bending_stiffness: float, shear_stiffness: float,
                    mass_per_length: float, rotary_inertia_per_length: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Stiffness and consistent mass of a Rayleigh-Timoshenko beam element (paper Eqs. 3-4).

    K = int EI Ntheta'^T Ntheta' + kGA (Nw' - Ntheta)^T (Nw' - Ntheta) dx,
    M = int m Nw^T Nw + mu Ntheta^T Ntheta dx, integrated exactly by Gauss quadrature.

    Args:
        length: L, m. bending_stiffness: EI, N m^2. shear_stiffness: kappa G A, N.
        mass_per_length: m_r, kg/m. rotary_inertia_per_length: mu_r = rho I, kg m.

    Returns:
        (K, M), 4x4, dofs (w1, theta1, w2, theta2).
    """
    L = length
    phi = 12.0 * bending_stiffness / (shear_stiffness * L * L)
    nw, dnw, nt = timoshenko_shape_functions(_GAUSS_X, L, phi)
    # dNtheta/dx: differentiate the theta functions analytically.
    s = 1.0 / (1.0 + phi)
    xi = _GAUSS_X
    dnt = np.stack([
        s * 6 * (2 * xi - 1) / L**2,
        s * (6 * xi - (4 + phi)) / L,
        -s * 6 * (2 * xi - 1) / L**2,
        s * (6 * xi - (2 - phi)) / L,
    ], axis=-1)
    gamma = dnw - nt
    wts = _GAUSS_W * L
    K = (bending_stiffness * np.einsum("g,gi,gj->ij", wts, dnt, dnt)
         + shear_stiffness * np.einsum("g,gi,gj->ij", wts, gamma, gamma))
    M = (mass_per_length * np.einsum("g,gi,gj->ij", wts, nw, nw)
         + rotary_inertia_per_length * np.einsum("g,gi,gj->ij", wts, nt, nt))
    return K, M


def rod(length: float, axial_stiffness: float, mass_per_length: float
        ) -> tuple[np.ndarray, np.ndarray]:
    """Linear 2-node rod (paper Eq. 6): K = EA/L [[1,-1],[-1,1]], consistent M = mL/6 [[2,1],[1,2]].

    Args:
        length: m. axial_stiffness: EA, N. mass_per_length: rho A, kg/m.
    """
    k = axial_stiffness / length
    K = np.array([[k, -k], [-k, k]])
    M = mass_per_length * length / 6.0 * np.array([[2.0, 1.0], [1.0, 2.0]])
    return K, M


def plane_strain_elasticity(youngs_modulus: float, poissons_ratio: float) -> np.ndarray:
    """Plane-strain constitutive matrix D (3x3, Pa) for (eps_xx, eps_zz, gamma_xz)."""
    E, nu = youngs_modulus, poissons_ratio
    c = E / ((1 + nu) * (1 - 2 * nu))
    return c * np.array([[1 - nu, nu, 0.0], [nu, 1 - nu, 0.0], [0.0, 0.0, (1 - 2 * nu) / 2]])


def quad4(node_xz: np.ndarray, D: np.ndarray, density: float, thickness: float
          ) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear isoparametric quad (paper Eq. 7, Section 3.1), 2x2 Gauss, consistent mass.

    Args:
        node_xz: (4, 2) node coordinates (x, z) in m, counter-clockwise in the (x, z) plane as
            drawn with z downward (any consistent orientation; the Jacobian's sign is handled).
        D: (3, 3) constitutive matrix, Pa. density: kg/m^3. thickness: out-of-plane width, m.

    Returns:
        (K, M), 8x8, dofs (u1, w1, u2, w2, ..., u4, w4).
    """
    g = 1.0 / np.sqrt(3.0)
    K = np.zeros((8, 8))
    M = np.zeros((8, 8))
    signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
    for r in (-g, g):
        for s in (-g, g):
            n = 0.25 * (1 + signs[:, 0] * r) * (1 + signs[:, 1] * s)
            dn_dr = 0.25 * signs[:, 0] * (1 + signs[:, 1] * s)
            dn_ds = 0.25 * signs[:, 1] * (1 + signs[:, 0] * r)
            J = np.array([dn_dr, dn_ds]) @ node_xz
            detj = np.linalg.det(J)
            dn_dxz = np.linalg.solve(J, np.array([dn_dr, dn_ds]))
            B = np.zeros((3, 8))
            B[0, 0::2] = dn_dxz[0]
            B[1, 1::2] = dn_dxz[1]
            B[2, 0::2] = dn_dxz[1]
            B[2, 1::2] = dn_dxz[0]
            wdet = abs(detj) * thickness
            K += wdet * B.T @ D @ B
            N = np.zeros((2, 8))
            N[0, 0::2] = n
            N[1, 1::2] = n
            M += wdet * density * N.T @ N
    return K, M


def locate_on_line(node_x: np.ndarray, x: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Element and local coordinate of positions ``x`` (m) on the line of nodes ``node_x``.

    Element e spans node_x[e] to node_x[e + 1] (node_x increasing, at least two nodes) and
    xi = (x - node_x[e]) / (node_x[e + 1] - node_x[e]). A position on an inner node belongs to
    the element to its right (xi = 0), the last node to the last element (xi = 1): the element
    index is clipped to the mesh. Positions outside the nodes are not checked here (the
    callers check them with their own names); they get the end element and xi outside [0, 1].

    Returns:
        (element, xi), both of the shape of ``x``.
    """
    element = np.clip(np.searchsorted(node_x, x, side="right") - 1, 0, node_x.size - 2)
    xi = (x - node_x[element]) / (node_x[element + 1] - node_x[element])
    return element, xi


def linear_interpolation(node_x: np.ndarray, x: np.ndarray | float
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights of the linear interpolation at ``x`` (m) between the two nodes of
    ``node_x`` (m, increasing) around it: f(x) = weights @ f[nodes].

    Along the top edge of the bilinear quads (``quad4``) the FE displacement is linear between
    the nodes, so for the soil surface this is the FE field itself. The weights (1 - xi, xi)
    sum to one and reproduce any linear field exactly.

    Returns:
        (nodes, weights), each of shape ``x.shape + (2,)``: integer node indices and weights.

    Raises:
        ValueError: fewer than two nodes, or ``x`` not finite or outside [node_x[0],
            node_x[-1]].
    """
    node_x = np.asarray(node_x, dtype=float)
    if node_x.ndim != 1 or node_x.size < 2:
        raise ValueError(f"node_x has shape {node_x.shape}: linear interpolation needs at "
                         f"least two nodes")
    x = np.asarray(x, dtype=float)
    outside = ~((x >= node_x[0]) & (x <= node_x[-1]))
    if np.any(outside):
        raise ValueError(f"x = {float(x[outside].flat[0])!r} m: must lie on the nodes "
                         f"[{node_x[0]:g}, {node_x[-1]:g}] m")
    element, xi = locate_on_line(node_x, x)
    nodes = np.asarray(element)[..., None] + np.arange(2)
    weights = np.stack([1.0 - xi, xi], axis=-1)
    return nodes, weights
