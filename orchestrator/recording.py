"""Recording of a run: time series and per-step statistics, in memory and on disk.

On disk, `results.csv` (time and every recorded variable) and `steps.csv` (one row per
accepted step) are written row by row and flushed after every row, so a crash loses nothing
already computed. `results.mat` (MATLAB, via scipy.io) is written when the recorder is
closed, which `run` does also when the run stops with an error; after a hard crash (the
process killed) only the CSV files remain.
"""

from __future__ import annotations

import csv
import operator
import re
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from .master import StepStats

STEP_FIELDS = [f.name for f in fields(StepStats)]
_FIELD_VALUES = operator.attrgetter(*STEP_FIELDS)


def _row(stats: StepStats) -> tuple:
    """The fields of `stats` in STEP_FIELDS order: dataclasses.astuple without its deep copy
    (every field is an int or a float; astuple cost about 9 us per step), by one attrgetter
    (a tuple of the same values as getattr field by field)."""
    return _FIELD_VALUES(stats)


@dataclass
class Result:
    """Recorded time series and step statistics of a run.

    `result['slave.variable']` is the time series of one variable at `result.time`;
    `result.steps['iterations']` etc. hold the statistics of every accepted step.
    """

    time: np.ndarray
    names: list[str]
    values: np.ndarray
    """Shape (len(time), len(names))."""
    steps: dict[str, np.ndarray]
    directory: Path | None = None
    coupling_error: dict[str, Any] | None = None
    """Statistics of the per-step local error estimates (`schedule.error_report`), set by
    `api.run`."""

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.values[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"no recorded variable {name!r}; recorded: "
                           f"{', '.join(self.names)}") from None

    @property
    def mean_iterations(self) -> float:
        """Mean passes over the slaves per accepted step, rejected attempts included."""
        total = self.steps["total_iterations"]
        return float(np.mean(total)) if len(total) else 0.0

    @property
    def rejections(self) -> int:
        return int(np.sum(self.steps["rejections"]))


def _matlab_name(name: str, used: set[str]) -> str:
    base = re.sub(r"[^0-9A-Za-z_]", "_", name).strip("_") or "v"
    if not base[0].isalpha():
        base = "v_" + base
    base = base[:60]
    candidate, k = base, 1
    while candidate in used:
        k += 1
        candidate = f"{base[:56]}_{k}"
    used.add(candidate)
    return candidate


class Recorder:
    """Collects values and step statistics; writes CSV as it goes if `directory` is given."""

    def __init__(self, directory: str | Path | None = None, write_mat: bool = True):
        self.directory = Path(directory) if directory is not None else None
        self.write_mat = write_mat
        self.names: list[str] = []
        self._times: list[float] = []
        self._rows: list[np.ndarray] = []
        self._steps: list[tuple] = []
        self._files: list = []
        # csv writers once started (their type, _csv.Writer, is private)
        self._values_writer: Any = None
        self._steps_writer: Any = None

    def start(self, names: Sequence[str]) -> None:
        self.names = list(names)
        if self.directory is None:
            return
        self.directory.mkdir(parents=True, exist_ok=True)
        values_file = open(self.directory / "results.csv", "w", newline="")  # noqa: SIM115
        steps_file = open(self.directory / "steps.csv", "w", newline="")  # noqa: SIM115
        self._files = [values_file, steps_file]
        self._values_writer = csv.writer(values_file)
        self._values_writer.writerow(["time", *self.names])
        self._steps_writer = csv.writer(steps_file)
        self._steps_writer.writerow(STEP_FIELDS)
        for f in self._files:
            f.flush()

    def record(self, time: float, values: np.ndarray) -> None:
        self._times.append(time)
        self._rows.append(np.array(values, dtype=float))
        if self._values_writer is not None:
            self._values_writer.writerow([repr(time), *(repr(float(v)) for v in values)])
            self._files[0].flush()

    def record_step(self, stats: StepStats) -> None:
        row = _row(stats)
        self._steps.append(row)
        if self._steps_writer is not None:
            self._steps_writer.writerow([repr(v) for v in row])
            self._files[1].flush()

    def result(self) -> Result:
        values = np.array(self._rows) if self._rows else np.zeros((0, len(self.names)))
        steps = {name: np.array([row[i] for row in self._steps])
                 for i, name in enumerate(STEP_FIELDS)}
        return Result(np.array(self._times), list(self.names), values, steps, self.directory)

    def close(self) -> None:
        """Close the CSV files and write results.mat (safe to call twice)."""
        for f in self._files:
            f.close()
        self._files = []
        self._values_writer = self._steps_writer = None
        if self.directory is not None and self.write_mat:
            self._write_mat(self.directory)

    def _write_mat(self, directory: Path) -> None:
        from scipy.io import savemat

        result = self.result()
        used = {"time", "names", "steps"}
        data: dict[str, object] = {"time": result.time,
                                   "names": np.array(result.names, dtype=object)}
        for j, name in enumerate(result.names):
            data[_matlab_name(name, used)] = result.values[:, j]
        data["steps"] = {name: values for name, values in result.steps.items()}
        savemat(directory / "results.mat", data, long_field_names=True)


def read_csv_result(directory: str | Path) -> Result:
    """Read back results.csv and steps.csv written by a Recorder (e.g. after a crash)."""
    directory = Path(directory)
    with open(directory / "results.csv", newline="") as f:
        rows = list(csv.reader(f))
    names = rows[0][1:]
    data = np.array([[float(v) for v in row] for row in rows[1:]]).reshape(-1, len(names) + 1)
    with open(directory / "steps.csv", newline="") as f:
        step_rows = list(csv.reader(f))
    header = step_rows[0]
    table = np.array([[float(v) for v in row] for row in step_rows[1:]]).reshape(-1, len(header))
    steps = {name: table[:, i] for i, name in enumerate(header)}
    return Result(data[:, 0], names, data[:, 1:], steps, directory)
