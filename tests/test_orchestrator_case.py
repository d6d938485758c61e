"""TOML case files and the `railcosim cosim` command."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from click.testing import CliRunner
from fmus_oscillator.reference import TwoMassOscillator
from railcosim_orchestrator.api import run_case
from railcosim_orchestrator.case import load_case
from railcosim_orchestrator.errors import CaseError
from scipy.io import loadmat

from railcosim.cli import main

OSCILLATOR = TwoMassOscillator().released_in_first_mode()


def write_case(path, fmus, extra=""):
    first = OSCILLATOR.start_values()
    text = f"""
[simulation]
stop_time = 0.2

[step]
max_step = 1.0e-3
min_step = 1.0e-5

[coupling]
acceleration = "iqn-ils"
interface = ["coupling.*"]

[[coupling.tolerance]]
unit = "N"
atol = 1.0e-6
rtol = 1.0e-7

[[fmu]]
name = "mass1"
path = "{fmus['mass1']}"
parameters = {{ initial_position = {first['mass1']['initial_position']!r} }}

[[fmu]]
name = "mass2"
path = "{fmus['mass2']}"
parameters = {{ initial_position = {first['mass2']['initial_position']!r} }}

[output]
directory = "out"
interval = 0.05
variables = ["mass2.position"]
progress = false
{extra}
"""
    path.write_text(text)
    return path


def test_case_problems_are_all_reported(tmp_path):
    case = tmp_path / "bad.toml"
    case.write_text("""
[simulation]
start_time = 0.0

[step]
max_step = "1 ms"

[coupling]
acceleraton = "aitken"
scheme = "gs"

[[fmu]]
name = "vehicle"
path = "missing.fmu"

[output]
interval = -1.0
""")
    with pytest.raises(CaseError) as caught:
        load_case(case)
    problems = caught.value.problems
    expected = [
        "[simulation]: missing 'stop_time'",
        "[step].max_step = '1 ms': must be integer or number",
        "[coupling]: unknown key 'acceleraton'",
        "[coupling]: CouplingSettings.scheme = 'gs': must be one of",
        "FMU file",
        "[output].interval = -1.0: must be > 0",
    ]
    assert len(problems) == len(expected)
    for piece in expected:
        assert sum(piece in p for p in problems) == 1, piece
    assert str(caught.value).startswith(f"invalid case {case}")


def test_cosim_command_runs_a_case(oscillator_fmus, tmp_path):
    case = write_case(tmp_path / "oscillator.toml", oscillator_fmus)
    outcome = CliRunner().invoke(main, ["cosim", str(case)])
    assert outcome.exit_code == 0, outcome.output
    assert "200 steps to t = 0.2 s" in outcome.output
    out = tmp_path / "out"
    with open(out / "results.csv") as f:
        rows = list(csv.reader(f))
    names = rows[0]
    assert names == ["time", "mass2.coupling.force", "mass1.coupling.x", "mass1.coupling.v",
                     "mass2.position"]
    table = np.array([[float(v) for v in row] for row in rows[1:]])
    assert table[:, 0].tolist() == [0.0, 0.05, 0.1, 0.15, 0.2]  # the output interval, exactly
    exact = OSCILLATOR.positions(table[:, 0])
    assert np.max(np.abs(table[:, 2] - exact[:, 0])) < 1e-5  # m, as in the oscillator tests
    with open(out / "steps.csv") as f:
        steps = list(csv.reader(f))
    assert len(steps) == 201 and steps[0][:3] == ["step", "time", "step_size"]
    mat = loadmat(out / "results.mat")
    assert np.allclose(mat["mass2_position"].ravel(), table[:, 4], rtol=0, atol=0)

    # the same case through the Python API gives the same numbers
    result = run_case(load_case(case), output_dir=tmp_path / "api")
    assert np.array_equal(result.values, table[:, 1:])


def test_cosim_command_reports_problems_without_traceback(oscillator_fmus, tmp_path):
    case = write_case(tmp_path / "bad.toml", oscillator_fmus,
                      extra='[[connection]]\nfrom = "mass1.coupling.x"\nto = "mass2.coupling"\n')
    outcome = CliRunner().invoke(main, ["cosim", str(case)])
    assert outcome.exit_code == 1
    assert "Error: the coupled system is invalid" in outcome.output
    assert "FMU 'mass2' has no variable 'coupling'" in outcome.output
    assert "Traceback" not in outcome.output

    outcome = CliRunner().invoke(main, ["cosim", str(tmp_path / "none.toml")])
    assert outcome.exit_code == 1 and "does not exist" in outcome.output

    (tmp_path / "folder.toml").mkdir()
    outcome = CliRunner().invoke(main, ["cosim", str(tmp_path / "folder.toml")])
    assert outcome.exit_code == 2 and "is a directory" in outcome.output  # click's own check
    with pytest.raises(CaseError, match="is a folder, not a case file"):
        load_case(tmp_path / "folder.toml")

    (tmp_path / "latin1.toml").write_bytes("[simulation]\n# Lösung\n".encode("latin-1"))
    outcome = CliRunner().invoke(main, ["cosim", str(tmp_path / "latin1.toml")])
    assert outcome.exit_code == 1 and "not UTF-8 text" in outcome.output
    assert "Traceback" not in outcome.output
