"""Run a railcosim case: prepare the track model, co-simulate, summarise, plot.

:func:`run_case` is what ``railcosim run`` does. The results folder gets:

* ``case.toml``: the complete case as run (an orchestrator case with absolute FMU paths);
* ``results.csv``, ``steps.csv``, ``results.mat``: the time series and the per-step statistics,
  written by the orchestrator while the run goes;
* ``irregularity_used.csv`` (+ ``.json``): the profile the track FMU used, scaled, when the
  case has an irregularity;
* ``summary.json``: :class:`railcosim.study.summary.RunSummary` (also returned);
* ``contact_forces.png``, ``rail_displacement.png``, ``sleeper_acceleration.png`` and, with an
  irregularity, ``irregularity.png`` (:mod:`railcosim.study.plots`).

Nothing is lost and nothing is mixed: a run refuses a results folder that is not empty unless
told to ``overwrite`` it, writes into a fresh sibling folder (``.<name>.partial-<pid>``) and
moves that into place when it ends. A run that fails or is interrupted (Ctrl-C) moves what it
has computed into place too, with a ``summary.json`` that says so: ``status`` ("failed" or
"interrupted"), ``reason`` and ``time_reached_s`` (the last output time written); a completed
run's ``summary.json`` has ``status`` "completed". With ``overwrite`` the old folder is
removed only when the new run's folder is ready to take its place.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from railcosim.config import RunCase
from railcosim.config.train import Wheel
from railcosim.study.summary import SETTLE_TIME, RunSummary, check_settle_time, summarise_series

if TYPE_CHECKING:
    from railcosim_orchestrator.recording import Result

__all__ = ["RunOutput", "RunVariables", "default_output_dir", "load_run_output",
           "prepare_track_model", "run_case", "COMPLETED", "FAILED", "INTERRUPTED"]

COMPLETED, FAILED, INTERRUPTED = "completed", "failed", "interrupted"
"""The ``status`` of a run in its summary.json."""


@dataclass(frozen=True)
class RunVariables:
    """Names of the recorded series of a case ('instance.variable'); wheel k = 1..n is the
    k-th wheel of the train (track contact slot k, the leading wheel first)."""

    track: str
    train: tuple[Wheel, ...]

    @classmethod
    def of(cls, case: RunCase) -> RunVariables:
        return cls(case.track_name, case.wheels)

    @property
    def wheels(self) -> int:
        """Number of wheels."""
        return len(self.train)

    def force(self, wheel: int) -> str:
        """Contact force of wheel 1..n (N)."""
        return self.train[wheel - 1].force

    def position(self, wheel: int) -> str:
        return self.train[wheel - 1].position

    def irregularity(self, wheel: int) -> str:
        return f"{self.track}.contact[{self.train[wheel - 1].slot}].irregularity"

    @property
    def rail_displacement(self) -> str:
        """Rail deflection above the probe sleeper (m, downward)."""
        return f"{self.track}.probe.rail_at_sleeper.z"

    @property
    def sleeper_displacement(self) -> str:
        return f"{self.track}.probe.sleeper.z"

    @property
    def sleeper_acceleration(self) -> str:
        return f"{self.track}.probe.sleeper.az"

    @property
    def soil_displacement(self) -> str:
        """Soil-surface probe displacement (m, downward; zero on a rigid base)."""
        return f"{self.track}.probe.soil_surface.z"


@dataclass
class RunOutput:
    """A finished run: its case, the recorded result, the summary and the files written."""

    case: RunCase
    result: Result
    summary: RunSummary
    directory: Path
    files: dict[str, Path] = field(default_factory=dict)

    @property
    def variables(self) -> RunVariables:
        return RunVariables.of(self.case)

    @property
    def time(self) -> np.ndarray:
        return self.result.time

    def __getitem__(self, name: str) -> np.ndarray:
        return self.result[name]

    def sleeper_passing_times(self) -> list[float]:
        """Times (s) at which wheel 1, 2, ... is above the probe sleeper."""
        problem = self.case.problem
        x = problem.track.sleeper_position(problem.probes.sleeper)
        start = problem.wheel_positions(problem.start_time)
        return [float(problem.start_time + (x - x0) / problem.speed) for x0 in start]


def load_run_output(directory: str | Path, settle_time: float | None = None) -> RunOutput:
    """A finished run read back from its results folder (``case.toml``, ``results.csv``,
    ``steps.csv``, ``summary.json``), e.g. to redraw figures without running again. The
    summary is recomputed from the series, with ``settle_time`` (default: the one the stored
    summary used); the run statistics come from ``summary.json``."""
    from dataclasses import replace

    from railcosim_orchestrator.recording import read_csv_result

    from railcosim.config import load_run_case

    directory = Path(directory)
    stored = json.loads((directory / "summary.json").read_text())
    case = replace(load_run_case(directory / "case.toml"), name=stored["case"])
    result = read_csv_result(directory)
    if settle_time is None:
        settle_time = max(float(stored["window_s"][0]) - float(result.time[0]), 0.0)
    summary = replace(_summarise(case, result, settle_time, stored.get("run", {})),
                      coupling_error=stored.get("coupling_error"))
    files = {key: directory / name for key, name in _FILES.items()
             if (directory / name).is_file()}
    return RunOutput(case, result, summary, directory, files)


_FILES = {"case": "case.toml", "results": "results.csv", "steps": "steps.csv",
          "summary": "summary.json", "irregularity": "irregularity_used.csv",
          "plot_contact_forces": "contact_forces.png",
          "plot_rail_displacement": "rail_displacement.png",
          "plot_sleeper_acceleration": "sleeper_acceleration.png",
          "plot_irregularity": "irregularity.png"}


def _summarise(case: RunCase, result, settle_time: float, run: dict) -> RunSummary:
    names = RunVariables.of(case)

    def recorded(name: str) -> np.ndarray | None:  # the metrics' probes, where recorded
        return result[name] if name in result.names else None

    return summarise_series(
        case.name, result.time,
        [result[names.force(i)] for i in range(1, names.wheels + 1)],
        result[names.rail_displacement], result[names.sleeper_acceleration],
        [wheel.static_load for wheel in case.wheels], case.problem.probes.sleeper,
        settle_time=settle_time, run=run,
        sleeper_displacement=recorded(names.sleeper_displacement),
        soil_displacement=recorded(names.soil_displacement))


def default_output_dir(case: RunCase) -> Path:
    """``[output].directory`` of the case, else ``results/<case name>`` in the working folder."""
    return case.cosim.output_dir or Path("results") / case.name


def prepare_track_model(case: RunCase, log: Callable[[str], None] | None = None) -> float:
    """Make sure the case's modal track-ground model is in the modal cache (reduce it if not:
    a minute or a few for the paper's track, once); return the time taken (s).

    The track FMU then loads it from the cache in its initialisation. Doing it here lets the
    command say what is going on before the co-simulation's progress bar starts.
    """
    from railcosim_fmus.track_ground.cache import cache_dir, cache_key
    from railcosim_fmus.track_ground.fmu_core import load_modal_model

    if case.track_method != "modal":  # 'direct', 'segments': no modal model to prepare
        return 0.0
    problem = case.problem
    folder = problem.cache_directory or cache_dir()
    cached = (Path(folder) / f"{cache_key(problem.track, problem.modal)}.npz").is_file()
    if log is not None and not cached:
        subsoil = problem.track.subsoil
        ground = "rigid base" if not subsoil.enabled else \
            f"subsoil E = {subsoil.layers[-1].youngs_modulus:.3g} Pa"
        log(f"reducing the modal track-ground model ({problem.track.mesh.bays} bays, {ground}) "
            "into the modal cache: done once per track, takes up to a few minutes")
    started = time.perf_counter()
    if not cached:  # a model in the cache is loaded once, by the track FMU itself
        load_modal_model(problem.track, problem.modal, folder, log=log)
    return time.perf_counter() - started


def _write_irregularity(case: RunCase, path: Path) -> Path | None:
    from railcosim.irregularity import IrregularityProfile, write_profile_csv

    surface = case.problem.surface
    if surface.profile is None:
        return None
    profile = surface.profile.profile
    metadata = dict(profile.metadata)
    metadata["as_used"] = {
        "case": case.name,
        "irregularity_offset_m": surface.offset,
        "irregularity_scale": surface.scale,
        "note": "values are scaled; the irregularity under a wheel at track position x is the "
                "value at distance x + irregularity_offset",
    }
    used = IrregularityProfile(profile.distance, surface.scale * profile.irregularity, metadata)
    return write_profile_csv(used, path)


def _time_reached(results: Path) -> float | None:
    """The last output time in a results.csv being written (None if there is none)."""
    try:
        with open(results, "rb") as file:  # only the tail: the file may be long
            file.seek(max(0, file.seek(0, os.SEEK_END) - 65536))
            lines = file.read().decode(errors="replace").strip().splitlines()
        return float(lines[-1].split(",", 1)[0]) if len(lines) > 1 else None
    except (OSError, ValueError, IndexError):
        return None


def _fresh_folder(directory: Path, overwrite: bool) -> Path:
    """Refuse a non-empty results folder unless ``overwrite``; return the partial folder the
    run writes into (a sibling, so that the final move is a rename on one file system)."""
    from railcosim_orchestrator.api import prepare_output_dir
    from railcosim_orchestrator.errors import SettingsError

    if directory.exists() and not directory.is_dir():
        raise SettingsError(f"results folder {directory} is a file")
    if directory.is_dir() and any(directory.iterdir()) and not overwrite:
        raise SettingsError(f"results folder {directory} is not empty (an earlier run?): "
                            "choose another folder or overwrite it (railcosim run --overwrite)")
    partial = directory.parent / f".{directory.name}.partial-{os.getpid()}"
    prepare_output_dir(directory.parent, label=f"results folder {directory}")
    try:
        if partial.exists():
            shutil.rmtree(partial)
        partial.mkdir()
    except OSError as error:
        raise SettingsError(f"results folder {directory}: cannot be created or written "
                            f"({error.strerror or error})") from None
    return partial


def _move_into_place(partial: Path, directory: Path) -> None:
    """Replace ``directory`` (empty, absent, or being overwritten) by ``partial``."""
    if directory.exists():
        shutil.rmtree(directory)
    partial.rename(directory)


def run_case(
    case: RunCase,
    output_dir: str | Path | None = None,
    *,
    progress: bool | None = None,
    plots: bool = True,
    settle_time: float = SETTLE_TIME,
    log: Callable[[str], None] | None = None,
    overwrite: bool = False,
) -> RunOutput:
    """Run ``case`` and write its results (see the module docstring) into ``output_dir``
    (default :func:`default_output_dir`). ``progress``: show the orchestrator's progress bar
    (default: the case's ``[output].progress``). ``overwrite``: replace a non-empty results
    folder (else refused with a SettingsError).

    Raises:
        SettingsError: the results folder is not empty and ``overwrite`` is false.
        RailcosimError: the run failed (e.g. StepSizeTooSmallError); its partial results are in
            ``output_dir`` with status "failed" in summary.json (KeyboardInterrupt likewise,
            status "interrupted").
    """
    from railcosim_orchestrator.api import run_case as run_cosim
    from railcosim_orchestrator.errors import StepSizeTooSmallError
    from railcosim_orchestrator.interrupts import RunInterrupted

    check_settle_time(settle_time, case.problem.start_time, case.problem.stop_time)
    directory = Path(output_dir) if output_dir is not None else default_output_dir(case)
    partial = _fresh_folder(directory, overwrite)
    files: dict[str, Path] = {}
    try:
        (partial / "case.toml").write_text(case.toml())
        irregularity = _write_irregularity(case, partial / "irregularity_used.csv")
        preparation = prepare_track_model(case, log)
        started = time.perf_counter()
        result = run_cosim(case.cosim, output_dir=partial, progress=progress)
        wall_time = time.perf_counter() - started
    except (Exception, KeyboardInterrupt) as error:
        status = INTERRUPTED if isinstance(error, KeyboardInterrupt) else FAILED
        if isinstance(error, RunInterrupted):
            reason = f"interrupted by {error.signal_name}"
        else:
            reason = "interrupted by the user" if status == INTERRUPTED else str(error)
        (partial / "summary.json").write_text(json.dumps({
            "status": status, "case": case.name, "reason": reason,
            "time_reached_s": _time_reached(partial / "results.csv")}, indent=2) + "\n")
        _move_into_place(partial, directory)
        if isinstance(error, (StepSizeTooSmallError, RunInterrupted)):
            error.results_path = str(directory)  # the partial folder is now the results folder
        raise

    steps = result.steps
    summary = _summarise(case, result, settle_time, {
        "steps": int(len(steps["step"])), "mean_iterations": result.mean_iterations,
        "rejections": result.rejections, "wall_time_s": wall_time,
        "model_preparation_s": preparation})
    summary = replace(summary, coupling_error=result.coupling_error)
    (partial / "summary.json").write_text(
        json.dumps({"status": COMPLETED, **summary.to_dict()}, indent=2) + "\n")
    _move_into_place(partial, directory)
    result = replace(result, directory=directory)
    files["case"] = directory / "case.toml"
    if irregularity is not None:
        files["irregularity"] = directory / irregularity.name
    files["results"] = directory / "results.csv"
    files["steps"] = directory / "steps.csv"
    files["summary"] = directory / "summary.json"
    output = RunOutput(case, result, summary, directory, files)
    if plots:
        from railcosim.study.plots import plot_run

        files.update(plot_run(output, directory))
    return output
