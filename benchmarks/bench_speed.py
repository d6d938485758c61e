"""Benchmark of issue 15 (speed): the previous and the current code paths in one run.

Cases: the paper case (``paper-stiff-irregular``: 100 bays, stiff subsoil, default
irregularity, 200 km/h, leading wheel from 9.0023 m, 0.4 s, communication step and outputs
1e-4 s, track first, IQN-ILS; 2,116 modes) and a 30-bay one (the same on 30 bays, leading
wheel from 5.9023 m, 0.15 s, probes at sleeper 15; 702 modes). Warm modal cache (reduced first
if missing; that time is not counted).

For each case, every run in its own spawned process (OpenBLAS single-threaded):

* co-simulation, ``old``: ``RAILCOSIM_REUSE=0 RAILCOSIM_NUMBA=0`` (every pass recomputes the
  contact location, modal rows, irregularity and probes; snapshots copy every array; the
  vehicle deep-copies; numpy only), and ``new`` (the defaults: reuse, lazy probes, shared
  read-only snapshots, numba kernels when numba is installed);
* the same two under cProfile, for the per-pass breakdown by part (cProfile inflates small
  calls: the parts are shares of an inflated total, read them as proportions);
* the monolithic modal reference: tight (``max_step`` 2.5e-5 s, the accuracy reference) and at
  ``max_step`` 1e-4 s, old (``railcosim/reference/monolithic.py`` as of commit BASE_COMMIT,
  read from git) and new;
* FMU instantiation (instantiate, set up, parameters, initialisation; warm cache, numba's
  on-disk cache warm after the first run), old and new;
* numba's fixed cost in a fresh process: its import and the first load of a tiny cached
  kernel (numba's target initialisation), which every fresh-process wall of the new path
  contains;
* with ``--warm-process``, each co-simulation run a second time in the same process (numba
  imported, kernels and modules loaded: what a sweep worker or an interactive session pays
  from its second run on), printed in its own table.

Printed: wall time, real-time factor (wall / simulated time), passes per step, microseconds
per pass by part, and accuracy against the tight monolithic run (largest contact-force
difference / peak after the lead-in, and the relative differences of the peak force, peak rail
displacement above the probe sleeper and peak sleeper acceleration).

    python benchmarks/bench_speed.py [--cases paper ci30] [--no-profile] [--no-monolithic]
        [--acceleration iqn-ils newton] [--baseline-python PATH] [--repeats N]
        [--warm-process]

``--acceleration`` runs the co-simulation once per coupling method given (default: the case's
own). ``--baseline-python PATH`` makes the ``old`` runs those of another checkout: PATH is
the Python of a virtual environment with that checkout installed (e.g. a git worktree of the
commit a session started from, ``pip install -e .`` there); its runs build their own FMUs from
its sources and use its defaults (its own old paths are not forced), and its monolithic
solver is its own; the same case and the same accuracy computation as the new runs.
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
OLD_ENV = {"RAILCOSIM_REUSE": "0", "RAILCOSIM_NUMBA": "0"}
NEW_ENV = {"RAILCOSIM_REUSE": "1", "RAILCOSIM_NUMBA": "1"}

CASES = {
    # name: (stop time s, lead-in s, track parameter overrides, first wheel m)
    "paper": (0.4, 0.05, {}, 9.0023),
    "ci30": (0.15, 0.03, {"bays": 30, "probe_sleeper": 15, "probe_rail_x": 9.75,
                          "probe_soil_x": 9.425}, 5.9023),
}

# per-pass parts: (label, [(file suffix, function name), ...]) summed as cumulative time
PARTS = (
    ("track physics (MovingLoadTrack)", [("track_ground/dynamics.py", "step"),
                                         ("track_ground/dynamics.py", "probes")]),
    ("track FMU core (do_step, glue)", [("track_ground/fmu_core.py", "do_step")]),
    ("track probe values", [("track_ground/fmu_core.py", "values")]),
    ("vehicle FMU core (do_step)", [("vehicle/fmu_core.py", "do_step")]),
    ("state save/restore (cores)", [("track_ground/fmu_core.py", "snapshot"),
                                    ("track_ground/fmu_core.py", "restore"),
                                    ("vehicle/fmu_core.py", "snapshot"),
                                    ("vehicle/fmu_core.py", "restore")]),
    ("master: FMI calls (fmpy, all)", [("orchestrator/fmu.py", "set_real"),
                                       ("orchestrator/fmu.py", "get_real"),
                                       ("orchestrator/fmu.py", "do_step"),
                                       ("orchestrator/fmu.py", "get_state"),
                                       ("orchestrator/fmu.py", "set_state"),
                                       ("orchestrator/fmu.py", "free_state")]),
    ("master: IQN-ILS", [("orchestrator/acceleration.py", "update")]),
    ("recording", [("orchestrator/recording.py", "record"),
                   ("orchestrator/master.py", "read_records")]),
    ("whole run", [("orchestrator/api.py", "run_master")]),
)


def _case_file(work: Path, name: str, acceleration: str | None = None) -> Path:
    from railcosim.build.fmubuild import build_project_fmu
    from railcosim.config import load_run_case

    stop, _, track, first = CASES[name]
    fmus = {"vehicle": build_project_fmu("vehicle", work),
            "track": build_project_fmu("track_ground", work)}
    case = load_run_case("paper-stiff-irregular", fmu_paths=fmus)
    case.data["simulation"]["stop_time"] = stop
    case.data["output"]["progress"] = False
    case.data["output"]["mat"] = False
    for fmu in case.data["fmu"]:
        if fmu["name"] == "track":
            fmu.setdefault("parameters", {}).update(track)
        if fmu["name"] == "vehicle":
            fmu.setdefault("parameters", {})["first_wheel_position"] = first
    if acceleration is not None:
        case.data["coupling"]["acceleration"] = acceleration
    path = work / f"{name}{'_' + acceleration if acceleration else ''}.toml"
    path.write_text(case.toml())
    return path


def _profile_parts(profiler, passes: int) -> dict[str, float]:
    import pstats

    stats = pstats.Stats(profiler).stats  # (file, line, name) -> (cc, nc, tt, ct, callers)
    parts = {}
    for label, keys in PARTS:
        total = 0.0
        for suffix, function in keys:
            for (file, _, name), (_, _, _, cumulative, _) in stats.items():
                if name == function and file.replace(os.sep, "/").endswith(suffix):
                    total += cumulative
        parts[label] = total / passes * 1e6
    return parts


def _job(kind: str, case_file: str, variant: str, setting: float, lead_in: float,
         queue) -> None:
    """One timed run in a fresh process (environment set before anything is imported)."""
    os.environ.update(OLD_ENV if variant == "old" else NEW_ENV)
    if kind == "numba":  # numba's fixed cost in a fresh process, before anything else
        queue.put({"kind": kind, "variant": variant, "setting": setting,
                   **_numba_fixed_cost()})
        return
    _job_body(kind, case_file, variant, setting, lead_in, queue)


def _job_body(kind: str, case_file: str, variant: str, setting: float, lead_in: float,
              queue) -> None:
    import numpy as np

    from railcosim.reference.metrics import summary

    row: dict = {"kind": kind, "variant": variant, "setting": setting}
    if kind in ("cosim", "profile"):
        from railcosim_orchestrator.api import run_case
        from railcosim_orchestrator.case import load_case

        case = load_case(case_file)
        profiler = None
        if kind == "profile":
            import cProfile

            profiler = cProfile.Profile()
            profiler.enable()
        started = time.perf_counter()
        result = run_case(case, output_dir=None, progress=False)
        row["wall"] = time.perf_counter() - started
        if profiler is not None:
            profiler.disable()
        elif os.environ.get("BENCH_SPEED_WARM") == "1":
            # the same run again in this process: numba imported, kernels and modules loaded
            # (what a sweep worker or an interactive session pays from its second run on)
            started = time.perf_counter()
            run_case(case, output_dir=None, progress=False)
            row["wall_warm"] = time.perf_counter() - started
        steps = len(result.steps["step"])
        row["steps"] = steps
        row["passes"] = result.mean_iterations
        if profiler is not None:
            row["parts"] = _profile_parts(profiler, int(round(result.mean_iterations * steps)))
        source = result
    elif kind == "monolithic":
        from railcosim.reference import load_reference_case, solve_monolithic
        from railcosim.reference.monolithic import MonolithicSettings, load_model

        if variant == "old" and not os.environ.get("BENCH_SPEED_BASELINE"):
            # the solver as it was before issue 15, from git
            previous = _previous_monolithic()
            solve_monolithic, MonolithicSettings = (previous.solve_monolithic,
                                                    previous.MonolithicSettings)
        case = load_reference_case(case_file)
        model = load_model(case)
        started = time.perf_counter()
        source = solve_monolithic(case, MonolithicSettings(max_step=setting), model=model,
                                  write_mat=False)
        row["wall"] = time.perf_counter() - started
        row["steps"] = int(source.totals["internal_steps"])
        row["passes"] = source.totals["newton_iterations"] / row["steps"]
    else:  # instantiation of both FMUs through fmpy
        row.update(_instantiate(case_file))
        queue.put(row)
        return
    names = [*FORCES, "track.probe.rail_at_sleeper.z", "track.probe.sleeper.az"]
    row["time"] = np.asarray(source.time)
    row["series"] = {n: np.asarray(source[n]) for n in names}
    row["summary"] = summary(source, lead_in=lead_in)
    queue.put(row)


BASE_COMMIT = "7589e18"
"""The commit before issue 15's changes (the 'old' monolithic solver is read from it)."""


