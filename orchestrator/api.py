"""Convenience level: load FMUs, connect, run, get results.

Three levels, as in FMPy: `run(...)` / `run_case(case)` on top of the step loop
`Master.advance()` (driven here by `run_master`) on top of the thin `FmuSlave` wrapper.
"""

from __future__ import annotations

import errno
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from signal import SIGINT

import numpy as np

from .case import Case
from .connections import Connection, connect_by_name
from .errors import CouplingError, SettingsError, StepSizeTooSmallError
from .fmu import FmuSlave
from .interrupts import RunInterrupted, stop_signals
from .master import Master, exact
from .recording import Recorder, Result
from .schedule import error_warning
from .settings import CouplingSettings, StepControl
from .slave import Slave


class CouplingErrorWarning(UserWarning):
    """The run's local error estimate of the interface exceeded the step control's tolerance."""


def load_slaves(fmus: Mapping[str, str | Path]) -> list[FmuSlave]:
    """Load every FMU ({instance name: path}); all load problems are reported together."""
    slaves: list[FmuSlave] = []
    problems: list[str] = []
    try:
        for name, path in fmus.items():
            try:
                slaves.append(FmuSlave.load(path, name))
            except CouplingError as error:
                problems.extend(error.problems)
        if problems:
            raise CouplingError(problems)
    except BaseException:  # a load problem, another error or an interrupt: free what loaded
        for slave in slaves:
            slave.free()
        raise
    return slaves


def run_master(master: Master, until: float | None = None, recorder: Recorder | None = None,
               progress: bool = False) -> Recorder:
    """Advance `master` to `until` (default: its stop time), recording as it goes.

    Can be called again on the same master and recorder to continue a paused run. The
    recorder is not closed here (see `run`).
    """
    from tqdm import tqdm

    recorder = recorder if recorder is not None else Recorder()
    if not master.initialized:
        master.initialize()
    if not recorder.names:
        recorder.start(master.interface_names + master.record_names)
    if master.step_index == 0 and not recorder.result().time.size:
        recorder.record(float(master.time), np.concatenate([master.values,
                                                             master.read_records()]))
    # exact once (not at every advance); the loop compares the floats of the exact times
    end = master.stop_time if until is None else exact(until)
    now, end_time = float(master.time), float(end)
    with tqdm(total=end_time - now, delay=2.0, disable=not progress, unit="s",
              bar_format="{l_bar}{bar}| {n:.4g}/{total:.4g} s simulated [{elapsed}<{remaining}]"
              ) as bar:
        update = bar.update if progress else None  # (a disabled bar's update does nothing)
        while now < end_time:
            stats = master.advance(end)
            now = stats.time  # float(master.time)
            recorder.record_step(stats)
            if master.at_output_time():
                recorder.record(stats.time, np.concatenate([master.values,
                                                            master.read_records()]))
            if update is not None:
                update(stats.step_size)
    return recorder


def run(
    fmus: Mapping[str, str | Path] | Sequence[Slave],
    stop_time: float,
    step_control: StepControl,
    settings: CouplingSettings | None = None,
    connections: Sequence[Connection] | None = None,
    interface: Sequence[str] = ("*",),
    start_values: Mapping[str, Mapping[str, object]] | None = None,
    records: Sequence[str] = (),
    start_time: float = 0.0,
    output_interval: float | None = None,
    output_dir: str | Path | None = None,
    progress: bool = False,
    write_mat: bool = True,
    input_modes: Mapping[str, str] | None = None,
) -> Result:
    """Couple FMUs (or slaves) and run them from start_time to stop_time.

    `fmus` maps instance names to FMU paths, in Gauss-Seidel order (or is a list of
    already loaded slaves). Without `connections`, inputs matching the `interface` patterns
    are fed by the same-named outputs of the other FMUs. `records` are extra 'slave.variable'
    names. With `output_dir`, results.csv / steps.csv are written while the run goes and
    results.mat at the end; the files are complete up to the last accepted step also when
    the run stops with an error. `input_modes` ({instance name: mode}) overrides how an
    FMU's inputs are fed (`settings.INPUT_MODES`; default: from its model description). The
    slaves are freed at the end. Ctrl-C (SIGINT, while Python's default handler is in place)
    stops the run between two FMU calls with `interrupts.RunInterrupted`, never inside one.
    """
    folder = Path(output_dir) if output_dir is not None else None
    created = folder is not None and not folder.exists()
    if folder is not None:
        prepare_output_dir(folder)
    try:
        with stop_signals((SIGINT,), only_default=True):
            return _run(fmus, stop_time, step_control, settings, connections, interface,
                        start_values, records, start_time, output_interval, output_dir,
                        progress, write_mat, input_modes)
    except BaseException:
        if created and folder is not None and not any(folder.iterdir()):
            folder.rmdir()  # the run stopped before any output
        raise


