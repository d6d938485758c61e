"""Rail receptance tables: compute (modal and unreduced) and write CSV (f, re, im, abs).

The physics is in ``railcosim_fmus.track_ground.receptance``; this module adds the choice of points
and the file output used by ``railcosim receptance``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from railcosim_fmus.common.errors import ParameterError
from railcosim_fmus.track_ground import TrackParameters, assemble
from railcosim_fmus.track_ground.cache import load_or_reduce
from railcosim_fmus.track_ground.modal import ModalParameters
from railcosim_fmus.track_ground.receptance import (
    modal_receptance,
    receptance_table,
    unreduced_receptance,
)

__all__ = ["ReceptancePoint", "standard_points", "compute_receptances",
           "write_receptance_csv"]

CSV_HEADER = "frequency_Hz,real_m_per_N,imag_m_per_N,abs_m_per_N"


@dataclass(frozen=True)
class ReceptancePoint:
    """A response/load pair on the rail. Attributes: name, response_x (m), load_x (m)."""

    name: str
    response_x: float
    load_x: float


def standard_points(params: TrackParameters, sleeper: int) -> list[ReceptancePoint]:
    """Point receptance above sleeper k and at the midspan after it, and the transfer
    receptance from that midspan to the sleeper."""
    xs = params.sleeper_position(sleeper)
    xm = xs + 0.5 * params.sleeper.spacing
    return [ReceptancePoint(f"point_sleeper{sleeper}", xs, xs),
            ReceptancePoint(f"point_midspan{sleeper}", xm, xm),
            ReceptancePoint(f"transfer_midspan{sleeper}_to_sleeper{sleeper}", xs, xm)]


def compute_receptances(params: TrackParameters, frequencies: np.ndarray,
                        points: list[ReceptancePoint], methods: tuple[str, ...] = ("modal",
                                                                                    "unreduced"),
                        modal: ModalParameters | None = None
                        ) -> dict[tuple[str, str], np.ndarray]:
    """Receptances (m/N, complex) keyed by (point name, method)."""
    unknown = [m for m in methods if m not in ("modal", "unreduced")]
    if unknown:
        raise ParameterError(f"receptance method(s) {unknown}: choose modal and/or unreduced")
    out: dict[tuple[str, str], np.ndarray] = {}
    if "modal" in methods:
        model, _ = load_or_reduce(params, modal)
        for p in points:
            out[(p.name, "modal")] = modal_receptance(model, frequencies, p.response_x, p.load_x)
    if "unreduced" in methods:
        system = assemble(params)
        for p in points:
            out[(p.name, "unreduced")] = unreduced_receptance(system, frequencies, p.response_x,
                                                              p.load_x)
    return out


def write_receptance_csv(path: Path, frequencies: np.ndarray, h: np.ndarray,
                         comment: str = "") -> Path:
    """Write one receptance as CSV with columns f (Hz), Re, Im, |H| (m/N)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = (f"# {comment}\n" if comment else "") + CSV_HEADER
    np.savetxt(path, receptance_table(frequencies, h), delimiter=",", header=header,
               comments="", fmt="%.10g")
    return path