def _previous_monolithic():
    """railcosim/reference/monolithic.py at BASE_COMMIT, imported inside railcosim.reference
    (its relative imports resolve there)."""
    import importlib.util
    import subprocess

    root = Path(__file__).resolve().parents[1]
    text = subprocess.run(["git", "-C", str(root), "show",
                           f"{BASE_COMMIT}:railcosim/reference/monolithic.py"],
                          check=True, capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp(prefix="monolithic_previous_")) / "monolithic_previous.py"
    path.write_text(text)
    name = "railcosim.reference._monolithic_previous"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _instantiate(case_file: str) -> dict[str, float]:
    """Seconds from loading each FMU to the end of its initialisation (fmpy, the case's
    parameters), warm modal cache; the track's includes any kernel compilation or load."""
    from railcosim_orchestrator.case import load_case
    from railcosim_orchestrator.fmu import FmuSlave

    case = load_case(case_file)
    out = {}
    for name, path in case.fmus.items():
        started = time.perf_counter()
        slave = FmuSlave.load(path, name)
        slave.setup_experiment(0.0, None)
        slave.enter_initialization_mode()
        for variable, value in case.start_values.get(name, {}).items():
            slave.set_value(slave.variables[variable], value)
        slave.exit_initialization_mode()
        out[name] = time.perf_counter() - started
        slave.terminate()
        slave.free()
    return out


