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

It then times the master alone on the pure-Python linear pair of the tests (Newton, an output
at every 1 ms step, as the paper case); ``--master-only`` times only that (use ``--revision``
to compare with another commit, e.g. the one before a change).

``--paper`` times only the paper case's co-simulation loop (the project's FMUs, Newton
'auto', ``--stop`` default 0.1 s), the orchestrator of ``--revision`` against this tree's,
alternating in one process, results compared bit for bit.

``--coupling`` instead compares coupling strategies on the CI railway case
(``ci-stiff-irregular``, bench_coupling_newton.py's set-up and accuracy measures against the
tight monolithic reference) and on a train (``--wheels``, bench_train_wheels.py's case):
IQN-ILS, Newton with jacobian_interval 1, 2, 5, 20, the extrapolation orders 0 and 1, and the
coupling tolerance's rtol loosened to 1e-5 and 1e-4; printed per variant: passes and CPU time
per step, the first pass's scaled residual (max |G(x) - x| / tolerance over the tear
variables, quantiles over the steps: how far the prediction is from converged), the force
error and the comparison quantities against the reference, and the largest force difference
from the default run.

    python benchmarks/bench_master_pass.py --coupling [--wheels 16]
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


def _linear_run(master_module, api, settings, connections, stop: float):
    sys.path.insert(0, str(ROOT / "tests"))
    from fmus_oscillator.linear_fakes import linear_pair

    master = master_module.Master(
        list(linear_pair()), connections, settings.StepControl(max_step=1e-3),
        settings.CouplingSettings(acceleration="newton"), stop_time=stop,
        output_interval=1e-3, records=[("a", "y1"), ("b", "u2")])
    try:
        return api.run_master(master).result()
    finally:
        master.close()


def master_overhead(revision: str, repeats: int, stop: float) -> None:
    """The master alone: the linear pair of tests/fmus_oscillator/linear_fakes.py (pure-Python
    slaves that declare their step Jacobians: Newton, as the paper case), 1 ms steps with an
    output at every step (as the paper case), old (`revision`) against new, interleaved."""
    import numpy as np
    from railcosim_orchestrator import api, connections, master, settings

    with tempfile.TemporaryDirectory(prefix="bench_master_pass_") as temp:
        _old_package(revision, Path(temp), "orchestrator", "railcosim_orchestrator_old")
        old = {name: importlib.import_module(f"railcosim_orchestrator_old.{name}")
               for name in ("api", "connections", "master", "settings", "teardown")}
        atexit.unregister(old["teardown"].finalize_loaded_pythonfmu)
        variants = {"old": (old["master"], old["api"], old["settings"], old["connections"]),
                    "new": (master, api, settings, connections)}
        best = {name: float("inf") for name in variants}
        results = {}
        for _ in range(repeats):
            for name, (m, a, s, c) in variants.items():
                loop = [c.Connection("a", "y1", "b", "y1"), c.Connection("a", "y2", "b", "y2"),
                        c.Connection("b", "u1", "a", "u1"), c.Connection("b", "u2", "a", "u2")]
                start = time.perf_counter()
                results[name] = _linear_run(m, a, s, loop, stop)
                best[name] = min(best[name], time.perf_counter() - start)
        one, two = results["old"], results["new"]
        if not (np.array_equal(one.values, two.values) and np.array_equal(one.time, two.time)
                and all(np.array_equal(one.steps[k], two.steps[k], equal_nan=True)
                        for k in one.steps)):
            raise SystemExit("old and new results differ")
        steps = len(two.time) - 1
        passes = float(np.sum(two.steps["total_iterations"]))
        print(f"linear pair (pure-Python slaves, Newton), {stop:g} s at 1 ms: {steps} steps, "
              f"{passes / steps:.3f} passes per step; results bit-identical (old at {revision})")
        for name in variants:
            print(f"  {name}: {best[name] / steps * 1e6:.1f} us per step (best of {repeats})")


