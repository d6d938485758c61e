"""``railcosim build``: build the project's FMUs (thin front end of railcosim.build.fmubuild)."""

from __future__ import annotations

from pathlib import Path

import click

DEFAULT_OUT_DIR = Path("build") / "fmus"


@click.command("build")
@click.argument("names", nargs=-1, metavar="[NAME]... (default: all)")
@click.option(
    "--out-dir",
    "-o",
    type=click.Path(file_okay=False, path_type=Path),
    default=DEFAULT_OUT_DIR,
    show_default=True,
    help="Folder for the .fmu files.",
)
def build(names: tuple[str, ...], out_dir: Path) -> None:
    """Build FMUs of the project (vehicle, ... or all) and check them with fmpy validate."""
    from railcosim.build.fmubuild import PROJECT_FMUS, build_project_fmu

    selected = list(PROJECT_FMUS) if not names or "all" in names else list(dict.fromkeys(names))
    unknown = [name for name in selected if name not in PROJECT_FMUS]
    if unknown:
        raise click.BadParameter(
            f"unknown FMU(s) {', '.join(unknown)}; choose from all, {', '.join(PROJECT_FMUS)}",
            param_hint="NAME",
        )
    for name in selected:
        path = build_project_fmu(name, out_dir)
        click.echo(f"built {name}: {path}")
