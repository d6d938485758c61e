"""Regression test: FMU log messages after orchestrator wrappers were garbage-collected.

fmpy's addLoggerProxy (native code in fmpy/logging) keeps one process-wide pointer to the
Python logger it wraps. The orchestrator used to proxy a fresh set of callbacks per FmuSlave;
once such a wrapper was collected, the next message through any proxied callbacks (fmpy's own
default callbacks, or another wrapper's) called freed memory and the process died with
SIGSEGV. The scenario runs in a child process so that a crash fails the test instead of
killing pytest.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

SCENARIO = textwrap.dedent("""
    import gc, json, logging, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from railcosim_orchestrator.fmu import FmuSlave

    path = sys.argv[1]
    messages = []

    class Keep(logging.Handler):
        def emit(self, record):
            messages.append(record.getMessage())

    fmu_log = logging.getLogger("railcosim_orchestrator.fmu")
    fmu_log.addHandler(Keep())
    fmu_log.setLevel(logging.DEBUG)

    def discard_a_step(slave):
        slave.setup_experiment(0.0, None)
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
        return slave.do_step(5.0, 1e-3)  # wrong communication point: logged discard

    # wrappers made, used and dropped: nothing of them may stay reachable by the FMUs
    for k in range(4):
        slave = FmuSlave.load(path, f"dropped{k}")
        assert not discard_a_step(slave)
        slave.free()
        del slave
    gc.collect()

    # 1. an FMU on fmpy's own default callbacks logs (fmpy prints it to stdout)
    md = read_model_description(path)
    plain = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plain")
    plain.instantiate(loggingOn=True)
    plain.setupExperiment(startTime=0.0)
    plain.enterInitializationMode()
    plain.exitInitializationMode()
    try:
        plain.doStep(currentCommunicationPoint=5.0, communicationStepSize=1e-3)
    except Exception:
        pass
    sys.stdout.flush()

    # 2. a new wrapper logs, and so does one whose sibling was dropped meanwhile
    first, second = FmuSlave.load(path, "alive1"), FmuSlave.load(path, "alive2")
    assert not discard_a_step(first)
    first.free()
    del first
    gc.collect()
    assert not discard_a_step(second)
    second.free()
    print("MESSAGES " + json.dumps(messages))
""")


@pytest.fixture(params=["c", "pythonfmu"])
def logging_fmu(request: pytest.FixtureRequest) -> Path:
    """A C FMU (printf-style messages) and a pythonfmu FMU (plain messages)."""
    if request.param == "c":
        return request.getfixturevalue("c_vehicle_fmu")
    return request.getfixturevalue("vehicle_fmu")


def test_fmu_messages_after_wrappers_were_collected_do_not_crash(logging_fmu: Path) -> None:
    done = subprocess.run([sys.executable, "-c", SCENARIO, str(logging_fmu)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, (
        f"child exited with {done.returncode} (-11: segmentation fault)\n"
        f"stdout:\n{done.stdout}\nstderr:\n{done.stderr}")
    lines = done.stdout.splitlines()
    # fmpy's default callbacks still print, as fmpy does, with printf arguments formatted
    (printed,) = [line for line in lines if line.startswith("[DISCARD]")]
    assert "communication point 5" in printed
    (record_line,) = [line for line in lines if line.startswith("MESSAGES ")]
    messages = json.loads(record_line.removeprefix("MESSAGES "))
    # each orchestrator instance's message reached `logging` under its own name, once
    names = [f"dropped{k}" for k in range(4)] + ["alive1", "alive2"]
    discards = [m for m in messages if "communication point 5" in m]
    assert [m.split("]")[0].lstrip("[") for m in discards] == names
    # nothing of fmpy's default-callback instance went to the orchestrator's logger
    assert not any(m.startswith("[plain]") for m in messages)
