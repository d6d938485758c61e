"""Iterations per step and cost of the master on the two-mass oscillator benchmark FMUs.

Run: ``python benchmarks/bench_orchestrator_iterations.py`` (builds the FMUs from
tests/fmus_oscillator into a temporary folder). Prints, for each scheme and acceleration, the
mean passes over the FMUs per step (rejected attempts included), rejections, the relative
error against the analytical solution and the wall time of 1000 steps (h = 1 ms, 1 s).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from railcosim_orchestrator import CouplingSettings, StepControl, StepSizeTooSmallError, run

from railcosim.build.fmubuild import build_fmu

TESTS = Path(__file__).resolve().parent.parent / "tests"
sys.path.insert(0, str(TESTS))
from fmus_oscillator.reference import TwoMassOscillator  # noqa: E402

VARIANTS = [
    ("gauss-seidel", "iqn-ils", 0.5, 2),
    ("gauss-seidel", "iqn-ils", 0.5, 0),
    ("gauss-seidel", "aitken", 0.5, 0),
    ("gauss-seidel", "constant", 1.0, 0),
    ("jacobi", "iqn-ils", 0.5, 2),
    ("jacobi", "iqn-ils", 0.5, 0),
    ("jacobi", "aitken", 0.5, 0),
    ("jacobi", "constant", 1.0, 0),
]


def main() -> None:
    oscillator = TwoMassOscillator().released_in_first_mode()
    with tempfile.TemporaryDirectory() as folder:
        fmus = {"mass1": build_fmu(TESTS / "fmus_oscillator" / "osc_mass_wall.py", folder),
                "mass2": build_fmu(TESTS / "fmus_oscillator" / "osc_coupled_mass.py", folder)}
        print(f"{'scheme':14s} {'acceleration':10s} reuse  passes/step  rejections  "
              "rel. error  wall time")
        for scheme, acceleration, relaxation, reuse in VARIANTS:
            settings = CouplingSettings(scheme=scheme, acceleration=acceleration,
                                        initial_relaxation=relaxation, reuse_steps=reuse)
            start = time.perf_counter()
            try:
                result = run(fmus, 1.0, StepControl(1e-3), settings, interface=["coupling.*"],
                             start_values=oscillator.start_values(),
                             records=["mass2.position"])
            except StepSizeTooSmallError as error:
                print(f"{scheme:14s} {acceleration:10s} {reuse:5d}  fails at t = "
                      f"{error.time:.4g} s ({error.reason})")
                continue
            elapsed = time.perf_counter() - start
            exact = oscillator.positions(result.time)
            error = np.max(np.abs(result["mass1.coupling.x"] - exact[:, 0])) / np.max(
                np.abs(exact[:, 0]))
            print(f"{scheme:14s} {acceleration:10s} {reuse:5d}  {result.mean_iterations:11.3f}  "
                  f"{result.rejections:10d}  {error:10.2e}  {elapsed:7.2f} s")


if __name__ == "__main__":
    main()
