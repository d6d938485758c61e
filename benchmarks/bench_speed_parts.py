"""Per-pass cost of the FMU cores, previous path against current, interleaved in one process.

A shared machine makes wall times of separate runs incomparable; here the old and the new path
run in alternating blocks in one process, so both see the same load, and each part's time is
the best block of the repeats (time.perf_counter; on this virtual machine time.process_time
costs about a millisecond per call and cannot time a pass). A "pass" is what the master does
per coupling iteration: restore the saved state (except in the first pass), set the inputs,
step, read the outputs; a step has ``--passes`` passes (the paper case: 3.24), the first with
the positions extrapolated (a few 1e-15 m off, as the master's predictor gives them), the
others with the exact ones; the probes are read once per step. Printed: microseconds per pass
of the track core (do_step with the model and glue), of the track's snapshot and restore, of
the vehicle core (do_step) and of its snapshot and restore; old = RAILCOSIM_REUSE=0
RAILCOSIM_NUMBA=0 (numpy, recompute everything, copying snapshots), new = the defaults.

    python benchmarks/bench_speed_parts.py [--bays 100] [--steps 200] [--repeats 5]

``--loop ci30|paper`` instead times the whole co-simulation loop through fmpy (the project's
master, both FMUs built into a temporary folder with ``railcosim.build``, the case of
``bench_speed.py``, ``--stop`` seconds simulated): perf_counter accumulators around every part
(master, FMI calls by kind and FMU, the FMU cores and the track physics inside them; nested,
so a part includes the parts below it), counted from the end of the initialisation; printed per
pass and per step, with the FMI calls per step by kind, the loop's wall and CPU time
(time.process_time) and the passes per step. The cores run from this source tree (imported
before the FMUs are loaded, so the FMUs use the same modules: the code they pack).

    python benchmarks/bench_speed_parts.py --loop paper [--stop 0.1]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

SPEED = 200.0 / 3.6
H = 1e-4


def _env(variant: str) -> None:
    value = "0" if variant == "old" else "1"
    os.environ["RAILCOSIM_REUSE"] = value
    os.environ["RAILCOSIM_NUMBA"] = value


def _track(variant: str, bays: int):
    from railcosim_fmus.common import jit
    from railcosim_fmus.track_ground.fmu_core import TrackFmuCore

    from railcosim.irregularity import default_profile_path

    _env(variant)
    jit._LOADED.clear()  # the kernel choice follows RAILCOSIM_NUMBA of this core
    core = TrackFmuCore(2, default_profile=default_profile_path())
    probe = min(30, bays)
    for name, value in {"subsoil": "stiff", "bays": bays, "irregularity": "default",
                        "probe_sleeper": probe, "probe_rail_x": (probe - 0.5) * 0.65 + 0.325,
                        "probe_soil_x": (probe - 0.5) * 0.65}.items():
        core.set_parameter(name, value)
    core.set_input("x", 0, 5.9023)
    core.set_input("x", 1, 3.0023)
    assert core.exit_initialisation() is None
    return core


def _vehicle(variant: str):
    from railcosim_fmus.vehicle import kernels
    from railcosim_fmus.vehicle.fmu_core import VehicleFmuCore

    _env(variant)
    kernels._KERNEL.clear()
    core = VehicleFmuCore(2)
    assert core.exit_initialisation() is None
    return core


def _track_block(core, k0: int, steps: int, passes: float) -> tuple[float, float]:
    """Seconds of (do_step + outputs, snapshot + restore) over ``steps`` steps."""
    import numpy as np

    step_time = state_time = 0.0
    t = core._run.time
    for k in range(k0, k0 + steps):
        started = time.perf_counter()
        saved = core.snapshot()
        state_time += time.perf_counter() - started
        x = 5.9023 + SPEED * H * k
        count = int(passes) + (1 if (k % 100) / 100 < passes - int(passes) else 0)
        for p in range(count):
            if p:
                started = time.perf_counter()
                core.restore(saved)
                state_time += time.perf_counter() - started
            started = time.perf_counter()
            off = 2e-15 if p == 0 else 0.0  # the first pass: the predictor's positions
            core.set_input("x", 0, x + off)
            core.set_input("x", 1, x - 2.9 + off)
            core.set_input("force", 0, 89.5e3 + 2e3 * np.sin(k / 9) + p)
            core.set_input("force", 1, 89.5e3 - 2e3 * np.cos(k / 7) - p)
            assert core.do_step(t, H) is None
            out = core.current_outputs()
            [float(v) for v in (*out.rail_z, *out.rail_vz)]
            if p == count - 1:
                [out.probes[name] for name in out.probes]
            step_time += time.perf_counter() - started
        t += H
    return step_time, state_time


def _vehicle_block(core, steps: int, passes: float) -> tuple[float, float]:
    step_time = state_time = 0.0
    t = core._run.time
    for k in range(steps):
        started = time.perf_counter()
        saved = core.snapshot()
        state_time += time.perf_counter() - started
        count = int(passes) + (1 if (k % 100) / 100 < passes - int(passes) else 0)
        for p in range(count):
            if p:
                started = time.perf_counter()
                core.restore(saved)
                state_time += time.perf_counter() - started
            started = time.perf_counter()
            core._set_rail_z(0, 1e-6 * (k % 7) + 1e-9 * p)
            core._set_rail_z(1, 1e-6 * (k % 5))
            core._set_rail_vz(0, 1e-3)
            core._set_rail_vz(1, -1e-3)
            assert core.do_step(t, H) is None
            core.contact_position(0)
            float(core._current_outputs().contact_force[0])
            step_time += time.perf_counter() - started
        t += H
    return step_time, state_time


def _timed(owner, name: str, label, totals: dict, counts: dict) -> None:
    """Wrap ``owner.name`` with a perf_counter accumulator under ``label`` (a string, or a
    function of the call's arguments giving one)."""
    function = getattr(owner, name)

    def timed(*args, **kwargs):
        started = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            key = label(*args) if callable(label) else label
            totals[key] = totals.get(key, 0.0) + time.perf_counter() - started
            counts[key] = counts.get(key, 0) + 1

    setattr(owner, name, timed)


FMI_CALLS = ("set_real", "get_real", "do_step", "get_state", "set_state", "free_state")


def loop_parts(name: str, stop: float, coupling: str | None = None) -> None:
    """Time the parts of the co-simulation loop of case ``name`` through fmpy (see --loop)."""
    import dataclasses
    import tempfile
    from pathlib import Path

    import bench_speed  # the cases and their files
    import railcosim_fmus.track_ground.dynamics as track_model
    import railcosim_fmus.track_ground.fmu_core as track_core
    import railcosim_fmus.vehicle.fmu_core as vehicle_core
    import railcosim_fmus.vehicle.model as vehicle_model
    from railcosim_orchestrator import acceleration, api, fmu, master, recording
    from railcosim_orchestrator.case import load_case

    totals: dict[str, float] = {}
    counts: dict[str, int] = {}
    for call in FMI_CALLS:
        _timed(fmu.FmuSlave, call, lambda slave, *_, call=call: f"FMI {call} ({slave.name})",
               totals, counts)
    parts = [
        (master.Master, "advance", "master: whole step (all below)"),
        (master.Master, "_evaluate", "master: passes (FMU calls of the passes)"),
        (master.Master, "_predict", "master: prediction"),
        (master.Master, "_estimate", "master: error estimate"),
        (master.Master, "_accept", "master: accept"),
        (master.Master, "read_records", "master: read recorded outputs"),
        (recording.Recorder, "record", "recording: store values"),
        (recording.Recorder, "record_step", "recording: step statistics"),
        (acceleration.IQNILS, "update", "master: IQN-ILS update"),
        (acceleration.JacobianIQN, "update", "master: Newton/IQN-ILS update"),
        (track_core.TrackFmuCore, "do_step", "track core: do_step"),
        (track_core.TrackFmuCore, "_compose", "track core: outputs (irregularity)"),
        (track_core.TrackFmuCore, "snapshot", "track core: snapshot"),
        (track_core.TrackFmuCore, "restore", "track core: restore"),
        (track_model.MovingLoadTrack, "step", "track physics: step"),
        (track_model.MovingLoadTrack, "_geometry", "track physics: new contact geometry"),
        (vehicle_core.VehicleFmuCore, "do_step", "vehicle core: do_step"),
        (vehicle_core.VehicleFmuCore, "snapshot", "vehicle core: snapshot"),
        (vehicle_core.VehicleFmuCore, "restore", "vehicle core: restore"),
    ]
    for owner, attribute, label in parts:
        _timed(owner, attribute, label, totals, counts)
    from railcosim_fmus.vehicle import stepper as vehicle_stepper

    _timed(vehicle_stepper.StepPlan, "step", "vehicle physics: step", totals, counts)
    del vehicle_model
    initialize = master.Master.initialize

    def initialize_then_count(self, *args, **kwargs):
        initialize(self, *args, **kwargs)
        totals.clear()
        counts.clear()  # the loop only, from the end of the initialisation

    master.Master.initialize = initialize_then_count
    run_master = api.run_master
    loop: dict[str, float] = {}

    def timed_loop(*args, **kwargs):
        wall, cpu = time.perf_counter(), time.process_time()
        try:
            return run_master(*args, **kwargs)
        finally:
            loop["wall"] = time.perf_counter() - wall
            loop["cpu"] = time.process_time() - cpu

    api.run_master = timed_loop
    with tempfile.TemporaryDirectory(prefix="bench_speed_parts_") as work:
        case = dataclasses.replace(
            load_case(bench_speed._case_file(Path(work), name, coupling)), stop_time=stop)
        result = api.run_case(case, output_dir=None, progress=False)
    steps = len(result.steps["step"])
    passes = result.mean_iterations * steps
    print(f"\n{name} ({coupling or 'the case coupling'}), {stop:g} s simulated through fmpy: "
          f"{steps} steps, "
          f"{passes / steps:.3f} passes per step; loop wall {loop['wall']:.2f} s "
          f"({loop['wall'] / steps * 1e3:.2f} ms per step), CPU {loop['cpu']:.2f} s; load "
          f"{os.getloadavg()[0]:.2f} (1 min)\n")
    print("| part | calls per step | us per pass | ms per step |")
    print("|---|---|---|---|")
    for key in sorted(totals, key=lambda k: -totals[k]):
        print(f"| {key} | {counts[key] / steps:.2f} | {totals[key] / passes * 1e6:.1f} | "
              f"{totals[key] / steps * 1e3:.3f} |")
    kinds = {call: sum(n for key, n in counts.items() if key.startswith(f"FMI {call} "))
             for call in FMI_CALLS}
    print("\nFMI calls per step (both FMUs): " + ", ".join(
        f"{call} {n / steps:.2f}" for call, n in kinds.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bays", type=int, default=100)
    ap.add_argument("--steps", type=int, default=200, help="steps per block")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--passes", type=float, default=3.24)
    ap.add_argument("--loop", choices=("ci30", "paper"), default=None,
                    help="time the parts of the co-simulation loop of this case through fmpy")
    ap.add_argument("--stop", type=float, default=0.1, help="simulated seconds of --loop")
    ap.add_argument("--acceleration", choices=("iqn-ils", "newton", "auto"), default=None,
                    help="coupling method of --loop (default: the case's)")
    args = ap.parse_args()
    if args.loop:
        loop_parts(args.loop, args.stop, args.acceleration)
        return
    print(f"load: {os.getloadavg()[0]:.2f} (1 min) on {os.cpu_count()} cores; {args.bays} bays, "
          f"{args.passes} passes per step, blocks of {args.steps} steps, best of "
          f"{args.repeats}")
    tracks = {v: _track(v, args.bays) for v in ("old", "new")}
    vehicles = {v: _vehicle(v) for v in ("old", "new")}
    best: dict[tuple[str, str], float] = {}
    k0 = 1
    for _ in range(args.repeats):
        for variant in ("old", "new"):
            total = args.steps * args.passes
            step, state = _track_block(tracks[variant], k0, args.steps, args.passes)
            for part, value in (("track do_step + outputs", step), ("track snapshot + restore",
                                                                       state)):
                key = (part, variant)
                best[key] = min(best.get(key, float("inf")), value / total * 1e6)
            step, state = _vehicle_block(vehicles[variant], args.steps, args.passes)
            for part, value in (("vehicle do_step + outputs", step),
                                ("vehicle snapshot + restore", state)):
                key = (part, variant)
                best[key] = min(best.get(key, float("inf")), value / total * 1e6)
        k0 += args.steps
    print("\n| part (per pass) | old us | new us | old / new |")
    print("|---|---|---|---|")
    for part in ("track do_step + outputs", "track snapshot + restore",
                 "vehicle do_step + outputs", "vehicle snapshot + restore"):
        old, new = best[(part, "old")], best[(part, "new")]
        print(f"| {part} | {old:.0f} | {new:.0f} | {old / new:.2f} |")
    total_old = sum(v for (_, var), v in best.items() if var == "old")
    total_new = sum(v for (_, var), v in best.items() if var == "new")
    print(f"| sum | {total_old:.0f} | {total_new:.0f} | {total_old / total_new:.2f} |")
    track = tracks["new"].setup().track
    print(f"\nnew track: geometry computed {track.geometry_misses} times, reused "
          f"{track.geometry_hits} times; compiled kernel: {track.compiled}")


if __name__ == "__main__":
    main()
