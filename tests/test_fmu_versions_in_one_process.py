"""Two FMUs of the same kind built by different railcosim versions in one process.

pythonfmu 0.7 executes the second FMU's script in the first one's module and instantiates that
module's class (docs/hosts.md, "Known pythonfmu 0.7 limitations"): before session 8 the
adapter's check raised there, which crashed the process, and had it not raised, the second FMU
would have run the first one's code. The adapter now makes the instantiation fail cleanly with
a message naming both adapter versions, in either order of loading (FMUs built before this
change, loaded second, still crash: their adapter raises). "Another version" is made here
from the built vehicle FMU: its packed adapter renamed to another fingerprint and its source
changed by one comment, as a build of changed adapter code would be.
"""

from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

LOAD_BOTH = """
import sys
from railcosim_orchestrator.errors import FmuCallError
from railcosim_orchestrator.fmu import FmuSlave

first = FmuSlave.load(sys.argv[1], "first")
first.setup_experiment(0.0, None)
first.enter_initialization_mode()
first.exit_initialization_mode()
try:
    FmuSlave.load(sys.argv[2], "second")
except FmuCallError as error:
    print("refused:", error)
    first.do_step(0.0, 1e-4)  # the first instance goes on
    print("first stepped")
    raise SystemExit(3)
print("second instantiated")
"""


def _other_version(fmu: Path, out: Path) -> Path:
    with zipfile.ZipFile(fmu) as archive:
        members = {info.filename: archive.read(info) for info in archive.infolist()}
    old = next(m.group(1) for name in members
               if (m := re.search(r"fmi_adapter_([0-9a-f]+)/", name)))
    new = "f" * len(old) if old != "f" * len(old) else "e" * len(old)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in members.items():
            if name.endswith(".py"):
                data = data.replace(f"fmi_adapter_{old}".encode(), f"fmi_adapter_{new}".encode())
            if name.endswith("glue.py"):
                data += b"\n# another version of the adapter\n"
            archive.writestr(name.replace(f"fmi_adapter_{old}", f"fmi_adapter_{new}"), data)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("order", ["built first", "other first"])
def test_another_versions_fmu_of_the_same_kind_is_refused_cleanly(vehicle_fmu, tmp_path, order):
    other = _other_version(vehicle_fmu, tmp_path / "other_version.fmu")
    first, second = (vehicle_fmu, other) if order == "built first" else (other, vehicle_fmu)
    result = subprocess.run([sys.executable, "-c", LOAD_BOTH, str(first), str(second)],
                            capture_output=True, text=True, timeout=300, check=False)
    assert result.returncode == 3, (result.returncode, result.stderr[-2000:])  # no segfault
    assert "fmi2Instantiate failed" in result.stdout and "first stepped" in result.stdout
    assert "cannot be instantiated: an FMU of the same kind built by another railcosim " \
           "version" in result.stderr
    versions = set(re.findall(r"fmi_adapter_([0-9a-f]{6,})", result.stderr))
    assert len(versions) == 2, versions  # the message names both adapters
