"""Benchmark: co-simulation against the monolithic modal and the unreduced reference, on the
paper case (100 bays, stiff subsoil, default irregularity, 200 km/h; the built-in case
``paper-stiff-irregular`` of ``railcosim run``: 0.4 s, communication step 1e-4 s, outputs
every 1e-4 s, probes at sleeper 30).

For each run: wall time, real-time factor (wall / simulated time), iterations per step
(co-simulation: passes over the FMUs per communication step; references: contact Newton
iterations per internal step), peak resident memory of the process that did it (each run in
its own spawned process), and its accuracy: the largest error of the contact-force histories
(both wheels, after a 0.05 s lead-in) relative to the peak force, against the converged
solution of the same model (modal runs against the tight monolithic run, unreduced runs
against the finest unreduced run), and the paper's comparison quantities against those
references. Then the ratios: co-simulation / monolithic (target <= 3) and unreduced /
modal at equal or better accuracy (target >= 10).

The modal model is reduced into the cache before any timing (the time is reported, not
counted). OpenBLAS runs single-threaded (OPENBLAS_NUM_THREADS=1, set before numpy loads; pass
--blas-threads to change): on this 2-core machine its threads fight with the process's own
work and a dense eigen-solve took 50 times longer with 2 threads than with 1.

    python benchmarks/bench_coupled.py [--stop-time 0.4] [--newmark-steps 2e-5 1e-5 5e-6]
                                       [--first-wheel 9.0023]

The paper case starts the leading wheel at 9.0 m: at 200 km/h and outputs every 1e-4 s some
outputs then fall exactly on a wheel's crossing of a rail node, where the FE model's moving
load has a slope jump (Timoshenko interpolation) that excites rail modes far above the modal
cut-off; the sleeper acceleration sampled there differs between the models by about 2 %.
``--first-wheel 9.0023`` moves every crossing off the output grid.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

LEAD_IN = 0.05
FORCES = ("vehicle.contact[1].force", "vehicle.contact[2].force")


def _case(work: Path, stop_time: float, first_wheel: float | None = None):
    from railcosim.build.fmubuild import build_project_fmu
    from railcosim.config import load_run_case

    fmus = {"vehicle": build_project_fmu("vehicle", work),
            "track": build_project_fmu("track_ground", work)}
    run_case = load_run_case("paper-stiff-irregular", fmu_paths=fmus)
    run_case.data["simulation"]["stop_time"] = stop_time
    run_case.data["output"]["progress"] = False
    if first_wheel is not None:
        for fmu in run_case.data["fmu"]:
            if fmu["name"] == "vehicle":
                fmu.setdefault("parameters", {})["first_wheel_position"] = first_wheel
    path = work / "paper_stiff_irregular.toml"
    path.write_text(run_case.toml())
    return path


def _peak_memory_mb() -> float:
    """Peak resident memory of this process (MB): VmHWM, which starts afresh at exec (unlike
    getrusage's ru_maxrss, which a spawned child inherits from the parent it was forked
    from)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _job(kind: str, case_file: str, setting: float, lead_in: float, queue) -> None:
    """One timed run in a fresh process; puts its statistics and series on the queue."""
    import numpy as np
    from railcosim_orchestrator.api import run_case
    from railcosim_orchestrator.case import load_case

    from railcosim.reference import load_reference_case, solve_monolithic, solve_unreduced
    from railcosim.reference.metrics import summary
    from railcosim.reference.monolithic import MonolithicSettings, load_model
    from railcosim.reference.unreduced import UnreducedSettings

    if kind == "cosim":
        started = time.perf_counter()
        result = run_case(load_case(case_file), output_dir=None, progress=False)
        wall = time.perf_counter() - started
        iterations = result.mean_iterations
        steps = len(result.steps["step"])
        source = result
    else:
        case = load_reference_case(case_file)
        if kind == "monolithic":
            model = load_model(case)  # from the cache (reduced before any timing)
            started = time.perf_counter()
            run = solve_monolithic(case, MonolithicSettings(max_step=setting), model=model,
                                   write_mat=False)
        else:
            started = time.perf_counter()
            run = solve_unreduced(case, UnreducedSettings(step=setting), write_mat=False)
        wall = time.perf_counter() - started
        steps = int(run.totals["internal_steps"])
        iterations = run.totals["newton_iterations"] / steps
        source = run
    names = [*FORCES, "track.probe.rail_at_sleeper.z", "track.probe.sleeper.az"]
    queue.put({
        "kind": kind, "setting": setting, "wall": wall, "steps": steps,
        "iterations": iterations,
        "peak_mb": _peak_memory_mb(),
        "time": np.asarray(source.time), "series": {n: np.asarray(source[n]) for n in names},
        "summary": summary(source, lead_in=lead_in),
    })


class _Series:
    def __init__(self, row):
        self.time = row["time"]
        self._series = row["series"]

    def __getitem__(self, name):
        return self._series[name]


