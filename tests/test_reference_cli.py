"""`railcosim reference CASE.toml --method ...`: the same case file as `railcosim cosim`, the
same result files and column names, errors reported without a traceback."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from click.testing import CliRunner
from railcosim_orchestrator.recording import read_csv_result

from railcosim.cli import main

# slow: reference solver runs through the CLI
pytestmark = pytest.mark.slow


def _header(path):
    with open(path, newline="") as f:
        return next(csv.reader(f))


@pytest.fixture(scope="module")
def short_case(reference_study):
    """A 0.02 s version of the CI case and its co-simulation results folder."""
    path = reference_study.case_file("default", 1e-4, stop_time=0.02)
    result = CliRunner().invoke(main, ["cosim", str(path), "-o", str(path.parent / "cosim"),
                                       "--no-progress"])
    assert result.exit_code == 0, result.output
    return path, path.parent / "cosim"


@pytest.mark.parametrize("method,step", [("monolithic", "5e-5"), ("unreduced", "1e-5")])
def test_reference_command_writes_the_cosimulation_format(short_case, method, step):
    """results.csv and steps.csv have the co-simulation's header (same interface and probe
    columns, same order), the same output times, and values that a user can compare directly:
    contact forces within 0.5 % of the co-simulation's peak (a 0.02 s run from statics)."""
    case, cosim_dir = short_case
    out = case.parent / method
    result = CliRunner().invoke(main, ["reference", str(case), "--method", method, "-o",
                                       str(out), "--step", step])
    assert result.exit_code == 0, result.output
    assert f"results in {out}" in result.output
    assert _header(out / "results.csv") == _header(cosim_dir / "results.csv")
    assert _header(out / "steps.csv") == _header(cosim_dir / "steps.csv")
    # [output].mat of the case is honoured as by the co-simulation (false here)
    assert (out / "results.mat").exists() == (cosim_dir / "results.mat").exists()
    ours, theirs = read_csv_result(out), read_csv_result(cosim_dir)
    assert np.allclose(ours.time, theirs.time, rtol=0, atol=1e-12)
    for i in (1, 2):
        name = f"vehicle.contact[{i}].force"
        scale = np.max(np.abs(theirs[name]))
        assert np.max(np.abs(ours[name] - theirs[name])) <= 5e-3 * scale


def test_reference_command_reports_problems(reference_study, tmp_path):
    """An unknown track parameter and a bad method are reported, exit status 1 / 2, no
    traceback."""
    text = reference_study.case_file("default", 1e-4, stop_time=0.02).read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("bays = 30,", "bays = 30, bogus_stiffness = 1.0,"))
    result = CliRunner().invoke(main, ["reference", str(bad)])
    assert result.exit_code == 1
    assert "bogus_stiffness" in result.output and "Traceback" not in result.output
    result = CliRunner().invoke(main, ["reference", str(bad), "--method", "fast"])
    assert result.exit_code == 2
    # --kernel belongs to the monolithic method only
    good = reference_study.case_file("default", 1e-4, stop_time=0.02)
    result = CliRunner().invoke(main, ["reference", str(good), "--method", "unreduced",
                                       "--kernel", "numpy"])
    assert result.exit_code == 2
    assert "--kernel numpy: only for --method monolithic" in result.output
