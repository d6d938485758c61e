"""The 30-bay rigid-base case at 200 km/h run through CoFmuPy 1.0.0 (issue 20; docs/hosts.md).

CoFmuPy is not a project dependency (its wheel installs top-level ``tests`` and ``docs``
packages): install it into a separate venv, e.g.::

    python -m venv /work/wt/cofmupy-venv && /work/wt/cofmupy-venv/bin/pip install cofmupy==1.0.0

Run this script with the project's venv: it builds the two FMUs, computes the track's static
rail deflection under the default wheel loads (the consistent start values), and then runs
itself with ``--run`` in the CoFmuPy venv (``--cofmupy-python``), once per configuration:

* ``naive``: only what a CoFmuPy user can set without knowing the project (bays and subsoil; the
  connected inputs start at CoFmuPy's 0);
* ``consistent``: the connected inputs also get consistent start values (wheel positions,
  static wheel load, static rail deflection).

CoFmuPy 1.0.0 sets every value with fmi2SetReal; the FMUs refuse that for Integer and String
variables (logged error). To set ``bays`` and ``subsoil`` the run patches CoFmuPy's
``Fmu2Handler._set_variable`` to call the setter of the variable's type (one function).

Figures: first, smallest and largest force of contact[1] (the force after each step) and the
largest |force - static load| over the run, for Jacobi and Gauss-Seidel, and for the same
Jacobi coupling in a plain fmpy loop where the FMUs start from their own consistent values
(``FMU own``: only bays and subsoil set), printed as one table.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import tempfile
import time
from pathlib import Path

STATIC_WHEEL_LOAD = 18250.0 / 2 * 9.81
STEP = 1e-5
STOP = 0.02
BAYS = 30


def _build(out: Path) -> dict[str, str]:
    from railcosim.build.fmubuild import build_project_fmu

    return {"vehicle": str(build_project_fmu("vehicle", out)),
            "track": str(build_project_fmu("track_ground", out))}


def _static_rail(track_fmu: str, cache: str) -> list[float]:
    """The track's static contact[i].rail_z under the default loads at the default positions."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(track_fmu)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(track_fmu),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="statics")
    ref = {v.name: v.valueReference for v in md.modelVariables}
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setInteger([ref["bays"]], [BAYS])
    fmu.setString([ref["subsoil"], ref["cache_directory"]], ["rigid", cache])
    values = fmu.getReal([ref["contact[1].rail_z"], ref["contact[2].rail_z"]])
    fmu.freeInstance()
    return values


