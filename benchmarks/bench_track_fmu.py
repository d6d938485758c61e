"""Cost of one track-ground communication step: pure model and built FMU through fmpy.

Run: ``python benchmarks/bench_track_fmu.py [--bays 100] [--subsoil stiff]`` (builds the FMU
into a temporary folder; the modal model comes from the modal cache, reduced first if it is
not there). Prints microseconds per step: MovingLoadTrack.step with the FMU's probes, and
through fmpy fmi2SetReal of the four contact inputs + fmi2DoStep + fmi2GetReal of rail_z and
rail_vz; then fmi2GetFMUstate + fmi2SetFMUstate + fmi2FreeFMUstate.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from railcosim_fmus.track_ground.dynamics import MovingLoadTrack
from railcosim_fmus.track_ground.fmu_core import load_modal_model, model_parameters

from railcosim.build.fmubuild import build_project_fmu

REPEATS = 2000
SPEED = 200.0 / 3.6
WHEEL_LOAD = 89.5e3


def positions(k: int, h: float, length: float) -> list[float]:
    x1 = 0.4 * length + SPEED * h * (k % 2000)
    return [x1, x1 - 2.9]


def model_cost(values: dict, h: float) -> tuple[float, int]:
    params, modal = model_parameters(values)
    model = load_modal_model(params, modal)
    k30 = min(30, params.mesh.bays)
    track = MovingLoadTrack(model, probes={"sleeper": [k30 - 1], "ballast_bottom": [k30 - 1],
                                           "rail": [params.sleeper_position(k30), 0.5]})
    length = params.track_length
    state = track.static_state(np.array(positions(0, h, length)), np.full(2, WHEEL_LOAD))
    start = time.perf_counter()
    for k in range(1, REPEATS + 1):
        state, _ = track.step(state, np.array(positions(k, h, length)), np.full(2, WHEEL_LOAD),
                              h)
    return (time.perf_counter() - start) / REPEATS, model.n_modes


def fmu_cost(path: Path, values: dict, h: float) -> tuple[float, float]:
    description = read_model_description(str(path))
    folder = extract(str(path))
    fmu = FMU2Slave(guid=description.guid, unzipDirectory=folder,
                    modelIdentifier=description.coSimulation.modelIdentifier,
                    instanceName="bench")
    refs = {v.name: v.valueReference for v in description.modelVariables}
    inputs = [refs[f"contact[{i}].{q}"] for q in ("x", "force") for i in (1, 2)]
    outputs = [refs[f"contact[{i}].{q}"] for q in ("rail_z", "rail_vz") for i in (1, 2)]
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setString([refs["subsoil"]], [values["subsoil"]])
    fmu.setInteger([refs["bays"], refs["probe_sleeper"]],
                   [values["bays"], min(30, values["bays"])])
    length = values["bays"] * 0.65
    fmu.setReal([refs["probe_rail_x"], refs["probe_soil_x"]], [0.5, 0.5])
    fmu.setReal(inputs, [*positions(0, h, length), WHEEL_LOAD, WHEEL_LOAD])
    fmu.exitInitializationMode()
    start = time.perf_counter()
    for k in range(1, REPEATS + 1):
        fmu.setReal(inputs, [*positions(k, h, length), WHEEL_LOAD, WHEEL_LOAD])
        fmu.doStep((k - 1) * h, h)
        fmu.getReal(outputs)
    step = (time.perf_counter() - start) / REPEATS
    start = time.perf_counter()
    for _ in range(REPEATS):
        state = fmu.getFMUstate()
        fmu.setFMUstate(state)
        fmu.freeFMUstate(state)
    rollback = (time.perf_counter() - start) / REPEATS
    fmu.terminate()
    fmu.freeInstance()
    shutil.rmtree(folder, ignore_errors=True)
    return step, rollback


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bays", type=int, default=100)
    parser.add_argument("--subsoil", choices=("stiff", "soft", "rigid"), default="stiff")
    parser.add_argument("--step", type=float, default=1e-4, help="communication step, s")
    args = parser.parse_args()
    values = {"subsoil": args.subsoil, "bays": args.bays}
    model_step, modes = model_cost(values, args.step)
    with tempfile.TemporaryDirectory() as temp:
        path = build_project_fmu("track_ground", temp)
        fmu_step, rollback = fmu_cost(path, values, args.step)
    print(f"{args.subsoil} subsoil, {args.bays} bays, {modes} modes, step {args.step:g} s")
    print(f"MovingLoadTrack.step (2 contacts, probes): {model_step * 1e6:8.1f} us")
    print(f"FMU via fmpy (set 4, doStep, get 4):       {fmu_step * 1e6:8.1f} us")
    print(f"FMU get + set + free state:                {rollback * 1e6:8.1f} us")


if __name__ == "__main__":
    main()
