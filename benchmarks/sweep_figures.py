"""The README's sweep figures (issue 17): a speed sweep on stiff and soft ground and a 20-seed
irregularity study, run with `railcosim sweep` machinery on a LocalCluster, drawn into
docs/figures/sweep_speed.png and docs/figures/sweep_seeds.png with their tables as
docs/figures/sweep_speed.csv and docs/figures/sweep_seeds.csv.

The sweep files are cases/sweeps/speed_stiff_soft.toml and cases/sweeps/irregularity_seeds.toml
(what they run is written in them). A rerun into the same --work folder runs only the
missing points; --redraw only draws from the tables there.

Q at 99.85 %: the 99.85 % quantile of each wheel's vertical force over the evaluation window.
If the runs' summary.json has the metric (``metrics.contact_force.wheel_<k>.Q.p99_85_N``:
the force low-pass filtered at 20 Hz, EN 14363's way, railcosim.study.metrics) that one is
drawn; otherwise (tables from before the metrics existed) it is computed here from the kept
time series (the raw force, without EN 14363's filtering and track sections) and the figure
says so.

Run: python benchmarks/sweep_figures.py [--workers 2] [--work results/sweep_figures]
"""

from __future__ import annotations

import argparse
import os
import shutil
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = ROOT / "cases" / "sweeps"
FIGURES = ROOT / "docs" / "figures"


def _run(name: str, work: Path, workers: int, fmu_dir: Path | None) -> Path:
    from railcosim.sweep import load_sweep_spec, run_sweep
    from railcosim.sweep.executor import DaskExecutor

    spec = load_sweep_spec(SWEEPS / f"{name}.toml")
    out = work / name
    result = run_sweep(spec, out, progress=True, log=print, fmu_dir=fmu_dir,
                       executor=lambda: DaskExecutor(workers=workers,
                                                     allowed_failures=spec.retries))
    print(f"{name}: {result.points} points, {result.ran} run, {result.failed} failed, "
          f"{result.wall_time_s:.0f} s; models: "
          + "; ".join(f"{m['label']} {m['seconds']:.0f} s"
                      + (" (cache)" if m.get("from_cache") else "") for m in result.models))
    return out


def _q_column(columns: tuple[str, ...], wheel: int) -> str | None:
    """The table column of wheel ``wheel``'s EN 14363 Q at 99.85 % (the summary metric
    ``metrics.contact_force.wheel_<k>.Q.p99_85_N``, railcosim.study.metrics), or None."""
    name = f"metrics.contact_force.wheel_{wheel}.Q.p99_85_N"
    return name if name in columns else None


def _q_from_series(directory: Path, rows: list[dict]) -> list[list[float]]:
    """Per point, per wheel: the 99.85 % quantile of the force over the summary window."""
    import json

    import numpy as np
    from railcosim_orchestrator.recording import read_csv_result

    out = []
    for row in rows:
        run = directory / "points" / row["point_id"] / "run"
        summary = json.loads((run / "summary.json").read_text())
        start, stop = summary["window_s"]
        result = read_csv_result(run)
        inside = (result.time >= start) & (result.time <= stop)
        out.append([float(np.quantile(result[f"vehicle.contact[{w}].force"][inside], 0.9985))
                    for w in (1, 2)])
    return out


def draw_speed(directory: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from railcosim.sweep import read_table

    table = read_table(directory).completed()
    figure, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    for subsoil, style in (("stiff", "o-"), ("soft", "s--")):
        rows = sorted((r for r in table.rows if r["subsoil"] == subsoil),
                      key=lambda r: r["speed"])
        kmh = [3.6 * r["speed"] for r in rows]
        left.plot(kmh, [1e3 * r["peak_rail_displacement_m"] for r in rows], style,
                  label=f"{subsoil} subsoil")
        for wheel, shade in ((1, 1.0), (2, 0.55)):
            right.plot(kmh, [1e-3 * r[f"contact_force.wheel_{wheel}.peak_N"] for r in rows],
                       style, alpha=shade, label=f"{subsoil}, wheel {wheel}")
    left.set_xlabel("speed (km/h)")
    left.set_ylabel("peak rail displacement at sleeper 15 (mm, down)")
    right.set_xlabel("speed (km/h)")
    right.set_ylabel("peak wheel-rail force (kN)")
    for axes in (left, right):
        axes.grid(True, alpha=0.3)
        axes.legend()
    figure.suptitle("speed sweep: X2000 bogie, 30-bay track, smooth rail, 8 m run per speed")
    path = FIGURES / "sweep_speed.png"
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def draw_seeds(directory: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from railcosim.sweep import read_table

    table = read_table(directory).completed()
    rows = list(table.rows)
    figure, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    peaks = np.array([[r[f"contact_force.wheel_{w}.peak_N"] for w in (1, 2)] for r in rows])
    columns = [_q_column(table.columns, w) for w in (1, 2)]
    if all(columns):
        q = np.array([[r[c] for c in columns] for r in rows])
        source = "EN 14363 Q: force low-pass filtered at 20 Hz, its 99.85 % quantile"
    else:
        q = np.array(_q_from_series(directory, rows))
        source = "99.85 % quantile of the unfiltered force over the window"
    bins = np.linspace(min(q.min(), peaks.min()) / 1e3 - 2, peaks.max() / 1e3 + 2, 16)
    for wheel in (0, 1):
        left.hist(peaks[:, wheel] / 1e3, bins=bins, alpha=0.6, edgecolor="black",
                  linewidth=0.5, label=f"wheel {wheel + 1}")
        right.hist(q[:, wheel] / 1e3, bins=bins, alpha=0.6, edgecolor="black",
                   linewidth=0.5, label=f"wheel {wheel + 1}")
    left.set_xlabel("peak wheel-rail force (kN)")
    right.set_xlabel("Q at 99.85 % (kN)")
    right.set_title(source, fontsize=9)
    from matplotlib.ticker import MaxNLocator

    for axes in (left, right):
        axes.yaxis.set_major_locator(MaxNLocator(integer=True))
        axes.set_ylabel(f"profiles (of {len(rows)})")
        axes.legend()
    figure.suptitle("20 irregularity profiles (German low spectrum, 1-25 m, 6 mm peak), "
                    "30-bay stiff track, 200 km/h")
    path = FIGURES / "sweep_seeds.png"
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--work", type=Path, default=Path("results") / "sweep_figures")
    parser.add_argument("--redraw", action="store_true", help="only draw from --work")
    parser.add_argument("--fmu-dir", type=Path, default=None,
                        help="folder of the project FMUs (default: the user cache)")
    parser.add_argument("--only", choices=["speed", "seeds"], default=None)
    args = parser.parse_args()
    jobs = {"speed": ("speed_stiff_soft", draw_speed, "sweep_speed.csv"),
            "seeds": ("irregularity_seeds", draw_seeds, "sweep_seeds.csv")}
    for key, (name, draw, csv) in jobs.items():
        if args.only not in (None, key):
            continue
        directory = args.work / name if args.redraw else _run(name, args.work, args.workers,
                                                                args.fmu_dir)
        print(f"wrote {draw(directory)}")
        shutil.copyfile(directory / "table.csv", FIGURES / csv)
        print(f"wrote {FIGURES / csv}")


if __name__ == "__main__":
    main()