_TINY_KERNEL = '''import numba


@numba.njit(cache=True)
def add_one(x):
    return x + 1.0
'''


def _numba_fixed_cost() -> dict[str, float]:
    """Seconds to import numba and to load and call one tiny kernel from numba's on-disk
    cache, in this (fresh) process: what every process that uses the compiled kernels pays
    once, whatever the model (numba's target initialisation happens at the first load)."""
    import importlib.util
    import subprocess

    folder = Path(tempfile.gettempdir()) / "bench_speed_numba_fixed_cost"
    folder.mkdir(exist_ok=True)
    source = folder / "bench_speed_tiny_kernel.py"
    if not source.is_file() or source.read_text() != _TINY_KERNEL:
        source.write_text(_TINY_KERNEL)
    # compile and cache it in another process first, so that this one only loads it
    subprocess.run([sys.executable, "-c", "import sys; sys.path.insert(0, sys.argv[1]); "
                    "import bench_speed_tiny_kernel as k; k.add_one(1.0)", str(folder)],
                   check=True)
    started = time.perf_counter()
    import numba  # noqa: F401

    imported = time.perf_counter()
    spec = importlib.util.spec_from_file_location("bench_speed_tiny_kernel", source)
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_speed_tiny_kernel"] = module
    spec.loader.exec_module(module)
    module.add_one(1.0)
    return {"import": imported - started, "first load": time.perf_counter() - imported}