def _fmpy_reference(fmus: dict[str, str], cache: str) -> dict:
    """The same coupling (Jacobi, one step delay) in a plain fmpy loop with only bays and subsoil
    set: the FMUs start from their own consistent values (docs/hosts.md)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    instances = {}
    for key, path in fmus.items():
        md = read_model_description(path)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=key)
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        instances[key] = (fmu, {v.name: v.valueReference for v in md.modelVariables})
    track, tref = instances["track"]
    vehicle, vref = instances["vehicle"]
    track.setInteger([tref["bays"]], [BAYS])
    track.setString([tref["subsoil"], tref["cache_directory"]], ["rigid", cache])
    for fmu, _ in instances.values():
        fmu.exitInitializationMode()
    to_track = [f"contact[{i}].{q}" for i in (1, 2) for q in ("x", "force")]
    to_vehicle = [f"contact[{i}].{q}" for i in (1, 2) for q in ("rail_z", "rail_vz")]
    forces = []
    started = time.perf_counter()
    t = 0.0
    for _ in range(round(STOP / STEP)):
        v_out = vehicle.getReal([vref[n] for n in to_track])
        t_out = track.getReal([tref[n] for n in to_vehicle])
        track.setReal([tref[n] for n in to_track], v_out)
        vehicle.setReal([vref[n] for n in to_vehicle], t_out)
        vehicle.doStep(t, STEP)
        track.doStep(t, STEP)
        t += STEP
        forces.append(vehicle.getReal([vref["contact[1].force"]])[0])
    return {"steps": len(forces), "seconds": time.perf_counter() - started, "stopped": None,
            "first": forces[0], "min": min(forces), "max": max(forces),
            "max_deviation": max(abs(f - STATIC_WHEEL_LOAD) for f in forces)}


def _row(start: str, method: str, r: dict) -> str:
    def fmt(value, spec=".0f"):
        return "-" if value is None else format(value, spec)

    return (f"{start:<11} {method:<13} {r['steps']:>6} {r['seconds']:>6.1f} "
            f"{fmt(r['first']):>10} {fmt(r['min']):>10} {fmt(r['max']):>10} "
            f"{fmt(r['max_deviation']):>12}  {r['stopped'] or ''}")


def _config(fmus: dict[str, str], cache: str, method: str, rail: list[float] | None) -> dict:
    track_init = {"bays": BAYS, "subsoil": "rigid", "cache_directory": cache}
    vehicle_init: dict = {}
    if rail is not None:
        for i in (1, 2):
            track_init[f"contact[{i}].x"] = 9.0023 - 2.9 * (i - 1)
            track_init[f"contact[{i}].force"] = STATIC_WHEEL_LOAD
            vehicle_init[f"contact[{i}].rail_z"] = rail[i - 1]
            vehicle_init[f"contact[{i}].rail_vz"] = 0.0
    connections = []
    for i in (1, 2):
        for source, target, quantity in (("vehicle", "track", "x"), ("vehicle", "track", "force"),
                                         ("track", "vehicle", "rail_z"),
                                         ("track", "vehicle", "rail_vz")):
            name = f"contact[{i}].{quantity}"
            connections.append({"source": {"type": "fmu", "id": source, "variable": name,
                                           "unit": ""},
                                "target": {"type": "fmu", "id": target, "variable": name,
                                           "unit": ""}})
    return {
        "fmus": [{"id": "vehicle", "name": "vehicle", "path": fmus["vehicle"],
                  "initialization": vehicle_init},
                 {"id": "track", "name": "track", "path": fmus["track"],
                  "initialization": track_init}],
        "connections": connections,
        "edge_sep": "->",
        "cosim_method": method,
    }


def _run_cofmupy(config: dict) -> dict:
    """Inside the CoFmuPy venv: run the configuration, return the force figures."""
    from cofmupy import Coordinator
    from cofmupy.wrappers import Fmu2Handler

    def typed_set(self, name, value):  # CoFmuPy 1.0.0 sets everything with fmi2SetReal
        variable = self.var_name2attr[name]
        value = value[-1] if isinstance(value, list) else value
        setter = {"Integer": self.fmu.setInteger, "String": self.fmu.setString,
                  "Boolean": self.fmu.setBoolean}.get(variable.type, self.fmu.setReal)
        setter([variable.valueReference], [value])

    Fmu2Handler._set_variable = typed_set
    coordinator = Coordinator()
    coordinator.start(config)
    started = time.perf_counter()
    forces = []
    discarded = None
    try:
        while coordinator.master.current_time < STOP - STEP / 2:
            coordinator.do_step(STEP)
            force = coordinator.master.get_outputs()["vehicle"]["contact[1].force"][-1]
            forces.append(float(force))
    except Exception as error:  # the FMU discarded a step (fmpy raises on fmi2Discard)
        discarded = f"{type(error).__name__}: {error}"
    seconds = time.perf_counter() - started
    finite = [f for f in forces if math.isfinite(f)]
    return {"steps": len(forces), "seconds": seconds, "stopped": discarded,
            "first": forces[0] if forces else None,
            "max_deviation": max((abs(f - STATIC_WHEEL_LOAD) for f in finite), default=None),
            "min": min(finite, default=None), "max": max(finite, default=None)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cofmupy-python", default="/work/wt/cofmupy-venv/bin/python")
    parser.add_argument("--run", help="(internal) JSON configuration to run in CoFmuPy")
    args = parser.parse_args()
    if args.run:
        print(json.dumps(_run_cofmupy(json.loads(Path(args.run).read_text()))))
        os._exit(0)  # skip interpreter teardown with live pythonfmu instances
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    with tempfile.TemporaryDirectory(prefix="railcosim_cofmupy_") as temp:
        fmus = _build(Path(temp))
        cache = str(Path(temp) / "modal")
        rail = _static_rail(fmus["track"], cache)
        print(f"static rail_z under the default loads: {rail[0]:.6e}, {rail[1]:.6e} m")
        print(f"{'start':<11} {'method':<13} {'steps':>6} {'s':>6} {'first N':>10} "
              f"{'min N':>10} {'max N':>10} {'max |F-P| N':>12}  stopped")
        for start, start_rail in (("naive", None), ("consistent", rail)):
            for method in ("jacobi", "gauss_seidel"):
                config_file = Path(temp) / f"{start}_{method}.json"
                config_file.write_text(json.dumps(_config(fmus, cache, method, start_rail)))
                done = subprocess.run([args.cofmupy_python, __file__, "--run", str(config_file)],
                                      capture_output=True, text=True, env=os.environ)
                lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
                if not lines:
                    print(f"{start:<11} {method:<13} failed: {done.stderr[-600:]}")
                    continue
                print(_row(start, method, json.loads(lines[-1])))
        print(_row("FMU own", "fmpy jacobi", _fmpy_reference(fmus, cache)))


if __name__ == "__main__":
    main()