def paper_loop(revision: str, repeats: int, stop: float) -> None:
    """The paper case (bench_speed.py's `paper`: Newton 'auto', the project's FMUs built into
    a temporary folder) run by the orchestrator of `revision` and by this tree's, alternating
    in one process; the co-simulation loop alone is timed (run_master, from the end of the
    initialisation), each figure the best of the repeats; results and step statistics are
    compared bit for bit."""
    import dataclasses

    import numpy as np
    from railcosim_orchestrator import api
    from railcosim_orchestrator.case import load_case

    sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_speed

    with tempfile.TemporaryDirectory(prefix="bench_master_pass_") as temp:
        folder = Path(temp)
        _old_package(revision, folder, "orchestrator", "railcosim_orchestrator_old")
        old_api = importlib.import_module("railcosim_orchestrator_old.api")
        old_case = importlib.import_module("railcosim_orchestrator_old.case")
        old_teardown = importlib.import_module("railcosim_orchestrator_old.teardown")
        atexit.unregister(old_teardown.finalize_loaded_pythonfmu)
        case_file = bench_speed._case_file(folder, "paper")
        variants = {"old": (old_api, old_case), "new": (api, importlib.import_module(
            "railcosim_orchestrator.case"))}
        best = {name: float("inf") for name in variants}
        results = {}
        loops: dict[str, float] = {}
        for name, (a, _) in variants.items():
            run_master = a.run_master

            def timed(*args, run_master=run_master, name=name, **kwargs):
                start = time.perf_counter()
                try:
                    return run_master(*args, **kwargs)
                finally:
                    loops[name] = time.perf_counter() - start

            a.run_master = timed
        for _ in range(repeats + 1):  # the first round warms up (numba's first load)
            for name, (a, c) in variants.items():
                case = dataclasses.replace(c.load_case(case_file), stop_time=stop)
                results[name] = a.run_case(case, output_dir=None, progress=False)
                best[name] = min(best[name], loops[name]) if _ else best[name]
        one, two = results["old"], results["new"]
        if not (np.array_equal(one.values, two.values) and np.array_equal(one.time, two.time)
                and all(np.array_equal(one.steps[k], two.steps[k], equal_nan=True)
                        for k in one.steps)):
            raise SystemExit("old and new results differ")
        del load_case
        steps = len(two.time) - 1
        print(f"paper case, {stop:g} s at 0.1 ms: {steps} steps, {two.mean_iterations:.3f} "
              f"passes per step; results bit-identical (old at {revision})")
        for name in variants:
            print(f"  {name}: {best[name] / steps * 1e6:.1f} us per step (loop only, best of "
                  f"{repeats})")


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


def accelerator_updates(revision: str, repeats: int) -> None:
    """IQN-ILS and Newton (JacobianIQN) updates of the previous revision against the current
    on the same sequence: 4 unknowns (as the paper case: 2 wheels' x and force), a linear pass
    map of contraction 0.3, three passes per step, 2 steps' secant pairs reused."""
    import types

    import numpy as np
    from railcosim_orchestrator import acceleration

    source = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{revision}:orchestrator/acceleration.py"],
        capture_output=True, check=True, text=True).stdout
    old = types.ModuleType("acceleration_old")
    exec(compile(source, "acceleration_old.py", "exec"), old.__dict__)
    rng = np.random.default_rng(1)
    a = rng.normal(size=(4, 4))
    a *= 0.3 / max(abs(np.linalg.eigvals(a)))
    steps = [rng.normal(size=4) * 1e3 for _ in range(200)]

    def replay(module, name: str) -> tuple[float, list]:
        accelerator = module.make_accelerator(name, 0.5, 2)
        outputs, elapsed = [], 0.0
        for b in steps:
            accelerator.start_step()
            if name == "newton":
                accelerator.set_jacobian(a, True)
            x = np.zeros(4)
            for _ in range(2):
                image = a @ x + b
                start = time.perf_counter()
                x = accelerator.update(x, image)
                elapsed += time.perf_counter() - start
                outputs.append(x)
            accelerator.accept_step()
        return elapsed / (2 * len(steps)), outputs

    print("accelerator updates (4 unknowns, 2 per step, reuse 2):")
    for name in ("iqn-ils", "newton"):
        best = [float("inf"), float("inf")]
        results = [[], []]
        for _ in range(repeats):
            for k, module in enumerate((old, acceleration)):
                cost, results[k] = replay(module, name)
                best[k] = min(best[k], cost)
        same = all(np.array_equal(p, q) for p, q in zip(*results, strict=True))
        if not same:
            raise SystemExit(f"{name}: old and new updates differ")
        print(f"  {name}: old {best[0] * 1e6:.1f} us, new {best[1] * 1e6:.1f} us per update "
              "(iterates bit-identical)")


class _FirstPass:
    """Scaled residual of the first pass of every step attempt, recorded on Master."""

    def __init__(self) -> None:
        self.residuals: list[float] = []
        self._pending = False

    def install(self, patch) -> None:
        import numpy as np
        from railcosim_orchestrator.master import Master

        predict, evaluate, record = Master._predict, Master._evaluate, self

        def predicted(master, t_end):
            record._pending = True
            return predict(master, t_end)

        def evaluated(master, t, h, guess, jacobian=None):
            fresh, who = evaluate(master, t, h, guess, jacobian)
            if record._pending and fresh is not None:
                record._pending = False
                tear = master._tear
                x, image = guess[tear], fresh[tear]
                start = np.abs(master.values[tear])
                tolerance = master._atol + master._rtol * np.maximum(
                    start, np.maximum(np.abs(x), np.abs(image)))
                record.residuals.append(float(np.max(np.abs(image - x) / tolerance)))
            return fresh, who

        patch(Master, "_predict", predicted)
        patch(Master, "_evaluate", evaluated)


