"""Static checks of the code base: ruff finds nothing and mypy reports no error.

The packages mypy checks and its settings live in one place, the ``[tool.mypy]`` section of
pyproject.toml (``packages = [...]``); these tests name no package themselves.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = ROOT / "pyproject.toml"


def test_ruff_finds_nothing():
    """`ruff check` over the repository with the pyproject rules: exit status 0."""
    done = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", str(ROOT)],
                          cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, f"ruff findings:\n{done.stdout}{done.stderr}"


def _import_tree(folder: Path) -> Path:
    """A folder in which the installed import names are the source folders (symlinks after
    pyproject's package-dir, e.g. railcosim_fmus -> fmus): mypy finds modules by their paths
    and cannot follow setuptools' editable-install import hook."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    mapping = tomllib.loads(PYPROJECT.read_text())["tool"]["setuptools"]["package-dir"]
    for name, source in {**mapping, "railcosim": "railcosim"}.items():
        (folder / name).symlink_to(ROOT / source, target_is_directory=True)
    return folder


# slow: a cold mypy run (no .mypy_cache) over all packages takes about 15 s
@pytest.mark.slow
def test_mypy_reports_no_error(tmp_path, monkeypatch):
    """mypy with the pyproject configuration (its package list, default strictness): exit
    status 0, i.e. no error in any checked package."""
    from mypy import api  # in the test extra: missing mypy fails here, it is not skipped

    tree = _import_tree(tmp_path)
    monkeypatch.chdir(tree)  # module paths (explicit_package_bases) are relative to this tree
    report, errors, status = api.run(["--config-file", str(PYPROJECT),
                                      "--cache-dir", str(tmp_path / ".mypy_cache")])
    assert status == 0, f"mypy exit status {status}:\n{report}{errors}"
