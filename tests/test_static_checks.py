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


# slow: a cold mypy run (no .mypy_cache) over all packages takes about 15 s
@pytest.mark.slow
def test_mypy_reports_no_error(monkeypatch):
    """mypy with the pyproject configuration (its package list, default strictness): exit
    status 0, i.e. no error in any checked package."""
    from mypy import api  # in the test extra: missing mypy fails here, it is not skipped

    monkeypatch.chdir(ROOT)  # module paths (explicit_package_bases) are relative to the root
    report, errors, status = api.run(["--config-file", str(PYPROJECT)])
    assert status == 0, f"mypy exit status {status}:\n{report}{errors}"
