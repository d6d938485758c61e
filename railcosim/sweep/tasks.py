"""What a worker does: reduce a track model into the modal cache; run one point.

Both functions take and return plain data (paths as strings, dicts), so that they travel to a
Dask worker on another machine, and neither raises for a failed model or run: the failure is
returned as data with its reason, so that one bad point never stops the others. A worker
that dies is handled by the scheduler (the task runs again elsewhere, then the driver records
the point as failed).

The modal cache folder a worker uses is ``cache_root``/modal when the sweep sets a shared one
(``RAILCOSIM_CACHE_DIR`` of the worker process), else the worker's own default.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["ModelTask", "PointTask", "flatten_metrics", "prepare_model", "run_point",
           "write_record"]

COMPLETED, FAILED = "completed", "failed"


@dataclass(frozen=True)
class ModelTask:
    """Reduce (or find in the cache) the track model of ``case_file``."""

    key: str
    case_file: str
    cache_root: str | None = None


@dataclass(frozen=True)
class PointTask:
    """Run one point of a sweep."""

    id: str
    folder: str
    case_file: str
    parameters: dict[str, Any]
    sweep: str
    cache_root: str | None = None
    keep_results: bool = False
    plots: bool = False
    settle_time: float | None = None


def _use_cache(cache_root: str | None) -> None:
    if cache_root:
        os.environ["RAILCOSIM_CACHE_DIR"] = cache_root


def _where() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _reason(error: BaseException) -> str:
    text = str(error).strip() or type(error).__name__
    return f"{type(error).__name__}: {text}"


def prepare_model(task: ModelTask) -> dict[str, Any]:
    """Load or reduce the model into the cache. Returns {'key', 'ok', 'seconds',
    'from_cache', 'reason', 'worker'}."""
    _use_cache(task.cache_root)
    started = time.perf_counter()
    try:
        from railcosim_fmus.track_ground.cache import cache_dir, cache_key
        from railcosim_fmus.track_ground.fmu_core import load_modal_model

        from railcosim.config import load_run_case

        case = load_run_case(task.case_file)
        if case.track_method != "modal":  # 'direct', 'segments': nothing to reduce
            return {"key": task.key, "ok": True, "seconds": time.perf_counter() - started,
                    "from_cache": True, "reason": "", "worker": _where()}
        problem = case.problem
        folder = Path(problem.cache_directory or cache_dir())
        cached = (folder / f"{cache_key(problem.track, problem.modal)}.npz").is_file()
        load_modal_model(problem.track, problem.modal, folder)
    except Exception as error:  # any failure is data: the runs that need it report it
        return {"key": task.key, "ok": False, "seconds": time.perf_counter() - started,
                "from_cache": False, "reason": _reason(error), "worker": _where()}
    return {"key": task.key, "ok": True, "seconds": time.perf_counter() - started,
            "from_cache": cached, "reason": "", "worker": _where()}


def flatten_metrics(summary: Any, prefix: str = "") -> dict[str, float]:
    """Every number in a summary.json, nested keys joined with '.', list items by index
    ('contact_force.wheel_1.peak_N', 'window_s.0'); None as NaN; strings and booleans left
    out. Whatever metrics a run's summary holds become columns of the table."""
    out: dict[str, float] = {}
    if isinstance(summary, dict):
        for key, value in summary.items():
            out.update(flatten_metrics(value, f"{prefix}{key}."))
    elif isinstance(summary, (list, tuple)):
        for index, value in enumerate(summary):
            out.update(flatten_metrics(value, f"{prefix}{index}."))
    elif summary is None:
        if prefix:
            out[prefix[:-1]] = float("nan")
    elif isinstance(summary, (int, float)) and not isinstance(summary, bool):
        out[prefix[:-1]] = float(summary) if isinstance(summary, float) else summary
    return out


def write_record(folder: Path, record: dict[str, Any]) -> Path:
    """``folder``/point.json, written atomically (a rerun trusts a point.json it finds)."""
    path = folder / "point.json"
    tmp = folder / f".point.json.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(record, indent=2, allow_nan=True) + "\n")
    tmp.replace(path)
    return path


def run_point(task: PointTask, model: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run the point's case into ``folder``/run, summarise it, write ``folder``/point.json
    and return that record; the run folder is removed afterwards unless ``keep_results``.
    ``model``: the result of the :func:`prepare_model` this run waited for."""
    started = time.perf_counter()
    _use_cache(task.cache_root)
    folder = Path(task.folder)
    record: dict[str, Any] = {"id": task.id, "parameters": task.parameters,
                              "status": FAILED, "reason": "", "wall_time_s": None,
                              "worker": _where(), "metrics": {}}
    run_dir = folder / "run"
    if model is not None and not model.get("ok", True):
        record["reason"] = f"track model could not be prepared: {model.get('reason')}"
    else:
        try:
            from dataclasses import replace

            from railcosim.config import load_run_case
            from railcosim.study.simulate import run_case
            from railcosim.study.summary import SETTLE_TIME

            case = replace(load_run_case(task.case_file), name=f"{task.sweep}/{task.id}")
            settle = SETTLE_TIME if task.settle_time is None else task.settle_time
            run_case(case, run_dir, progress=False, plots=task.plots and task.keep_results,
                     settle_time=settle, overwrite=True)
            record["status"] = COMPLETED
        except Exception as error:  # recorded with its reason; the other points go on
            record["reason"] = _reason(error)
            record["traceback"] = traceback.format_exc(limit=8)
        summary = run_dir / "summary.json"
        if summary.is_file():
            try:
                record["metrics"] = flatten_metrics(json.loads(summary.read_text()))
            except (OSError, ValueError) as error:
                record["status"] = FAILED
                record["reason"] = f"summary.json unreadable: {_reason(error)}"
    if not task.keep_results and run_dir.exists():
        shutil.rmtree(run_dir, ignore_errors=True)
    record["wall_time_s"] = time.perf_counter() - started
    write_record(folder, record)
    return record
