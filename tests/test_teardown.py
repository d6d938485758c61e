"""pythonfmu 0.7's teardown abort workaround (railcosim_orchestrator.teardown): processes that
load, run and free several vehicle FMU instances and exit normally, with the workaround
registered, all end cleanly, and the workaround finds the pythonfmu library that stays loaded
(the first copy cannot be unloaded) and resets its state. The abort itself is rare (a few
percent of processes or less, depending on the scenario), so benchmarks/bench_teardown_abort.py
counts it over many processes without and with the workaround; this test checks that the
workaround acts and harms nothing."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_teardown_abort import CHILD  # noqa: E402


@pytest.mark.slow
def test_processes_with_the_workaround_exit_cleanly_and_reset_the_stuck_library(vehicle_fmu):
    for _ in range(6):
        done = subprocess.run([sys.executable, "-c", CHILD, str(vehicle_fmu), "workaround", "3"],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr[-2000:]
        lines = done.stdout.splitlines()
        assert "ok" in lines
        finalized = int(next(line for line in lines if line.startswith("finalized")).split()[1])
        assert finalized >= 1  # at least the first pythonfmu copy is still loaded at exit