def _patched(pairs):
    """Context: setattr(owner, name, value) for the pairs installed, undone at the end."""
    import contextlib

    @contextlib.contextmanager
    def context():
        saved = []

        def patch(owner, name, value):
            saved.append((owner, name, getattr(owner, name)))
            setattr(owner, name, value)

        try:
            for install in pairs:
                install(patch)
            yield
        finally:
            for owner, name, value in reversed(saved):
                setattr(owner, name, value)

    return context()


VARIANTS = [  # label, acceleration, jacobian_interval, extrapolation_order, rtol
    ("IQN-ILS", "iqn-ils", 1, 2, 1e-6),
    ("newton", "newton", 1, 2, 1e-6),
    ("newton, interval 2", "newton", 2, 2, 1e-6),
    ("newton, interval 5", "newton", 5, 2, 1e-6),
    ("newton, interval 20", "newton", 20, 2, 1e-6),
    ("IQN-ILS, order 1", "iqn-ils", 1, 1, 1e-6),
    ("newton, order 1", "newton", 1, 1, 1e-6),
    ("newton, order 0", "newton", 1, 0, 1e-6),
    ("IQN-ILS, rtol 1e-5", "iqn-ils", 1, 2, 1e-5),
    ("newton, rtol 1e-5", "newton", 1, 2, 1e-5),
    ("IQN-ILS, rtol 1e-4", "iqn-ils", 1, 2, 1e-4),
    ("newton, rtol 1e-4", "newton", 1, 2, 1e-4),
]
EXTRA = [  # --extra: tolerances far above the default, and the corrected predictor
    ("IQN-ILS", "iqn-ils", 1, 2, 1e-6),
    ("newton, corrected predictor", "newton", 1, -2, 1e-6),
    ("IQN-ILS, corrected predictor", "iqn-ils", 1, -2, 1e-6),
    ("newton, rtol 1e-3", "newton", 1, 2, 1e-3),
    ("IQN-ILS, rtol 1e-3", "iqn-ils", 1, 2, 1e-3),
    ("newton, rtol 1e-2", "newton", 1, 2, 1e-2),
    ("IQN-ILS, rtol 1e-2", "iqn-ils", 1, 2, 1e-2),
]
"""Extrapolation order -2: order 2 plus the last accepted step's prediction error (the
accepted values less their prediction), to first order the Jacobian-based correction
-(J - I)^-1 r0 of the previous step's first-pass residual r0 (G linear: r0 = (J - I)(P - x*)).
"""


class _CorrectedPredictor:
    """The quadratic prediction plus the previous step's prediction error (EXTRA, order -2)."""

    def __init__(self) -> None:
        self._error = None
        self._prediction = None

    def install(self, patch) -> None:
        from railcosim_orchestrator.master import Master

        predict, accept, record = Master._predict, Master._accept, self

        def predicted(master, t_end):
            base = predict(master, t_end)
            record._prediction = base
            return base if record._error is None else base + record._error

        def accepted(master, t, h, values, *args, **kwargs):
            if record._prediction is not None:
                record._error = values - record._prediction
            return accept(master, t, h, values, *args, **kwargs)

        patch(Master, "_predict", predicted)
        patch(Master, "_accept", accepted)


def _quantiles(values) -> str:
    import numpy as np

    q = np.quantile(values, [0.1, 0.5, 0.9, 1.0])
    return " / ".join(f"{v:.3g}" for v in q)


