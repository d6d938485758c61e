"""``railcosim reference CASE.toml --method monolithic|unreduced``: a reference solution of a
co-simulation case file, written in the co-simulation's result format.

Thin front end: the work is done by :func:`railcosim.reference.run_reference`; its errors are
reported by the command group.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import click

if TYPE_CHECKING:
    from railcosim.reference.monolithic import MonolithicSettings
    from railcosim.reference.unreduced import UnreducedSettings


@click.command("reference")
@click.argument("case_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--method", type=click.Choice(["monolithic", "unreduced"]), default="monolithic",
              show_default=True,
              help="monolithic: bogie + Hertz contact + the track FMU's modal model in one "
                   "stiff initial value problem (Radau IIA); unreduced: the full FE model "
                   "(Newmark average acceleration), no modal reduction.")
@click.option("--output-dir", "-o", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Directory for results.csv, steps.csv, results.mat "
              "(default: the case's [output].directory + '_METHOD', else CASE_METHOD next "
              "to the case file).")
@click.option("--step", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="Internal step, s: the largest Radau step (monolithic, default 2.5e-5) or "
                   "the Newmark step, which must divide the output interval (unreduced, "
                   "default 1e-5; 5e-6 when accelerations matter).")
@click.option("--kernel", type=click.Choice(["auto", "compiled", "numpy"]), default=None,
              help="Monolithic: 'compiled' runs the whole integration in one numba kernel "
                   "(real time on the paper case; the first compilation on a machine takes "
                   "20-75 s, then it is cached), 'numpy' the numpy path, 'auto' the compiled "
                   "one where numba is installed and the case is covered (Hertz contact, no "
                   "rail defects). Default: $RAILCOSIM_REFERENCE_KERNEL, else auto.")
def reference(case_file: Path, method: str, output_dir: Path | None, step: float | None,
              kernel: str | None) -> None:
    """Solve the coupled problem of CASE_FILE (a co-simulation case, TOML) without
    co-simulation, for comparison with `railcosim cosim CASE_FILE`."""
    from railcosim.reference import run_reference

    settings: MonolithicSettings | UnreducedSettings | None = None
    if kernel is not None and method != "monolithic":
        raise click.UsageError(f"--kernel {kernel}: only for --method monolithic")
    if method == "monolithic" and (step is not None or kernel is not None):
        from railcosim.reference.monolithic import MonolithicSettings

        settings = MonolithicSettings(kernel=kernel) if step is None else \
            MonolithicSettings(max_step=step, kernel=kernel)
    elif step is not None:
        from railcosim.reference.unreduced import UnreducedSettings

        settings = UnreducedSettings(step=step)
    run = run_reference(case_file, method, output_dir, settings)
    totals = run.totals
    steps = max(1, len(run.result.steps["step"]))
    click.echo(f"{method}: {int(totals['internal_steps'])} internal steps to t = "
               f"{run.time[-1]:.9g} s in {totals['wall_time']:.1f} s; "
               f"{totals['newton_iterations'] / steps:.2f} contact Newton iterations per "
               "output interval")
    if run.skipped:
        click.echo("not computed by the reference solvers (left out): " +
                   ", ".join(run.skipped))
    click.echo(f"results in {run.result.directory}")