class _Series:
    def __init__(self, row):
        self.time = row["time"]
        self._series = row["series"]

    def __getitem__(self, name):
        return self._series[name]


class _PickleQueue:
    """The job's queue in a baseline interpreter: the row pickled to a file."""

    def __init__(self, path: str) -> None:
        self.path = path

    def put(self, row: dict) -> None:
        import pickle

        with open(self.path, "wb") as file:
            pickle.dump(row, file)


def _run_baseline(python: str, kind: str, case_file: Path, setting: float,
                  lead_in: float) -> dict:
    import pickle
    import subprocess

    out = case_file.with_suffix(f".{kind}_{setting:g}.pickle")
    env = dict(os.environ, BENCH_SPEED_BASELINE="1", RAILCOSIM_REUSE="1", RAILCOSIM_NUMBA="1")
    subprocess.run([python, __file__, "--job", kind, str(case_file), repr(setting),
                    repr(lead_in), str(out)], check=True, env=env)
    with open(out, "rb") as file:
        row = pickle.load(file)
    row["variant"] = "old"
    wall = row.get("wall")
    print(f"  {kind} baseline {setting:g}: "
          f"{f'{wall:.2f} s' if wall is not None else row}", file=sys.stderr, flush=True)
    return row


def _run(ctx, kind: str, case_file: Path, variant: str, setting: float, lead_in: float,
         baseline: tuple[str, Path] | None = None) -> dict:
    import queue as queues

    if baseline is not None and variant == "old":
        return _run_baseline(baseline[0], kind, baseline[1], setting, lead_in)

    queue = ctx.Queue()
    proc = ctx.Process(target=_job, args=(kind, str(case_file), variant, setting, lead_in,
                                          queue))
    proc.start()
    while True:
        try:
            row = queue.get(timeout=5.0)
            break
        except queues.Empty:
            if not proc.is_alive():
                raise RuntimeError(f"the {kind} run ({variant}) failed, see above") from None
    proc.join()
    wall = row.get("wall")
    print(f"  {kind} {variant} {setting:g}: "
          f"{f'{wall:.2f} s' if wall is not None else row}", file=sys.stderr, flush=True)
    return row


def _accuracy(row: dict, reference: dict, lead_in: float) -> str:
    from railcosim.reference.metrics import relative_differences, series_error

    if row is reference:
        return "(reference) | 0 | 0 | 0"
    error = max(series_error(_Series(row), _Series(reference), n, lead_in) for n in FORCES)
    d = relative_differences(row["summary"], reference["summary"])
    return (f"{error:.2e} | {d['peak_force']:+.2e} | {d['peak_rail_displacement']:+.2e} | "
            f"{d['peak_sleeper_acceleration']:+.2e}")