def _run(ctx, kind: str, case_file: Path, setting: float, lead_in: float) -> dict:
    import queue as queues

    queue = ctx.Queue()
    proc = ctx.Process(target=_job, args=(kind, str(case_file), setting, lead_in, queue))
    proc.start()
    while True:
        try:
            row = queue.get(timeout=5.0)
            break
        except queues.Empty:
            if not proc.is_alive():
                raise RuntimeError(f"the {kind} run ({setting:g}) failed, see above") from None
    proc.join()
    print(f"  {kind} ({setting:g}): {row['wall']:.1f} s", file=sys.stderr, flush=True)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=0.4)
    ap.add_argument("--monolithic-steps", type=float, nargs="+", default=[2.5e-5, 1e-4],
                    help="max_step of the monolithic runs; the first is the reference")
    ap.add_argument("--newmark-steps", type=float, nargs="+", default=[2e-5, 1e-5, 5e-6],
                    help="Newmark steps; the last (finest) is the unreduced reference")
    ap.add_argument("--first-wheel", type=float, default=None,
                    help="start position of the leading wheel, m (default: the paper case's "
                    "9.0 m, where outputs fall on the wheels' rail-node crossings)")
    ap.add_argument("--blas-threads", default="1")
    ap.add_argument("--work-dir", type=Path, default=None)
    args = ap.parse_args()
    os.environ["OPENBLAS_NUM_THREADS"] = args.blas_threads  # inherited by the spawned runs

    from railcosim.reference.metrics import relative_differences, series_error

    work = args.work_dir or Path(tempfile.mkdtemp(prefix="bench_coupled_"))
    work.mkdir(parents=True, exist_ok=True)
    case_file = _case(work, args.stop_time, args.first_wheel)

    from railcosim.reference import load_reference_case
    from railcosim.reference.monolithic import load_model

    started = time.perf_counter()
    model = load_model(load_reference_case(case_file))
    reduction = time.perf_counter() - started
    print(f"modal model: {model.n_modes} modes, {model.n_dofs} FE dofs, reduced/loaded in "
          f"{reduction:.1f} s (not counted)", file=sys.stderr)

    ctx = mp.get_context("spawn")
    lead_in = min(LEAD_IN, args.stop_time / 4)
    rows = [_run(ctx, "cosim", case_file, 1e-4, lead_in)]
    rows += [_run(ctx, "monolithic", case_file, h, lead_in) for h in args.monolithic_steps]
    rows += [_run(ctx, "unreduced", case_file, h, lead_in) for h in args.newmark_steps]
    modal_reference = next(r for r in rows if r["kind"] == "monolithic")
    full_reference = [r for r in rows if r["kind"] == "unreduced"][-1]

    simulated = args.stop_time
    print(f"\nPaper case: 100 bays stiff, default irregularity, 200 km/h, {simulated:g} s "
          f"simulated; modal model {model.n_modes} modes, FE model {model.n_dofs} dofs\n")
    print("| run | setting | wall s | real-time factor | steps | iterations/step | peak MB "
          "| force error vs own reference | peak force | peak rail z | peak sleeper a |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        reference = full_reference if row["kind"] == "unreduced" else modal_reference
        same = row is reference
        error = 0.0 if same else max(series_error(_Series(row), _Series(reference), n,
                                                  lead_in) for n in FORCES)
        diffs = relative_differences(row["summary"], modal_reference["summary"])
        label = {"cosim": "co-simulation, step", "monolithic": "monolithic, max_step",
                 "unreduced": "unreduced, Newmark step"}[row["kind"]]
        row["error"] = error
        print(f"| {row['kind']} | {label} {row['setting']:g} s | {row['wall']:.1f} | "
              f"{row['wall'] / simulated:.1f} | {row['steps']} | {row['iterations']:.2f} | "
              f"{row['peak_mb']:.0f} | {'(reference)' if same else f'{error:.2e}'} | "
              f"{diffs['peak_force']:+.2e} | {diffs['peak_rail_displacement']:+.2e} | "
              f"{diffs['peak_sleeper_acceleration']:+.2e} |")
    print("\n(the last three columns: relative difference from the tight monolithic run)")

    cosim = rows[0]
    print(f"\nco-simulation / monolithic (tight, max_step {modal_reference['setting']:g}): "
          f"{cosim['wall'] / modal_reference['wall']:.2f} (target <= 3)")
    for row in rows[1:]:
        if row["kind"] == "monolithic" and row is not modal_reference:
            print(f"co-simulation / monolithic (max_step {row['setting']:g}, force error "
                  f"{row['error']:.1e}): {cosim['wall'] / row['wall']:.2f}")
    for modal in [r for r in rows if r["kind"] != "unreduced"]:
        error = modal.get("error", 0.0) or 1e-9
        matches = [r for r in rows if r["kind"] == "unreduced" and r is not full_reference
                   and r["error"] <= error]
        if matches:
            cheapest = min(matches, key=lambda r: r["wall"])
            print(f"unreduced (step {cheapest['setting']:g}, error {cheapest['error']:.1e}) / "
                  f"{modal['kind']} ({modal['setting']:g}, error {error:.1e}): "
                  f"{cheapest['wall'] / modal['wall']:.1f} (target >= 10)")
        else:
            coarsest = [r for r in rows if r["kind"] == "unreduced"]
            best = min(coarsest, key=lambda r: r["error"] if r is not full_reference else 1)
            print(f"no unreduced run is as accurate as {modal['kind']} ({modal['setting']:g}, "
                  f"error {error:.1e}); the finest compared one (step {best['setting']:g}, "
                  f"error {best['error']:.1e}) takes {best['wall'] / modal['wall']:.1f} x its "
                  "time")


if __name__ == "__main__":
    main()