def coupling_study(wheels: list[int], warm_up: int, steps: int, extra: bool) -> None:
    import dataclasses

    import numpy as np

    sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_coupling_newton as newton
    from railcosim_orchestrator.api import run_case, run_master
    from railcosim_orchestrator.case import load_case
    from railcosim_orchestrator.recording import Recorder

    from railcosim.build.fmubuild import build_project_fmu
    from railcosim.reference import load_reference_case, solve_monolithic
    from railcosim.reference.metrics import relative_differences, series_error, summary
    from railcosim.reference.monolithic import MonolithicSettings, load_model

    with tempfile.TemporaryDirectory(prefix="bench_master_pass_") as temp:
        work = Path(temp)
        fmus = {"vehicle": build_project_fmu("vehicle", work),
                "track": build_project_fmu("track_ground", work)}
        files = {}
        variants = EXTRA if extra else VARIANTS
        for rtol in sorted({v[4] for v in variants}):
            (work / f"{rtol:g}").mkdir()
            files[rtol] = newton._case_file(work / f"{rtol:g}", "ci", fmus, rtol)
        reference_case = load_reference_case(files[1e-6])
        reference = solve_monolithic(reference_case, MonolithicSettings(max_step=2.5e-5),
                                     model=load_model(reference_case), write_mat=False)
        lead_in = min(newton.LEAD_IN, float(reference.time[-1]) / 4)
        ref_summary = summary(reference, lead_in=lead_in)
        print("\nci-stiff-irregular (30 bays, 0.16 s, 1e-4 s): first-pass residual quantiles "
              "10/50/90/100 % (1 = converged), accuracy vs the monolithic reference\n")
        print("| variant | passes/step | CPU ms/step | first-pass residual | force error | "
              "peak force | peak rail z | peak sleeper a | vs IQN-ILS (N) |")
        print("|---|---|---|---|---|---|---|---|---|")
        base = None
        for label, method, interval, order, rtol in variants:
            case = load_case(files[rtol])
            case = dataclasses.replace(case, settings=dataclasses.replace(
                case.settings, acceleration=method, jacobian_interval=interval,
                extrapolation_order=abs(order)))
            first = _FirstPass()
            # the corrected predictor is installed first: the first pass sees its prediction
            installs = [_CorrectedPredictor().install] if order < 0 else []
            with _patched([*installs, first.install]):
                cpu = time.process_time()
                result = run_case(case, output_dir=None, progress=False)
                cpu = time.process_time() - cpu
            count = len(result.steps["step"])
            error = max(series_error(result, reference, n, lead_in) for n in newton.FORCES)
            d = relative_differences(summary(result, lead_in=lead_in), ref_summary)
            base = base or result
            between = max(float(np.max(np.abs(result[n] - base[n]))) for n in newton.FORCES)
            print(f"| {label} | {np.mean(result.steps['total_iterations']):.2f} | "
                  f"{1e3 * cpu / count:.2f} | {_quantiles(first.residuals)} | {error:.2e} | "
                  f"{d['peak_force']:+.1e} | {d['peak_rail_displacement']:+.1e} | "
                  f"{d['peak_sleeper_acceleration']:+.1e} | {between:.2g} |", flush=True)
        for n in [] if extra else wheels:
            print(f"\ntrain of {n} wheels (bench_train_wheels.py's case, 100 bays, smooth), "
                  f"{steps} steps timed after {warm_up}\n")
            print("| variant | passes/step | CPU ms/step | first-pass residual | "
                  "force difference from IQN-ILS (N) |")
            print("|---|---|---|---|---|")
            forces = {}
            for label, method, interval, _order, _rtol in VARIANTS[:5]:
                master = newton._train_master(n, (warm_up + steps) * 1e-4, work, method)
                master.settings = dataclasses.replace(master.settings,
                                                      jacobian_interval=interval)
                first = _FirstPass()
                try:
                    recorder = Recorder()
                    run_master(master, until=warm_up * 1e-4, recorder=recorder)
                    done = len(recorder.result().steps["step"])
                    first.residuals.clear()
                    with _patched([first.install]):
                        cpu = time.process_time()
                        run_master(master, recorder=recorder)
                        cpu = time.process_time() - cpu
                    result = recorder.result()
                    passes = np.asarray(result.steps["total_iterations"][done:])
                    names = [x for x in master.interface_names if x.endswith(".force")]
                    forces[label] = np.array([result[x] for x in names])
                finally:
                    master.close()
                difference = float(np.max(np.abs(forces[label] - forces["IQN-ILS"])))
                print(f"| {label} | {passes.mean():.2f} | {1e3 * cpu / len(passes):.2f} | "
                      f"{_quantiles(first.residuals)} | {difference:.2g} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--stop", type=float, default=1.0, help="simulated seconds")
    parser.add_argument("--revision", default="3eb50f0", help="git revision of 'old'")
    parser.add_argument("--master-only", action="store_true",
                        help="only the master's own cost (the linear pair, old against new)")
    parser.add_argument("--paper", action="store_true",
                        help="only the paper case's loop, old against new (--stop default 0.1)")
    parser.add_argument("--coupling", action="store_true",
                        help="compare coupling strategies on the railway cases instead")
    parser.add_argument("--wheels", type=int, nargs="*", default=[16])
    parser.add_argument("--warm-up", type=int, default=50)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--extra", action="store_true",
                        help="with --coupling: the loose tolerances and the corrected predictor")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    if args.coupling:
        coupling_study(args.wheels, args.warm_up, args.steps, args.extra)
        return
    if args.master_only:
        master_overhead(args.revision, args.repeats, args.stop)
        return
    if args.paper:
        paper_loop(args.revision, args.repeats, args.stop if args.stop != 1.0 else 0.1)
        return
    master_loop(args.revision, args.repeats, args.stop)
    master_overhead(args.revision, args.repeats, args.stop)
    glue_calls(args.revision, args.repeats)
    accelerator_updates(args.revision, args.repeats)


if __name__ == "__main__":
    main()