def _agreement(a: dict, b: dict) -> float:
    """Largest difference of two runs' recorded series relative to each series' peak."""
    import numpy as np

    worst = 0.0
    for name, x in a["series"].items():
        y = b["series"][name]
        if x.shape != y.shape:
            return float("nan")
        worst = max(worst, float(np.max(np.abs(x - y)) / max(np.max(np.abs(y)), 1e-300)))
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", choices=sorted(CASES), default=["ci30", "paper"])
    ap.add_argument("--no-profile", action="store_true")
    ap.add_argument("--no-monolithic", action="store_true")
    ap.add_argument("--work-dir", type=Path, default=None)
    ap.add_argument("--acceleration", nargs="+", choices=("iqn-ils", "newton", "auto"),
                    default=None)
    ap.add_argument("--baseline-python", default=None)
    ap.add_argument("--repeats", type=int, default=1,
                    help="co-simulation runs per path, alternating; the table gives the best "
                         "(all walls are printed below it)")
    ap.add_argument("--warm-process", action="store_true",
                    help="also time each co-simulation a second time in the same process "
                         "(numba imported, kernels loaded): the 'warm process' column")
    ap.add_argument("--make-case", nargs=3, metavar=("NAME", "DIR", "ACCELERATION"),
                    help=argparse.SUPPRESS)
    ap.add_argument("--job", nargs=5, metavar=("KIND", "CASE", "SETTING", "LEAD_IN", "OUT"),
                    help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.make_case:  # in a baseline interpreter: its own FMUs and case file
        name, folder, acceleration = args.make_case
        print(_case_file(Path(folder), name, None if acceleration == "-" else acceleration))
        return
    if args.job:
        kind, case_file, setting, lead_in, out = args.job
        _job_body(kind, case_file, "old", float(setting), float(lead_in), _PickleQueue(out))
        return
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    os.environ["OMP_NUM_THREADS"] = "1"
    if args.warm_process:
        os.environ["BENCH_SPEED_WARM"] = "1"  # read by the jobs (spawned or baseline)

    work = args.work_dir or Path(tempfile.mkdtemp(prefix="bench_speed_"))
    work.mkdir(parents=True, exist_ok=True)
    ctx = mp.get_context("spawn")
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} "
          f"{os.getloadavg()[2]:.2f} (1, 5, 15 min) on {os.cpu_count()} cores")
    for name in args.cases:
        stop, lead_in, _, _ = CASES[name]
        for acceleration in args.acceleration or [None]:
            _bench_case(ctx, work, name, stop, lead_in, acceleration, args)


