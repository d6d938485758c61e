"""Stress check of pythonfmu 0.7's teardown abort and of the project's workaround
(railcosim_orchestrator.teardown): N processes, each loading the vehicle FMU K times, stepping,
freeing and exiting normally; counts the processes killed by SIGABRT/SIGSEGV at exit, without
and with the workaround.

    python benchmarks/bench_teardown_abort.py [--processes 40] [--instances 3]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = """
import shutil, sys
if sys.argv[2] == "workaround":
    import railcosim_orchestrator.teardown  # registers the atexit call
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
description = read_model_description(path)
for k in range(int(sys.argv[3])):
    folder = extract(path)
    fmu = FMU2Slave(guid=description.guid, unzipDirectory=folder,
                    modelIdentifier=description.coSimulation.modelIdentifier,
                    instanceName=f"vehicle{k}")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    for n in range(5):
        fmu.doStep(n * 1e-4, 1e-4)
    fmu.terminate()
    fmu.freeInstance()
    shutil.rmtree(folder, ignore_errors=True)
print("ok")
if sys.argv[2] == "workaround":  # the libraries still loaded (the first copy cannot unload)
    print("finalized", railcosim_orchestrator.teardown.finalize_loaded_pythonfmu())
"""


def count_aborts(fmu: Path, processes: int, instances: int, workaround: bool) -> tuple[int, int]:
    """(processes that crashed at or before exit, processes that completed the scenario)."""
    crashed = completed = 0
    mode = "workaround" if workaround else "plain"
    for _ in range(processes):
        done = subprocess.run([sys.executable, "-c", CHILD, str(fmu), mode, str(instances)],
                              capture_output=True, text=True, timeout=120)
        completed += "ok" in done.stdout
        crashed += done.returncode != 0
    return crashed, completed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--processes", type=int, default=40)
    parser.add_argument("--instances", type=int, default=3)
    args = parser.parse_args()
    from railcosim.build.fmubuild import build_project_fmu

    with tempfile.TemporaryDirectory() as folder:
        fmu = build_project_fmu("vehicle", folder)
        for workaround in (False, True):
            crashed, completed = count_aborts(fmu, args.processes, args.instances, workaround)
            print(f"{'with' if workaround else 'without'} the workaround: {crashed} of "
                  f"{args.processes} processes crashed ({completed} completed the scenario; "
                  f"{args.instances} instances each)")


if __name__ == "__main__":
    main()
