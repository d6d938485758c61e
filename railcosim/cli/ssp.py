"""``railcosim ssp``: write a case as SSP / OSP system structure files, and run an SSP.

Thin front end of :mod:`railcosim_orchestrator.ssp`; errors are reported by the command group.
"""

from __future__ import annotations

from pathlib import Path

import click

DEFAULT_FIXED_STEP = 1.0e-5
"""Base step (s) written for libcosim's non-iterative fixed-step algorithm. For the project's
bogie on the project's track, 1e-5 s keeps the wheel-rail (P1, ~1 kHz) mode damped; above
about 2.5e-5 s the one-step exchange delay makes it unstable (docs/hosts.md)."""


@click.group("ssp")
def ssp() -> None:
    """System structure files for third-party FMI hosts (SSP 1.0, OSP/libcosim)."""


@ssp.command("export")
@click.argument("case_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--output", "-o", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="SSP file to write (default: CASE.ssp next to the case file).")
@click.option("--osp-dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Also write OspSystemStructure.xml (and copies of the FMUs) into this "
                   "folder, for libcosim / the cosim tool.")
@click.option("--fixed-step", type=click.FloatRange(min=0.0, min_open=True),
              default=DEFAULT_FIXED_STEP, show_default=True,
              help="Base step (s) of libcosim's fixed-step algorithm, written into the OSP "
                   "file and as an OSP annotation into the SSP.")
def export(case_file: Path, output: Path | None, osp_dir: Path | None, fixed_step: float
           ) -> None:
    """Write the coupled system of CASE_FILE (TOML) as an SSP archive."""
    from railcosim_orchestrator.case import load_case
    from railcosim_orchestrator.ssp import describe_case, write_osp, write_ssp

    system = describe_case(load_case(case_file), name=case_file.stem)
    target = output if output is not None else case_file.with_suffix(".ssp")
    click.echo(f"SSP: {write_ssp(system, target, fixed_step=fixed_step)}")
    if osp_dir is not None:
        click.echo(f"OSP: {write_osp(system, osp_dir, fixed_step, copy_fmus=True)}")


@ssp.command("run")
@click.argument("ssp_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--output-dir", "-o", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Directory for results.csv, steps.csv, results.mat "
                                 "(default: SSP_results next to the SSP file).")
@click.option("--max-step", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="Master step (s) for an SSP not written by railcosim (no master settings).")
@click.option("--progress/--no-progress", default=False, help="Show a progress bar.")
def run(ssp_file: Path, output_dir: Path | None, max_step: float | None, progress: bool
        ) -> None:
    """Run SSP_FILE with the project's strong-coupling master."""
    from railcosim_orchestrator.ssp import run_ssp

    if output_dir is None:
        output_dir = ssp_file.resolve().parent / f"{ssp_file.stem}_results"
    result = run_ssp(ssp_file, output_dir=output_dir, progress=progress, max_step=max_step)
    click.echo(f"{len(result.steps['step'])} steps to t = {result.time[-1]:.9g} s; "
               f"{result.mean_iterations:.2f} iterations per step; results in "
               f"{result.directory}")
