"""A host that does not link libpython needs it preloaded for the pythonfmu FMUs (issue 8).

pythonfmu's binary (``binaries/linux64/<model>_pythonfmu.so``) leaves every Python C-API symbol
undefined: it expects the host process to provide libpython. Python hosts (fmpy, libcosimpy,
the project master) do; a C or C++ tool does not, and loading it fails (the status shim in
front of it, ``binaries/linux64/<model>.so``, loads; its fmi2Instantiate returns NULL with
dlopen's "undefined symbol" reason logged for ``<model>_pythonfmu.so``). The FMU
then works once libpython is preloaded (``LD_PRELOAD``) and the embedded interpreter finds
the Python installation and the packages the FMU imports (numpy, scipy, pythonfmu):
``PYTHONHOME`` = that Python's prefix (sys.base_prefix) and ``PYTHONPATH`` = its
site-packages (needed in a venv). tests/c_host/fmi_host.c is such a host: plain C, dlopen,
FMI 2.0 calls, no Python anywhere in it.
"""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from railcosim_fmus.vehicle.parameters import x2000_parameters

HOST_SOURCE = Path(__file__).parent / "c_host" / "fmi_host.c"


def shared_libpython() -> Path | None:
    """The libpython of this interpreter, None if it is statically linked."""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        return None
    library = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    return library if library.is_file() else None


@pytest.fixture(scope="module")
def c_host(tmp_path_factory) -> Path:
    import fmpy

    compiler = shutil.which("gcc")
    assert compiler is not None, "the C host tests need gcc (as the C FMU tests do)"
    host = tmp_path_factory.mktemp("c_host") / "fmi_host"
    headers = Path(fmpy.__file__).parent / "c-code"
    done = subprocess.run([compiler, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror",
                           f"-I{headers}", str(HOST_SOURCE), "-o", str(host), "-ldl"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    # the host is a plain C program: it does not link libpython
    linked = subprocess.run(["ldd", str(host)], capture_output=True, text=True).stdout
    assert "libpython" not in linked
    return host


def run_host(host: Path, fmu: Path, folder: Path, env: dict[str, str], steps: int = 3,
             step: float = 1e-3) -> subprocess.CompletedProcess:
    """Run the C host on ``fmu`` with the Real outputs contact[1].x and contact[1].force."""
    description = read_model_description(str(fmu))
    references = {v.name: v.valueReference for v in description.modelVariables}
    unzipped = extract(str(fmu), unzipdir=str(folder))
    command = [str(host), unzipped, description.coSimulation.modelIdentifier, description.guid,
               repr(step), str(steps), str(references["contact[1].x"]),
               str(references["contact[1].force"])]
    return subprocess.run(command, capture_output=True, text=True, env=env, timeout=120)


def test_c_host_needs_libpython_preloaded(c_host, vehicle_fmu, tmp_path):
    library = shared_libpython()
    if library is None:
        pytest.skip("this Python is linked statically: there is no libpython to preload, so "
                    "a non-Python host cannot run pythonfmu FMUs with it")
    base = {key: value for key, value in os.environ.items()
            if key not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH")}

    # The host loads the status shim (binaries/linux64/<id>.so, no Python symbols); the shim
    # loads pythonfmu's library at fmi2Instantiate, which then fails with the reason logged.
    without = run_host(c_host, vehicle_fmu, tmp_path / "a", base)
    assert without.returncode == 3, without.stdout + without.stderr
    printed = without.stdout + without.stderr
    assert "fmi2Instantiate returned NULL" in printed
    assert "_pythonfmu.so: undefined symbol: _Py" in printed or \
        "_pythonfmu.so: undefined symbol: Py" in printed

    paths = [p for p in (*site.getsitepackages(), sysconfig.get_paths()["purelib"])
             if Path(p).is_dir()]
    env = {**base, "LD_PRELOAD": str(library), "PYTHONHOME": sys.base_prefix,
           "PYTHONPATH": os.pathsep.join(dict.fromkeys(paths))}
    done = run_host(c_host, vehicle_fmu, tmp_path / "b", env)
    assert done.returncode == 0, done.stderr
    rows = [[float(v) for v in line.split()] for line in done.stdout.splitlines()]
    assert len(rows) == 4
    vehicle = x2000_parameters()
    speed = 200 / 3.6  # the FMU's default speed parameter
    start = 9.0023  # its default first_wheel_position (the paper case)
    for t, x, force in rows:
        # static equilibrium on the rigid rail the unconnected inputs describe (z = 0)
        assert force == pytest.approx(vehicle.static_wheel_load, rel=1e-12)
        assert x == pytest.approx(start + speed * t, rel=1e-12, abs=1e-15)
