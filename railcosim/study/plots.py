"""PNG plots of a run (matplotlib, Agg canvas: no display and no global backend change).

Figures are made with ``matplotlib.figure.Figure`` on a ``FigureCanvasAgg`` rather than
through pyplot, so plotting from a library call never touches the caller's backend or pyplot
state. Plotted units: kN, mm, m/s2, s; z is positive downward (the project convention), so a
rail pressed down by a wheel shows as a positive displacement.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from railcosim.study.simulate import RunOutput

__all__ = ["new_figure", "plot_run", "save_figure", "mark_times"]

DPI = 110
"""Resolution of the PNGs (a 7.5 x 4.2 in figure is 825 x 462 pixels)."""


def new_figure(rows: int = 1, height: float = 4.2, sharex: bool = True) -> tuple[Figure, list]:
    """A figure with ``rows`` stacked axes on an Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(7.5, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(rows, 1, sharex=sharex, squeeze=False)[:, 0]
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return figure, list(axes)


def save_figure(figure: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=DPI)
    return path


def mark_times(ax: Axes, times: Sequence[float], label: str) -> None:
    """Dotted vertical lines at ``times`` (e.g. the wheels passing the probe sleeper)."""
    for i, t in enumerate(times):
        ax.axvline(t, color="0.45", linestyle=":", linewidth=1.0,
                   label=label if i == 0 else None)


def _context(run: RunOutput) -> str:
    problem = run.case.problem
    ground = run.case.subsoil_label if problem.track.subsoil.enabled else "rigid base"
    rail = "irregular rail" if run.case.irregular else "smooth rail"
    return (f"case '{run.case.name}': {problem.speed * 3.6:.0f} km/h, "
            f"{problem.track.mesh.bays} bays, subsoil {ground}, {rail}")


def plot_run(run: RunOutput, directory: Path) -> dict[str, Path]:
    """The PNG plots of one run; returns {name: path}."""
    names = run.variables
    t = run.time
    k = run.case.problem.probes.sleeper
    passing = run.sleeper_passing_times()
    files: dict[str, Path] = {}

    figure, (ax,) = new_figure()
    for i in range(1, names.wheels + 1):
        ax.plot(t, run[names.force(i)] / 1e3, linewidth=1.0, label=f"wheel {i}")
    ax.axhline(run.summary.static_wheel_load / 1e3, color="k", linestyle="--", linewidth=0.8,
               label="static wheel load")
    mark_times(ax, passing, f"a wheel above sleeper {k}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("wheel-rail contact force (kN)")
    ax.set_title(f"Vertical wheel-rail contact forces\n{_context(run)}", fontsize=10)
    ax.legend(fontsize=8, loc="best")
    files["plot_contact_forces"] = save_figure(figure, directory / "contact_forces.png")

    figure, (ax,) = new_figure()
    ax.plot(t, run[names.rail_displacement] * 1e3, linewidth=1.0,
            label=f"rail above sleeper {k}")
    ax.plot(t, run[names.sleeper_displacement] * 1e3, linewidth=1.0, label=f"sleeper {k}")
    mark_times(ax, passing, f"a wheel above sleeper {k}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("vertical displacement (mm, downward +)")
    ax.set_title(f"Rail and sleeper displacement at sleeper {k}\n{_context(run)}", fontsize=10)
    ax.legend(fontsize=8, loc="best")
    files["plot_rail_displacement"] = save_figure(figure, directory / "rail_displacement.png")

    figure, (ax,) = new_figure()
    ax.plot(t, run[names.sleeper_acceleration], linewidth=0.8, label=f"sleeper {k}")
    mark_times(ax, passing, f"a wheel above sleeper {k}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("vertical acceleration (m/s², downward +)")
    ax.set_title(f"Acceleration of sleeper {k}\n{_context(run)}", fontsize=10)
    ax.legend(fontsize=8, loc="best")
    files["plot_sleeper_acceleration"] = save_figure(figure,
                                                     directory / "sleeper_acceleration.png")

    if run.case.irregular:
        figure, (ax,) = new_figure()
        for i in range(1, names.wheels + 1):
            ax.plot(run[names.position(i)], run[names.irregularity(i)] * 1e3, linewidth=1.0,
                    label=f"under wheel {i}")
        x_k = run.case.problem.track.sleeper_position(k)
        ax.axvline(x_k, color="0.45", linestyle=":", linewidth=1.0, label=f"sleeper {k}")
        ax.set_xlabel("track position x (m)")
        ax.set_ylabel("irregularity (mm, downward + = dip)")
        ax.set_title(f"Vertical rail irregularity met by the wheels\n{_context(run)}",
                     fontsize=10)
        ax.legend(fontsize=8, loc="best")
        files["plot_irregularity"] = save_figure(figure, directory / "irregularity.png")
    return files


def column_csv(path: Path, columns: dict[str, np.ndarray]) -> Path:
    """Write equally long columns as CSV with a header row (names carry the units)."""
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.10g")
    return path
