"""On-disk cache of reduced modal models, keyed by a hash of everything that affects them.

The key hashes the track parameters, the modal settings and ``MODEL_VERSION`` (raise it when a
change of the assembly or of the reduction changes the result). Files live in
``$RAILCOSIM_CACHE_DIR`` if set, else in the user cache folder given by platformdirs
(``~/.cache/railcosim/modal`` on Linux), one ``<key>.npz`` each. A file that cannot be read is
recomputed and rewritten; writes go through a temporary file and an atomic rename, so that two
processes building the same model never leave a torn file.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .assembly import assemble
from .modal import ModalModel, ModalParameters, reduce
from .parameters import TrackParameters

__all__ = ["MODEL_VERSION", "cache_dir", "cache_key", "load_or_reduce", "save", "load"]

#: Bump when assembly or reduction changes results for the same parameters.
MODEL_VERSION = 3

_ARRAYS = ("eigenvalues", "weight", "rail_x", "rail_phi", "rail_shapes", "rail_residual")
_SCALARS = ("n_dofs", "n_real_modes", "n_soil_modes", "n_below_cutoff", "n_soil_krylov",
            "soil_cutoff_used", "track_length")


def cache_dir() -> Path:
    """Folder of the modal cache (created on demand)."""
    env = os.environ.get("RAILCOSIM_CACHE_DIR")
    if env:
        return Path(env) / "modal"
    from platformdirs import user_cache_dir

    return Path(user_cache_dir("railcosim")) / "modal"


def cache_key(params: TrackParameters, modal: ModalParameters) -> str:
    """SHA-256 (first 24 hex digits) of the parameters, the modal settings and the version."""
    payload = json.dumps({"track": params.to_dict(), "modal": modal.to_dict(),
                          "version": MODEL_VERSION}, sort_keys=True, default=repr)
    return hashlib.sha256(payload.encode()).hexdigest()[:24]


def save(model: ModalModel, path: Path) -> None:
    """Write a modal model to ``path`` (.npz) atomically."""
    data: dict[str, np.ndarray] = {k: getattr(model, k) for k in _ARRAYS}
    data.update({k: np.asarray(getattr(model, k)) for k in _SCALARS})
    for group in ("probe_shapes", "probe_residual", "probe_x"):
        for name, arr in getattr(model, group).items():
            data[f"{group}/{name}"] = arr
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp.npz")
    os.close(fd)
    try:
        np.savez(tmp, **data)  # type: ignore[arg-type]  # stub: **data might fill allow_pickle
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def load(path: Path) -> ModalModel:
    """Read a modal model written by ``save``."""
    with np.load(path, allow_pickle=False) as f:
        kw: dict = {k: f[k] for k in _ARRAYS}
        for k in _SCALARS:
            kw[k] = f[k].item()
        for group in ("probe_shapes", "probe_residual", "probe_x"):
            kw[group] = {name.split("/", 1)[1]: f[name] for name in f.files
                         if name.startswith(group + "/")}
    return ModalModel(**kw)


def load_or_reduce(params: TrackParameters, modal: ModalParameters | None = None, *,
                   directory: Path | None = None) -> tuple[ModalModel, bool]:
    """The modal model for ``params``: from the cache if present, else assembled, reduced and
    stored. Returns (model, True if it came from the cache)."""
    modal = modal or ModalParameters()
    path = (directory or cache_dir()) / f"{cache_key(params, modal)}.npz"
    if path.is_file():
        try:
            return load(path), True
        except (OSError, ValueError, KeyError):
            pass  # unreadable or stale layout: rebuild it below
    model = reduce(assemble(params), modal)
    save(model, path)
    return model, False
