"""Benchmark of the monolithic modal reference (issue 15): numpy path against the compiled run.

Case: ``paper-stiff-irregular`` (100 bays, stiff subsoil, default irregularity, X2000 bogie at
200 km/h, leading wheel from 9.0023 m, 0.4 s, outputs every 1e-4 s; 2,116 complex modes) or
the 30-bay CI-size variant (``--case ci30``: 0.15 s, 702 modes). Warm modal cache (reduced
first if missing, not counted). OpenBLAS single-threaded.

Runs, in this order, each timed around ``solve_monolithic(case, settings, model=model,
write_mat=False)`` (what it includes: building the solver and the step arrays, the initial
state, the run, the outputs and the Result; not: loading the modal model):

* a fresh process (spawned): numba import, kernel loaded from numba's on-disk cache (or
  compiled if cold), first run: the cost a user sees once per process;
* a fresh process with an empty numba cache (``--cold``): the cold compilation;
* in this process: the compiled run at max_step 2.5e-5 s (the tight accuracy reference) and
  1e-4 s, best of ``--repeats`` (after one warm-up run); the numpy path
  (``MonolithicSolver.run_numpy``) at 1e-4 s, once (``--numpy-tight`` also at 2.5e-5 s, and
  compares the two tight runs).

Printed: wall and CPU time, real-time factor (wall / simulated time), internal steps, Newton
iterations per step, accuracy against the tight run (largest contact-force difference / peak
after the 0.05 s lead-in; relative differences of the peak force, the peak rail displacement
above the probe sleeper and the peak sleeper acceleration), and the largest difference of the
compiled from the numpy run at 1e-4 s (relative to each history's peak).

    python benchmarks/bench_monolithic.py [--case paper|ci30] [--repeats 3] [--cold]
        [--numpy-tight] [--no-numpy]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import tempfile
import time
from pathlib import Path

FORCES = ("vehicle.contact[1].force", "vehicle.contact[2].force")
SERIES = (*FORCES, "track.probe.rail_at_sleeper.z", "track.probe.sleeper.az",
          "track.contact[1].rail_z", "track.contact[1].rail_vz")
CASES = {"paper": (0.4, 0.05), "ci30": (0.15, 0.03)}


def _case_file(work: Path, name: str) -> Path:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_speed import _case_file as write  # the same case files as bench_speed.py

    return write(work, name)


def _fresh_process(case_file: str, max_step: float, cold_cache: str | None, queue) -> None:
    """One timed first run in a new process (numba imported and the kernel loaded inside)."""
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    if cold_cache is not None:
        os.environ["NUMBA_CACHE_DIR"] = cold_cache
    from railcosim.reference import load_reference_case, solve_monolithic
    from railcosim.reference.monolithic import MonolithicSettings, load_model

    case = load_reference_case(case_file)
    model = load_model(case)
    started = time.perf_counter()
    solve_monolithic(case, MonolithicSettings(max_step=max_step), model=model, write_mat=False)
    queue.put(time.perf_counter() - started)


def _spawned(case_file: Path, max_step: float, cold_cache: str | None) -> float:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_fresh_process, args=(str(case_file), max_step, cold_cache,
                                                   queue))
    proc.start()
    wall = queue.get(timeout=1800)
    proc.join()
    return wall


class _Run:
    """A run's outputs and timing (reference.ReferenceRun-like for the metrics)."""

    def __init__(self, label, run, wall, cpu, stop):
        self.label, self.run, self.wall, self.cpu, self.stop = label, run, wall, cpu, stop
        self.time = run.time

    def __getitem__(self, name):
        return self.run[name]


def _timed(label, solve, stop, repeats):
    best = None
    for _ in range(repeats):
        cpu, wall = time.process_time(), time.perf_counter()
        run = solve()
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        if best is None or wall < best.wall:
            best = _Run(label, run, wall, cpu, stop)
    print(f"  {label}: {best.wall:.3f} s", file=sys.stderr, flush=True)
    return best


def _numpy_run(case, model, settings):
    """solve_monolithic's numpy path (what RAILCOSIM_NUMBA=0 runs)."""
    from railcosim.reference import ReferenceRun
    from railcosim.reference.monolithic import MonolithicSolver
    from railcosim.reference.outputs import OutputTable, write_results

    solver = MonolithicSolver(case, model, settings)
    snapshots, stats, totals = solver.run_numpy()
    table = OutputTable(case)
    result = write_results(table, snapshots, stats, None, False)
    return ReferenceRun("monolithic", result, snapshots, table.skipped, totals, table)


