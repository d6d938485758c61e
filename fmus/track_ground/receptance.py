"""Rail receptance of the track-ground model, unreduced (frequency domain) and modal.

The receptance H(f) = w(response point) / F(load point) in m/N, for a harmonic vertical
force on the rail head. Point receptance: response and load at the same point; transfer
receptance: at different points. Typical points: above a sleeper and at midspan between two
sleepers (the paper's and DIFF's standard points).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from .assembly import TrackSystem
from .modal import ModalModel
from .rail import locate_on_rail, rail_shear_ratios

__all__ = ["rail_load_vector", "unreduced_receptance", "modal_receptance", "receptance_table"]


def rail_load_vector(system: TrackSystem, x: float) -> np.ndarray:
    """Consistent free-dof load vector of a unit vertical force on the rail at x (Eq. 16):
    N(x)^T on the w, theta dofs of the element containing x. Its transpose also reads the
    rail deflection w(x) from a free-dof displacement vector."""
    mesh = system.mesh
    loc = locate_on_rail(mesh.rail_x, rail_shear_ratios(system.params.rail, mesh.rail_x),
                         np.array([x], dtype=float), derivatives=False)
    e, nw = int(loc.element[0]), loc.n[0]
    full = np.array([mesh.rail_w[e], mesh.rail_theta[e], mesh.rail_w[e + 1],
                     mesh.rail_theta[e + 1]])
    f = np.zeros(system.n_dofs)
    idx = system.free_index[full]
    ok = idx >= 0
    np.add.at(f, idx[ok], nw[ok])
    return f


def unreduced_receptance(system: TrackSystem, frequencies: np.ndarray, response_x: float,
                         load_x: float) -> np.ndarray:
    """Receptance from the full FE model: solve (K + i w C - w^2 M) u = F per frequency, m/N."""
    f_load = rail_load_vector(system, load_x)
    g_resp = rail_load_vector(system, response_x)
    K, C, M = (A.tocsc() for A in (system.K, system.C, system.M))
    out = np.empty(len(frequencies), dtype=complex)
    for i, f in enumerate(np.asarray(frequencies, dtype=float)):
        w = 2 * np.pi * f
        Z = (K + 1j * w * C - w * w * M) if w > 0 else K.astype(complex)
        u = sla.splu(sp.csc_matrix(Z)).solve(f_load.astype(complex))
        out[i] = g_resp @ u
    return out


def modal_receptance(model: ModalModel, frequencies: np.ndarray, response_x: float,
                     load_x: float) -> np.ndarray:
    """Receptance from the complex modal model (with its residual flexibility), m/N."""
    return model.receptance(np.asarray(frequencies, dtype=float), model.rail_point(response_x),
                            model.rail_point(load_x))


def receptance_table(frequencies: np.ndarray, h: np.ndarray) -> np.ndarray:
    """(n, 4) array of columns f (Hz), Re H, Im H, |H| (m/N), the CSV layout."""
    f = np.asarray(frequencies, dtype=float)
    return np.column_stack([f, h.real, h.imag, np.abs(h)])
