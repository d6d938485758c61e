"""`railcosim cosim CASE.toml`: run a coupled simulation from a case file.

Thin front end: the work is done by `railcosim_orchestrator.case.load_case` and
`railcosim_orchestrator.api.run_case`; their errors are reported by the command group.
"""

from __future__ import annotations

from pathlib import Path

import click


@click.command("cosim")
@click.argument("case_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--output-dir", "-o", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Directory for results.csv, steps.csv, results.mat "
              "(default: [output].directory of the case, else next to the case file).")
@click.option("--progress/--no-progress", default=None,
              help="Show a progress bar (default: [output].progress of the case).")
def cosim(case_file: Path, output_dir: Path | None, progress: bool | None) -> None:
    """Run the coupled FMUs described in CASE_FILE (TOML)."""
    from railcosim_orchestrator.api import run_case
    from railcosim_orchestrator.case import load_case

    case = load_case(case_file)
    if output_dir is None and case.output_dir is None:
        output_dir = case_file.resolve().parent / f"{case_file.stem}_results"
    result = run_case(case, output_dir=output_dir, progress=progress)
    steps = result.steps
    click.echo(
        f"{len(steps['step'])} steps to t = {result.time[-1]:.9g} s; "
        f"{result.mean_iterations:.2f} iterations per step (rejected attempts included); "
        f"{result.rejections} rejected step(s)"
    )
    click.echo(f"results in {result.directory}")
