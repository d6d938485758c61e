"""Cost of one vehicle communication step: pure model and built FMU through fmpy.

Run: ``python benchmarks/bench_vehicle_fmu.py`` (builds the FMU into a temporary folder).
Prints microseconds per step for several communication step sizes; the FMU figure includes
fmi2SetReal of the four rail inputs, fmi2DoStep and fmi2GetReal of the two forces.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from railcosim_fmus.vehicle.model import (
    RailMotion,
    build_model,
    static_equilibrium,
    step,
    substep_count,
)
from railcosim_fmus.vehicle.parameters import VehicleParameters

from railcosim.build.fmubuild import build_project_fmu

STEP_SIZES = (2.5e-5, 1e-4, 5e-4, 1e-3)
REPEATS = 2000


def model_cost(step_size: float) -> float:
    model = build_model(VehicleParameters())
    state = static_equilibrium(model, np.zeros(2))
    rail = RailMotion.at_rest(np.zeros(2))
    start = time.perf_counter()
    for _ in range(REPEATS):
        state, _ = step(model, state, rail, step_size)
    return (time.perf_counter() - start) / REPEATS


def fmu_cost(path: Path, step_size: float) -> float:
    description = read_model_description(str(path))
    folder = extract(str(path))
    fmu = FMU2Slave(
        guid=description.guid,
        unzipDirectory=folder,
        modelIdentifier=description.coSimulation.modelIdentifier,
        instanceName="bench",
    )
    refs = {v.name: v.valueReference for v in description.modelVariables}
    inputs = [refs[f"contact[{i}].{q}"] for q in ("rail_z", "rail_vz") for i in (1, 2)]
    outputs = [refs["contact[1].force"], refs["contact[2].force"]]
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    t = 0.0
    start = time.perf_counter()
    for k in range(REPEATS):
        fmu.setReal(inputs, [0.0, 0.0, 0.0, 0.0])
        fmu.doStep(t, step_size)
        t = (k + 1) * step_size
        fmu.getReal(outputs)
    elapsed = (time.perf_counter() - start) / REPEATS
    fmu.terminate()
    fmu.freeInstance()
    shutil.rmtree(folder, ignore_errors=True)
    return elapsed


def main() -> None:
    model = build_model(VehicleParameters())
    with tempfile.TemporaryDirectory() as temp:
        path = build_project_fmu("vehicle", temp)
        print(f"max internal substep {model.max_substep:.3e} s")
        print("step size [s]  substeps  model [us]  FMU via fmpy [us]")
        for h in STEP_SIZES:
            print(
                f"{h:12.1e}  {substep_count(model, h):8d}  {model_cost(h) * 1e6:10.1f}"
                f"  {fmu_cost(path, h) * 1e6:17.1f}"
            )


if __name__ == "__main__":
    main()