def prepare_output_dir(output_dir: str | Path, label: str | None = None) -> Path:
    """Create the results folder (and its parents); a SettingsError names it (``label``,
    default "output folder <path>") if it cannot be created or written, before any FMU is
    loaded."""
    folder = Path(output_dir)
    label = label or f"output folder {folder}"
    existing = next((p for p in (folder, *folder.parents) if p.exists()), None)
    if existing is not None and not existing.is_dir():
        raise SettingsError(f"{label}: cannot be created ({existing} is a file)")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if not os.access(folder, os.W_OK | os.X_OK):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))
    except OSError as error:
        raise SettingsError(f"{label}: cannot be created or written "
                            f"({error.strerror or error})") from None
    return folder


def _run(fmus: Mapping[str, str | Path] | Sequence[Slave], stop_time: float,
         step_control: StepControl, settings: CouplingSettings | None,
         connections: Sequence[Connection] | None, interface: Sequence[str],
         start_values: Mapping[str, Mapping[str, object]] | None, records: Sequence[str],
         start_time: float, output_interval: float | None, output_dir: str | Path | None,
         progress: bool, write_mat: bool, input_modes: Mapping[str, str] | None) -> Result:
    slaves = load_slaves(fmus) if isinstance(fmus, Mapping) else list(fmus)
    master = None
    try:
        problems: list[str] = []
        if connections is None:
            connections, problems = connect_by_name(slaves, interface)
        record_pairs = []
        for name in records:
            slave_name, _, var_name = name.partition(".")
            if not var_name:
                problems.append(f"recorded variable {name!r}: write it 'slave.variable'")
            else:
                record_pairs.append((slave_name, var_name))
        master = Master(slaves, connections, step_control, settings, start_time, stop_time,
                        start_values, record_pairs, output_interval, known_problems=problems,
                        input_modes=input_modes)
        recorder = Recorder(output_dir, write_mat=write_mat)
        try:
            run_master(master, recorder=recorder, progress=progress)
        except (StepSizeTooSmallError, RunInterrupted) as error:
            if output_dir is not None:
                error.results_path = str(Path(output_dir))
            raise
        finally:
            recorder.close()
        result = recorder.result()
        report = master.error_report()
        message = error_warning(report)
        if message is not None:
            warnings.warn(message, CouplingErrorWarning, stacklevel=2)
        return replace(result, coupling_error=report)
    finally:
        if master is not None:
            master.close()
        else:
            for slave in slaves:
                slave.free()


def run_case(case: Case, output_dir: str | Path | None = None,
             progress: bool | None = None) -> Result:
    """Run a case from `railcosim_orchestrator.case.load_case` (arguments override the case)."""
    return run(
        case.fmus,
        case.stop_time,
        case.step_control,
        case.settings,
        connections=case.connections,
        interface=case.interface,
        start_values=case.start_values,
        records=case.records,
        start_time=case.start_time,
        output_interval=case.output_interval,
        output_dir=output_dir if output_dir is not None else case.output_dir,
        progress=case.progress if progress is None else progress,
        write_mat=case.write_mat,
        input_modes=case.input_modes,
    )
