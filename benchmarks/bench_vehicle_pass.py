"""Per-pass cost of the vehicle FMU cores, previous path against the whole-step plan.

The old and the new path run in alternating blocks in one process (both see the same load);
each figure is the best block of the repeats (time.perf_counter), in microseconds:

* ``step``: fmi2DoStep of the core (``VehicleFmuCore.do_step``);
* ``pass``: what the master does per coupling iteration on this FMU: set the rail inputs,
  step, read ``contact[i].force`` and ``contact[i].x`` through the FMU getters;
* ``state``: fmi2GetFMUstate once per step plus fmi2SetFMUstate in every pass after the first;
* ``jacobian``: reading the 2 n^2 step-Jacobian outputs once per step (their computation
  included, per step, not per pass).

Cases: the paper's bogie (2 wheels) and a 4-car train (four X2000 power-car cores, 16
wheels; per pass of all four), each with numba (``numba``) and without (``numpy``: the
previous path's numpy code against the plan's pure-Python fallback). ``old`` is
``whole_step = False``: the step of the code before the whole-step plan, ``model.reference_step``
on a ``RailMotion`` (its numba part ``rk4_hertz``, now running the shared substep routine
with the same results), outputs from ``evaluate``, the Jacobian from
``jacobian.step_jacobian``; the snapshot copy and the getters' float cache are the new ones
in both, so ``state`` and the reads are not the previous code's (bench_speed_parts.py
``--loop`` on the previous commit gives those). A step has ``--passes`` passes (the paper
case: 3.25), 0.1 ms steps, a rail moving some 30 um under every wheel.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_vehicle_pass.py [--steps 200] [--repeats 5]

Also printed: the cold compile time of the whole-step kernels (numba cache emptied into a
temporary folder first, in a child process) with ``--cold``.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

H = 1e-4


def _core(kind: str, whole_step: bool, compiled: bool):
    from railcosim_fmus.vehicle.car_fmu_core import car_fmu_core
    from railcosim_fmus.vehicle.fmu_core import VehicleFmuCore

    core = VehicleFmuCore(2) if kind == "bogie" else car_fmu_core("power")
    core.whole_step = whole_step
    core._compiled = compiled
    core.setup_experiment(0.0)
    assert core.exit_initialisation() is None
    getters = {spec.name: getter for spec, getter, _ in core.variables()}
    n = core.wheelset_count
    reads = [getters[f"contact[{i + 1}].{q}"] for i in range(n) for q in ("force", "x")]
    jacobian = [getter for name, getter in getters.items() if name.startswith("jacobian.")]
    return core, reads, jacobian


def _block(cores, first_step: int, steps: int, passes: float) -> dict[str, float]:
    """Seconds of each part over ``steps`` steps of every core in ``cores``."""
    totals = dict.fromkeys(("step", "pass", "state", "jacobian"), 0.0)
    clock = time.perf_counter
    for k in range(first_step, first_step + steps):
        t = k * H
        count = int(passes) + (1 if (k % 100) / 100 < passes - int(passes) else 0)
        for core, reads, jacobian in cores:
            n = core.wheelset_count
            started = clock()
            saved = core.snapshot()
            totals["state"] += clock() - started
            for p in range(count):
                if p:
                    started = clock()
                    core.restore(saved)
                    totals["state"] += clock() - started
                started = clock()
                for i in range(n):
                    phase = 0.3 * k + 0.7 * i
                    core._set_rail_z(i, 3e-5 * math.sin(phase) + 1e-9 * p)
                    core._set_rail_vz(i, 0.09 * math.cos(phase))
                before = clock()
                assert core.do_step(t, H) is None
                after = clock()
                for read in reads:
                    read()
                totals["pass"] += clock() - started
                totals["step"] += after - before
            started = clock()
            for read in jacobian:
                read()
            totals["jacobian"] += clock() - started
    return totals


def measure(steps: int, repeats: int, passes: float) -> list[tuple[str, str, float, float]]:
    """(case, part, old us, new us) per pass (the Jacobian per step)."""
    rows = []
    for kind, label, count in (("bogie", "bogie (2 wheels)", 1), ("car", "4-car train (16)", 4)):
        for compiled in (False, True):
            variants = {name: [_core(kind, name == "new", compiled) for _ in range(count)]
                        for name in ("old", "new")}
            best = {name: dict.fromkeys(("step", "pass", "state", "jacobian"), math.inf)
                    for name in variants}
            first = 0
            _block(variants["old"], first, 5, passes)  # warm up (kernels, caches)
            _block(variants["new"], first, 5, passes)
            first += 5
            for _ in range(repeats):
                for name, cores in variants.items():
                    got = _block(cores, first, steps, passes)
                    for part, seconds in got.items():
                        best[name][part] = min(best[name][part], seconds)
                first += steps
            engine = "numba" if compiled else "numpy"
            for part in ("step", "pass", "state", "jacobian"):
                per = steps if part == "jacobian" else steps * passes
                rows.append((f"{label}, {engine}", part, 1e6 * best["old"][part] / per,
                             1e6 * best["new"][part] / per))
    return rows


def cold_compile_seconds() -> float:
    """Seconds to compile the whole-step kernels with an empty kernel cache (child process)."""
    with tempfile.TemporaryDirectory() as folder:
        code = ("import time; t = time.perf_counter(); "
                "from railcosim_fmus.vehicle.kernels import compiled_vehicle_kernels; "
                "assert compiled_vehicle_kernels() is not None; "
                "print(time.perf_counter() - t)")
        env = {**os.environ, "RAILCOSIM_CACHE_DIR": folder, "NUMBA_CACHE_DIR": folder}
        done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                              text=True, check=True)
        return float(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--passes", type=float, default=3.25)
    parser.add_argument("--cold", action="store_true", help="also time a cold compile")
    args = parser.parse_args()
    rows = measure(args.steps, args.repeats, args.passes)
    print(f"{'case':<26} {'part':<9} {'old us':>10} {'new us':>10} {'old/new':>8}")
    for case, part, old, new in rows:
        unit = " per step" if part == "jacobian" else ""
        print(f"{case:<26} {part:<9} {old:10.1f} {new:10.1f} {old / new:8.1f}{unit}")
    if args.cold:
        print(f"cold compile of the whole-step kernels: {cold_compile_seconds():.1f} s")


if __name__ == "__main__":
    main()
