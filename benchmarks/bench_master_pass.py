"""The master's and the FMI layer's own cost per pass and per step: previous code against current,
interleaved in one process.

The case is the two-mass oscillator of tests/fmus_oscillator (two cheap pythonfmu FMUs, 1 s at
1 ms, IQN-ILS; their physics costs a few microseconds per step), so what is timed is the
master (prediction, convergence test, accelerator, error estimate, bookkeeping, recording),
fmpy and the FMI calls through pythonfmu. "old" is the orchestrator package of a git revision
(default: the one before issue 15's master work, 3eb50f0), extracted into a temporary folder
and imported as a second package; "new" is this source tree. Both run the same FMUs in
alternating blocks; each figure is the best block of the repeats (time.perf_counter; the
machine is shared, so the best of several is the comparable figure). The results and step
statistics of both are compared bit for bit (the run stops with an error if they differ).

The FMI adapter (fmus/fmi_adapter/glue.py: the pythonfmu side of the project's FMUs) is timed
in-process: the vehicle FMU's pythonfmu class instantiated directly, its fmi2GetReal and
fmi2SetReal callbacks for the four contact variables, the per-variable path of the previous
revision against the vectorised path (the same values and log messages).

    python benchmarks/bench_master_pass.py [--repeats 5] [--stop 1.0] [--revision 3eb50f0]
"""

from __future__ import annotations

import argparse
import atexit
import importlib
import io
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]


def _old_package(revision: str, folder: Path, path: str, name: str):
    """Package `path` of git `revision` imported as `name` from `folder`."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", revision, path],
                             capture_output=True, check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(folder, filter="data")
    target = folder / name
    os.replace(folder / path, target)
    sys.path.insert(0, str(folder))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(folder))


def _oscillator_run(api, settings, fmus: dict[str, Path], stop: float):
    sys.path.insert(0, str(ROOT / "tests"))
    from fmus_oscillator.reference import TwoMassOscillator

    oscillator = TwoMassOscillator().released_in_first_mode()
    return api.run({k: str(v) for k, v in fmus.items()}, stop, settings.StepControl(1e-3),
                   settings.CouplingSettings(), interface=("coupling.*",),
                   start_values=oscillator.start_values(), records=["mass2.position"])


def master_loop(revision: str, repeats: int, stop: float) -> None:
    import numpy as np
    from railcosim_orchestrator import api, settings

    from railcosim.build.fmubuild import build_fmu

    with tempfile.TemporaryDirectory(prefix="bench_master_pass_") as temp:
        folder = Path(temp)
        old = _old_package(revision, folder, "orchestrator", "railcosim_orchestrator_old")
        old_api = importlib.import_module("railcosim_orchestrator_old.api")
        old_settings = importlib.import_module("railcosim_orchestrator_old.settings")
        old_teardown = importlib.import_module("railcosim_orchestrator_old.teardown")
        atexit.unregister(old_teardown.finalize_loaded_pythonfmu)  # the new copy's does it
        scripts = ROOT / "tests" / "fmus_oscillator"
        fmus = {"mass1": build_fmu(scripts / "osc_mass_wall.py", folder / "fmus"),
                "mass2": build_fmu(scripts / "osc_coupled_mass.py", folder / "fmus")}
        variants = {"old": (old_api, old_settings), "new": (api, settings)}
        best = {name: float("inf") for name in variants}
        results = {}
        for _ in range(repeats):
            for name, (a, s) in variants.items():
                start = time.perf_counter()
                results[name] = _oscillator_run(a, s, fmus, stop)
                best[name] = min(best[name], time.perf_counter() - start)
        one, two = results["old"], results["new"]
        same = (np.array_equal(one.values, two.values) and np.array_equal(one.time, two.time)
                and all(np.array_equal(one.steps[k], two.steps[k], equal_nan=True)
                        for k in one.steps))
        if not same:
            raise SystemExit("old and new results differ")
        steps = len(two.time) - 1
        passes = float(np.sum(two.steps["total_iterations"]))
        print(f"oscillator, {stop:g} s at 1 ms: {steps} steps, {passes / steps:.3f} passes per "
              f"step; results and step statistics bit-identical (old {old.__name__} at "
              f"{revision})")
        for name in variants:
            print(f"  {name}: {best[name]:.3f} s, {best[name] / steps * 1e6:.0f} us per step, "
                  f"{best[name] / passes * 1e6:.0f} us per pass (whole run, best of {repeats})")


def glue_calls(revision: str, repeats: int) -> None:
    sys.path.insert(0, str(ROOT / "fmus" / "vehicle"))
    import types

    from railcosim_fmus.fmi_adapter import glue
    from railcosim_vehicle_fmu import RailcosimVehicle

    source = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{revision}:fmus/fmi_adapter/glue.py"],
        capture_output=True, check=True, text=True).stdout
    old = types.ModuleType("railcosim_fmus.fmi_adapter.glue_old")
    sys.modules[old.__name__] = old  # dataclasses look their module up
    exec(compile(source.replace("from .spec import", "from railcosim_fmus.fmi_adapter.spec import"),
                 "glue_old.py", "exec"), old.__dict__)
    slave = RailcosimVehicle(instance_name="vehicle")
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    by_name = {variable.name: vr for vr, variable in slave.vars.items()}
    inputs = [by_name[f"contact[{i}].{v}"] for i in (1, 2) for v in ("rail_z", "rail_vz")]
    outputs = [by_name[f"contact[{i}].{v}"] for i in (1, 2) for v in ("x", "force")]
    values = [1e-5, 1e-3, 2e-5, 2e-3]
    calls = {
        "fmi2SetReal, 4 inputs": (
            lambda: old._set(slave, "Real", "fmi2SetReal", inputs, values),
            lambda: glue._set(slave, "Real", "fmi2SetReal", inputs, values)),
        "fmi2GetReal, 4 outputs": (
            lambda: old._get(slave, "Real", "fmi2GetReal", outputs),
            lambda: glue._get(slave, "Real", "fmi2GetReal", outputs)),
    }
    count = 20000
    print("FMI adapter (in-process, the vehicle FMU's class; old = the per-variable path, "
          "new = the vectorised one):")
    for label, pair in calls.items():
        best = [float("inf"), float("inf")]
        for _ in range(repeats):
            for k, call in enumerate(pair):
                start = time.perf_counter()
                for _ in range(count):
                    call()
                best[k] = min(best[k], (time.perf_counter() - start) / count)
        print(f"  {label}: old {best[0] * 1e6:.2f} us, new {best[1] * 1e6:.2f} us per call")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--stop", type=float, default=1.0, help="simulated seconds")
    parser.add_argument("--revision", default="3eb50f0", help="git revision of 'old'")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    master_loop(args.revision, args.repeats, args.stop)
    glue_calls(args.revision, args.repeats)


if __name__ == "__main__":
    main()