def _accuracy(row: _Run, reference: _Run, lead_in: float) -> str:
    from railcosim.reference.metrics import relative_differences, series_error, summary

    if row is reference:
        return "(reference) | 0 | 0 | 0"
    error = max(series_error(row, reference, n, lead_in) for n in FORCES)
    d = relative_differences(summary(row, lead_in=lead_in), summary(reference, lead_in=lead_in))
    return (f"{error:.2e} | {d['peak_force']:+.2e} | {d['peak_rail_displacement']:+.2e} | "
            f"{d['peak_sleeper_acceleration']:+.2e}")


def _agreement(a: _Run, b: _Run) -> float:
    import numpy as np

    worst = 0.0
    for name in SERIES:
        x, y = np.asarray(a[name]), np.asarray(b[name])
        worst = max(worst, float(np.max(np.abs(x - y)) / max(np.max(np.abs(y)), 1e-300)))
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=sorted(CASES), default="paper")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cold", action="store_true", help="also time a cold numba compilation")
    ap.add_argument("--numpy-tight", action="store_true",
                    help="also run the numpy path at max_step 2.5e-5 s (minutes)")
    ap.add_argument("--no-numpy", action="store_true", help="skip the numpy path")
    ap.add_argument("--work-dir", type=Path, default=None)
    args = ap.parse_args()
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    os.environ["OMP_NUM_THREADS"] = "1"
    work = args.work_dir or Path(tempfile.mkdtemp(prefix="bench_monolithic_"))
    work.mkdir(parents=True, exist_ok=True)
    stop, lead_in = CASES[args.case]
    case_file = _case_file(work, args.case)

    from railcosim.reference import load_reference_case, solve_monolithic
    from railcosim.reference.monolithic import MonolithicSettings, compiled_kernels, load_model

    case = load_reference_case(case_file)
    started = time.perf_counter()
    model = load_model(case)
    print(f"load: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (1, 5, 15 min) on "
          f"{os.cpu_count()} cores; {model.n_modes} modes, {stop:g} s simulated (modal model "
          f"loaded in {time.perf_counter() - started:.1f} s, not counted)")
    cold = None
    if args.cold:
        with tempfile.TemporaryDirectory(prefix="numba_cold_") as folder:
            cold = _spawned(case_file, 1e-4, folder)
    first = _spawned(case_file, 1e-4, None)
    if compiled_kernels() is None:
        raise SystemExit("numba is not available (or RAILCOSIM_NUMBA=0): nothing to compare")

    def compiled(step):
        return lambda: solve_monolithic(case, MonolithicSettings(max_step=step), model=model,
                                        write_mat=False)

    rows = [_timed("compiled 2.5e-5", compiled(2.5e-5), stop, args.repeats)]
    compiled(1e-4)()  # warm-up (first touch of the split modal arrays)
    rows.append(_timed("compiled 1e-4", compiled(1e-4), stop, args.repeats))
    numpy_rows = []
    if not args.no_numpy:
        numpy_rows.append(_timed("numpy 1e-4", lambda: _numpy_run(
            case, model, MonolithicSettings(max_step=1e-4)), stop, 1))
    if args.numpy_tight:
        numpy_rows.append(_timed("numpy 2.5e-5", lambda: _numpy_run(
            case, model, MonolithicSettings(max_step=2.5e-5)), stop, 1))
    reference = rows[0]

    print("\n| run | path | wall s | CPU s | real-time factor | internal steps | Newton its / "
          "step | force error vs tight | peak force | peak rail z | peak sleeper a |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for row in [*numpy_rows, *rows]:
        path, step = row.label.split()
        totals = row.run.totals
        steps = int(totals["internal_steps"])
        print(f"| monolithic max_step {step} s | {path} | {row.wall:.3f} | {row.cpu:.3f} | "
              f"{row.wall / stop:.2f} | {steps} | {totals['newton_iterations'] / steps:.2f} | "
              f"{_accuracy(row, reference, lead_in)} |")
    if numpy_rows:
        print(f"\ncompiled vs numpy at 1e-4 s: largest difference of {', '.join(SERIES)} "
              f"/ each one's peak: {_agreement(rows[1], numpy_rows[0]):.1e}; numpy / compiled "
              f"wall {numpy_rows[0].wall / rows[1].wall:.0f}x")
    if args.numpy_tight:
        print(f"tight runs (2.5e-5 s), compiled vs numpy: {_agreement(rows[0], numpy_rows[1]):.1e}")
    print(f"\nfirst run in a fresh process (numba import, kernel from the on-disk cache, run): "
          f"{first:.2f} s" + ("" if cold is None else
                             f"; with an empty numba cache (compilation included): {cold:.1f} s"))


if __name__ == "__main__":
    main()
