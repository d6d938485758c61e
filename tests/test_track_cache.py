"""The modal cache heals (issue 16, item 2): a damaged, foreign or old-layout file is detected
by its SHA-256 digest or its stored key, reported in one line, recomputed and replaced; the
recomputed model equals the original bit for bit (the reduction is deterministic)."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
from railcosim_fmus.track_ground import MeshParameters, TrackParameters
from railcosim_fmus.track_ground.cache import (
    CacheFileError,
    cache_key,
    load,
    load_or_reduce,
    save,
)
from railcosim_fmus.track_ground.modal import ModalParameters

TRACK = TrackParameters.paper("rigid", mesh=MeshParameters(bays=4))


@pytest.fixture()
def cached(tmp_path):
    """A cache folder holding the 4-bay rigid track's model: (model, its file)."""
    model, from_cache = load_or_reduce(TRACK, directory=tmp_path)
    assert not from_cache
    return model, tmp_path / f"{cache_key(TRACK, ModalParameters())}.npz"


def _rewrite(path, change):
    """Rewrite the npz with ``change(name, bytes) -> bytes | None`` applied to its members
    (None drops the member); zip CRCs are recomputed, so only the digest can tell."""
    with zipfile.ZipFile(path) as archive:
        members = {info.filename: archive.read(info) for info in archive.infolist()}
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in members.items():
            new = change(name, data)
            if new is not None:
                archive.writestr(name, new)


def _flip_last_byte(name, data):
    return data[:-1] + bytes([data[-1] ^ 0x01]) if name == "eigenvalues.npy" else data


DAMAGES = {
    "truncated": lambda path: path.write_bytes(path.read_bytes()[: path.stat().st_size // 2]),
    "not a zip": lambda path: path.write_bytes(b"not a zip file"),
    "bit flip with a valid zip CRC": lambda path: _rewrite(path, _flip_last_byte),
    "no checksum (old layout)": lambda path: _rewrite(
        path, lambda name, data: None if name.startswith("integrity/") else data),
}


@pytest.mark.parametrize("damage", DAMAGES)
def test_a_damaged_file_is_reported_in_one_line_and_recomputed(cached, damage):
    model, path = cached
    DAMAGES[damage](path)
    with pytest.raises(CacheFileError, match=str(path)):
        load(path)
    lines: list[str] = []
    rebuilt, from_cache = load_or_reduce(TRACK, directory=path.parent, log=lines.append)
    assert not from_cache
    assert len(lines) == 1 and str(path) in lines[0] and "recomputing" in lines[0]
    assert "\n" not in lines[0]
    for name in ("eigenvalues", "weight", "rail_shapes", "rail_residual"):
        assert np.array_equal(getattr(rebuilt, name), getattr(model, name)), name
    # the file was replaced: the next run loads it, silently
    again, from_cache = load_or_reduce(TRACK, directory=path.parent, log=lines.append)
    assert from_cache and len(lines) == 1
    assert np.array_equal(again.eigenvalues, model.eigenvalues)


def test_a_file_stored_under_another_key_is_not_taken(cached, tmp_path):
    """A model copied (or renamed) to another parameter set's file name is refused by the key it
    carries, though its digest is intact."""
    model, path = cached
    softer = TrackParameters.paper("rigid", mesh=MeshParameters(bays=4, rail_elements_per_bay=2))
    other = tmp_path / f"{cache_key(softer, ModalParameters())}.npz"
    other.write_bytes(path.read_bytes())
    with pytest.raises(CacheFileError, match="holds the model of key"):
        load(other, cache_key(softer, ModalParameters()))
    assert load(path, cache_key(TRACK, ModalParameters())).n_modes == model.n_modes


def test_the_digest_covers_every_array_and_survives_a_round_trip(cached, tmp_path):
    model, _ = cached
    copy = tmp_path / "copy.npz"
    save(model, copy, key="any")
    loaded = load(copy, "any")
    assert np.array_equal(loaded.rail_shapes, model.rail_shapes)
    assert loaded.probe_x.keys() == model.probe_x.keys()
    # a probe array (not only the main ones) is covered too
    probe = next(name for name in zipfile.ZipFile(copy).namelist()
                 if name.startswith("probe_shapes/"))
    _rewrite(copy, lambda name, data: data[:-1] + bytes([data[-1] ^ 0x80])
             if name == probe else data)
    with pytest.raises(CacheFileError, match="SHA-256 does not match"):
        load(copy)