def _bench_case(ctx, work: Path, name: str, stop: float, lead_in: float,
                acceleration: str | None, args) -> None:
    import subprocess

    case_file = _case_file(work, name, acceleration)
    baseline = None
    if args.baseline_python:
        folder = work / "baseline"
        folder.mkdir(exist_ok=True)
        made = subprocess.run([args.baseline_python, __file__, "--make-case", name,
                               str(folder), acceleration or "-"], check=True,
                              capture_output=True, text=True).stdout.strip().splitlines()
        baseline = (args.baseline_python, Path(made[-1]))
    from railcosim.reference import load_reference_case
    from railcosim.reference.monolithic import load_model

    started = time.perf_counter()
    model = load_model(load_reference_case(case_file))
    print(f"\n## {name} ({acceleration or 'case default coupling'}): {model.n_modes} modes, "
          f"{stop:g} s simulated (modal model loaded "
          f"or reduced in {time.perf_counter() - started:.1f} s, not counted)",
          file=sys.stderr)
    rows = []
    if not args.no_monolithic:
        rows.append(_run(ctx, "monolithic", case_file, "new", 2.5e-5, lead_in))
    cosim: dict[str, list[dict]] = {"old": [], "new": []}
    for _ in range(args.repeats):  # alternating, so that both see the same load
        for variant in ("old", "new"):
            cosim[variant].append(_run(ctx, "cosim", case_file, variant, 1e-4, lead_in,
                                       baseline))
    for variant in ("old", "new"):
        best = min(cosim[variant], key=lambda row: row["wall"])
        best["walls"] = sorted(row["wall"] for row in cosim[variant])
        if all("wall_warm" in row for row in cosim[variant]):
            best["walls_warm"] = sorted(row["wall_warm"] for row in cosim[variant])
        rows.append(best)
    if not args.no_monolithic:
        for variant in ("old", "new"):
            rows.append(_run(ctx, "monolithic", case_file, variant, 1e-4, lead_in,
                             baseline))
    profiles = [] if args.no_profile else [
        _run(ctx, "profile", case_file, variant, 1e-4, lead_in) for variant in ("old", "new")]
    inits = [_run(ctx, "instantiate", case_file, v, 0.0, lead_in, baseline)
             for v in ("old", "new")]
    fixed = _run(ctx, "numba", case_file, "new", 0.0, lead_in)
    reference = rows[0] if not args.no_monolithic else None

    old = ("the baseline " + args.baseline_python if baseline
           else "RAILCOSIM_REUSE=0 RAILCOSIM_NUMBA=0")
    print(f"\n### {name} ({acceleration or 'case default coupling'}): {model.n_modes} "
          f"modes, {stop:g} s simulated; old = "
          f"{old}\n")
    print("| run | path | wall s | real-time factor | steps | passes (Newton its) / step "
          "| force error vs tight monolithic | peak force | peak rail z | peak sleeper a |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        label = ("co-simulation 1e-4 s" if row["kind"] == "cosim"
                 else f"monolithic max_step {row['setting']:g} s")
        accuracy = _accuracy(row, reference, lead_in) if reference else "- | - | - | -"
        print(f"| {label} | {row['variant']} | {row['wall']:.2f} | {row['wall'] / stop:.2f} "
              f"| {row['steps']} | {row['passes']:.2f} | {accuracy} |")
    warm = [row for row in rows if "walls_warm" in row]
    if warm:
        print("\nco-simulation, the second run in the same process (warm process: numba "
              "imported, kernels loaded), best of the runs:\n")
        print("| path | wall s (all runs) | real-time factor |")
        print("|---|---|---|")
        for row in warm:
            walls = row["walls_warm"]
            print(f"| {row['variant']} | {walls[0]:.2f} ("
                  + ", ".join(f"{w:.2f}" for w in walls) + f") | {walls[0] / stop:.2f} |")
    for row in rows:
        if len(row.get("walls", ())) > 1:
            print(f"\nco-simulation {row['variant']}: walls of the {len(row['walls'])} runs "
                  + ", ".join(f"{w:.2f}" for w in row["walls"]) + " s")
    pairs = [(r["kind"], r["setting"]) for r in rows]
    for kind, setting in sorted(set(pairs)):
        same = [r for r in rows if (r["kind"], r["setting"]) == (kind, setting)]
        old = [r for r in same if r["variant"] == "old"]
        new = [r for r in same if r["variant"] == "new"]
        if old and new:
            print(f"\n{kind} {setting:g}: old / new wall {old[0]['wall'] / new[0]['wall']:.2f}"
                  f"; largest difference of the recorded series, new vs old (relative to "
                  f"the peak): {_agreement(new[0], old[0]):.1e}")
    if profiles:
        print("\nper pass, microseconds (under cProfile: inflated, read as shares)\n")
        print("| part | old | new |")
        print("|---|---|---|")
        for label, _ in PARTS:
            print(f"| {label} | {profiles[0]['parts'][label]:.0f} | "
                  f"{profiles[1]['parts'][label]:.0f} |")
    print("\nFMU instantiation to the end of initialisation (s, warm cache): "
          + ", ".join(f"{v}: " + ", ".join(f"{k} {s:.2f}" for k, s in row.items()
                                           if k not in ("kind", "variant", "setting"))
                      for v, row in zip(("old", "new"), inits, strict=True)))
    print(f"numba's fixed cost in a fresh process (in every new-path fresh-process wall above): "
          f"import {fixed['import']:.2f} s, first load of a cached kernel (target "
          f"initialisation) {fixed['first load']:.2f} s")


if __name__ == "__main__":
    main()
