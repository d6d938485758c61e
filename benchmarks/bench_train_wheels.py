"""Passes per step and cost per step of a train co-simulation against its number of wheels.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/bench_train_wheels.py [--wheels 2 8 16 32]
[--vehicles bogies cars] [--bays 100] [--method modal|direct|segments]
[--acceleration iqn-ils|newton|auto]``.

``--bays``/``--method``: the track's length and its ``solver.method`` (issue 15's target of a
16-wheel train on 300 bays: ``--wheels 16 --vehicles cars --bays 300 --method direct``; the
modal method would first reduce a 300-bay model, about an hour). The real-time factor printed
is the wall time per step over the step, 1e-4 s.

For n wheels, n/2 bogie FMUs (X2000 power-car bogies) and, for n a multiple of 4, n/4 car
FMUs (the X2000 power car: carbody on two bogies) run at 200 km/h on the paper's 100-bay
track on stiff subsoil (its modal model from the cache, reduced first if missing) with the
n-contact track FMU; smooth rail, the paper's step 1e-4 s and coupling settings. So that 32
wheels fit on the 65 m track, every wheel here lies 1.8 m behind the one ahead: each bogie has
a 1.8 m wheelbase with 1.8 m to the next bogie, each car 1.8 m wheelbases with bogie centres
3.6 m apart (the same wheel positions for every n and both vehicle models; the cost does not
depend on them). Each run
first takes ``--warm-up`` steps (initialisation, the FMUs' first calls), then times
``--steps`` more in the same master: cost per step, passes per step (the master's Gauss-Seidel
passes over all FMUs, rejected attempts included) and their ratio, the cost of one pass. A
pass's cost grows at most linearly with the wheels if its increment per added wheel does not
grow with n (printed last).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

SPEED = 200.0 / 3.6  # m/s
SPACING = 1.8  # m between neighbouring wheels (wheelbase and the gap between bogies)


def _case_text(wheels: int, duration: float, vehicles: str = "bogies", bays: int = 100,
               method: str = "modal", acceleration: str | None = None) -> str:
    front = 2.5 + (wheels - 1) * SPACING + 1.0  # the last wheel 3.5 m from the track start
    coupling = f"[coupling]\nacceleration = \"{acceleration}\"\n" if acceleration else ""
    lines = [f"[simulation]\nstop_time = {duration!r}\n", "[step]\nmax_step = 1.0e-4\n",
             "[output]\ninterval = 1.0e-4\nprogress = false\nmat = false\n", coupling,
             f"[[fmu]]\nname = \"track\"\nparameters = {{ subsoil = \"stiff\", bays = {bays}, "
             f"irregularity = \"none\", \"solver.method\" = \"{method}\" }}\n",
             f"[train]\nspeed = {SPEED!r}\nfront_position = {front!r}\n"]
    per_vehicle = 2 if vehicles == "bogies" else 4
    for k in range(wheels // per_vehicle):
        if vehicles == "bogies":
            kind, parameters = "bogie", f"wheelbase = {SPACING!r}"
        else:
            kind = "power_car"
            parameters = f"wheelbase = {SPACING!r}, bogie_centre_distance = {2 * SPACING!r}"
        lines.append(f"[[train.vehicle]]\nname = \"{kind}{k + 1}\"\nkind = \"{kind}\"\n"
                     f"position = {per_vehicle * k * SPACING!r}\n"
                     f"parameters = {{ {parameters} }}\n")
    return "\n".join(lines)


def measure(wheels: int, warm_up: int, steps: int, folder: Path, vehicles: str = "bogies",
            bays: int = 100, method: str = "modal", acceleration: str | None = None
            ) -> dict[str, float | str]:
    """Cost per step (s), passes per step and cost per pass (s) of ``steps`` timed steps."""
    from railcosim_orchestrator.api import load_slaves, run_master
    from railcosim_orchestrator.master import Master
    from railcosim_orchestrator.recording import Recorder

    from railcosim.config import load_run_case
    from railcosim.study.simulate import prepare_track_model

    path = folder / f"train_{vehicles}_{wheels}.toml"
    path.write_text(_case_text(wheels, (warm_up + steps) * 1e-4, vehicles, bays, method,
                               acceleration))
    case = load_run_case(path, log=print)
    prepare_track_model(case, log=print)
    cosim = case.cosim
    slaves = load_slaves(cosim.fmus)
    master = Master(slaves, cosim.connections, cosim.step_control, cosim.settings,
                    cosim.start_time, cosim.stop_time, cosim.start_values, [],
                    cosim.output_interval, input_modes=cosim.input_modes)
    try:
        recorder = Recorder()
        run_master(master, until=warm_up * 1e-4, recorder=recorder)
        done = len(recorder.result().steps["step"])
        started = time.perf_counter()
        run_master(master, recorder=recorder)
        elapsed = time.perf_counter() - started
        passes = recorder.result().steps["total_iterations"][done:]
    finally:
        master.close()
    per_step = elapsed / len(passes)
    mean_passes = float(np.mean(passes))
    return {"vehicles": vehicles, "fmus": len(cosim.fmus), "wheels": wheels,
            "steps": len(passes), "per_step": per_step, "passes": mean_passes,
            "per_pass": per_step / mean_passes}


def _table(rows: list[dict]) -> None:
    print(f"\n{'vehicles':>8} {'wheels':>6} {'FMUs':>5} {'steps':>6} {'passes/step':>12} "
          f"{'ms/step':>9} {'x real time':>11} {'ms/pass':>9} {'ms/pass per wheel':>18}")
    for row in rows:
        print(f"{row['vehicles']:>8} {row['wheels']:6d} {row['fmus']:5d} {row['steps']:6d} "
              f"{row['passes']:12.2f} {1e3 * row['per_step']:9.1f} "
              f"{row['per_step'] / 1e-4:11.1f} {1e3 * row['per_pass']:9.2f} "
              f"{1e3 * row['per_pass'] / row['wheels']:18.3f}")
    increments = [(b["per_pass"] - a["per_pass"]) / (b["wheels"] - a["wheels"])
                  for a, b in zip(rows, rows[1:], strict=False)]
    print("increment of the cost of a pass per added wheel (ms): "
          + ", ".join(f"{a['wheels']}->{b['wheels']}: {1e3 * d:.3f}"
                      for a, b, d in zip(rows, rows[1:], increments, strict=False)))
    linear = all(d <= 1.25 * increments[0] for d in increments[1:]) if increments else True
    print("the cost of a pass grows at most linearly with the wheels: "
          + ("yes" if linear else "no") + " (each increment within 1.25 x the first)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--wheels", type=int, nargs="+", default=[2, 8, 16, 32])
    parser.add_argument("--vehicles", nargs="+", choices=("bogies", "cars"),
                        default=["bogies", "cars"])
    parser.add_argument("--warm-up", type=int, default=20)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--bays", type=int, default=100)
    parser.add_argument("--method", choices=("modal", "direct", "segments"), default="modal")
    parser.add_argument("--acceleration", choices=("iqn-ils", "newton", "auto"), default=None,
                        help="the coupling's acceleration (default: the case default)")
    args = parser.parse_args()
    print(f"track: {args.bays} bays, solver.method = {args.method}; coupling acceleration: "
          f"{args.acceleration or 'default'}")
    tables: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory() as folder:
        for vehicles in args.vehicles:
            counts = [n for n in args.wheels if n % (2 if vehicles == "bogies" else 4) == 0]
            tables[vehicles] = [measure(n, args.warm_up, args.steps, Path(folder), vehicles,
                                        args.bays, args.method, args.acceleration)
                                for n in counts]
    for rows in tables.values():
        _table(rows)
    if "bogies" in tables and "cars" in tables:
        by_wheels = {row["wheels"]: row for row in tables["bogies"]}
        print("\ncar FMUs against bogie FMUs at the same wheels (cost per step): " + ", ".join(
            f"{row['wheels']} wheels: {row['per_step'] / by_wheels[row['wheels']]['per_step']:.2f}"
            for row in tables["cars"] if row["wheels"] in by_wheels))


if __name__ == "__main__":
    main()
