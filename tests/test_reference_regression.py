"""Regression against stored reference results (tests/data/reference, produced by
make_reference_data.py there; its README gives the case and the tolerances)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from railcosim_orchestrator.recording import read_csv_result

# slow: both reference solvers on the CI case
pytestmark = pytest.mark.slow

DATA = Path(__file__).parent / "data" / "reference"


def _maker():
    spec = importlib.util.spec_from_file_location("make_reference_data",
                                                  DATA / "make_reference_data.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("method", ["monolithic", "unreduced"])
def test_reference_solution_equals_the_stored_one(method, track_cache_root):
    """Each column within 1e-6 of its peak (round-off of other BLAS/LAPACK builds is far
    below; any change of model or solver far above, see the data README)."""
    from railcosim.reference import solve_monolithic, solve_unreduced
    from railcosim.reference.monolithic import MonolithicSettings
    from railcosim.reference.unreduced import UnreducedSettings

    maker = _maker()
    case = maker.regression_case(track_cache_root / "modal")
    if method == "monolithic":
        run = solve_monolithic(case, MonolithicSettings(max_step=maker.MONOLITHIC_STEP),
                               write_mat=False)
    else:
        run = solve_unreduced(case, UnreducedSettings(step=maker.NEWMARK_STEP),
                              write_mat=False)
    stored = read_csv_result(DATA / method)
    assert run.result.names == stored.names
    assert np.allclose(run.time, stored.time, rtol=0, atol=1e-15)
    for j, name in enumerate(stored.names):
        expected = stored.values[:, j]
        scale = np.max(np.abs(expected))
        assert np.max(np.abs(run[name] - expected)) <= 1e-6 * scale, name
