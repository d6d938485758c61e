"""Minimal reproducers of two process crashes in pythonfmu 0.7's C layer (docs/hosts.md).

Run: ``python benchmarks/pythonfmu_crash_reproducer.py``. Each case builds a tiny pythonfmu FMU
(no railcosim code in it), drives it with fmpy in a child process ``--runs`` times and prints
how the child ended: ``exit 0`` or ``crashed (signal 11)``. Nothing is asserted; the output
tells whether the installed pythonfmu still has the problem.

* ``reexec-raises``: pythonfmu's fmi2Instantiate imports the script and then executes its
  source a second time in the module's globals. If that second execution raises, the exception
  is left set and the next C-API call in the class search fails and is dereferenced: segfault
  inside fmi2Instantiate. In railcosim this happened when a build in the same process removed
  the FMU's adapter module from ``sys.modules``: the second execution imported a new adapter
  copy and its ``fmi_callbacks`` check raised.
* ``log-pending-at-free``: a message logged in ``__init__`` (or by any code whose messages
  pythonfmu has not yet passed on) is still queued at fmi2FreeInstance; the instance destructor
  passes it to the FMI logger object, which the component deleted just before: segfault
  inside fmi2FreeInstance.
* ``control``: the same FMU without either trigger (must end with ``exit 0``).
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

SCRIPT = textwrap.dedent('''\
    from pythonfmu import Fmi2Causality, Fmi2Slave, Real

    {module_code}

    class Probe(Fmi2Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.y = 1.0
            self.register_variable(Real("y", causality=Fmi2Causality.output))
            {init_code}

        def do_step(self, current_time, step_size):
            return True
    ''')

CASES = {
    # pythonfmu's builder imports the script once; the trigger fires only when the module's
    # globals already hold the class, i.e. in the C layer's second execution.
    "reexec-raises": ('if "Probe" in globals():\n'
                      '    raise RuntimeError("module code executed a second time")', "pass"),
    "log-pending-at-free": ("", 'self.log("instantiated")'),
    "control": ("", "pass"),
}

CHILD = textwrap.dedent('''\
    import sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    path = sys.argv[1]
    description = read_model_description(path)
    fmu = FMU2Slave(guid=description.guid, unzipDirectory=extract(path),
                    modelIdentifier=description.coSimulation.modelIdentifier,
                    instanceName="probe")
    fmu.instantiate(loggingOn=True)
    print("instantiated", flush=True)
    fmu.freeInstance()  # no other call: whatever __init__ logged is still queued
    print("freed", flush=True)
    ''')


def build(case: str, folder: Path) -> Path:
    """The case's FMU built with pythonfmu's own builder, in a child process."""
    module_code, init_code = CASES[case]
    source = folder / case / "probe.py"
    source.parent.mkdir(parents=True)
    source.write_text(SCRIPT.format(module_code=module_code, init_code=init_code))
    built = subprocess.run([sys.executable, "-c",
                            "import sys; from pythonfmu import FmuBuilder; "
                            "print(FmuBuilder.build_FMU(sys.argv[1], dest=sys.argv[2]))",
                            str(source), str(source.parent / "out")],
                           capture_output=True, text=True, check=True)
    return Path(built.stdout.strip().splitlines()[-1])


def outcome(fmu: Path) -> str:
    child = subprocess.run([sys.executable, "-c", CHILD, str(fmu)], capture_output=True,
                           text=True)
    if child.returncode < 0:
        return f"crashed (signal {-child.returncode}, {signal.Signals(-child.returncode).name})" \
            f" after {child.stdout.split() or ['nothing']}"
    return f"exit {child.returncode}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="child processes per case")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as temp:
        for case in CASES:
            fmu = build(case, Path(temp))
            results = [outcome(fmu) for _ in range(args.runs)]
            print(f"{case:20s} " + "; ".join(results))


if __name__ == "__main__":
    main()
