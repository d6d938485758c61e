"""Command-line front end. Thin: every command calls library functions; their errors are
reported in one place, :class:`ReportingGroup`."""

from __future__ import annotations

from typing import Any

import click
from railcosim_fmus.common.errors import RailcosimError

from railcosim.cli.build import build
from railcosim.cli.cosim import cosim
from railcosim.cli.receptance import receptance
from railcosim.cli.reference import reference
from railcosim.cli.run import case, figures, run
from railcosim.cli.ssp import ssp
from railcosim.cli.track_cache import track_cache


class ReportingGroup(click.Group):
    """The command group with the one error handler of the command line.

    Any :class:`~railcosim_fmus.common.errors.RailcosimError` (bad input, a run that cannot go on;
    see :mod:`railcosim.errors`) and any ``OSError`` (a file that cannot be read or written) is
    reported as ``Error: <message>`` with exit code 1; every other exception is a bug and keeps
    its traceback. Library code raises and never exits (nor prints).
    """

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except (RailcosimError, OSError) as error:
            raise click.ClickException(str(error)) from error


@click.group(cls=ReportingGroup)
@click.version_option(package_name="railcosim")
def main() -> None:
    """railcosim: vehicle-track-ground co-simulation with FMI 2.0 FMUs."""


# Each area registers its commands here, one line each (keep imports lazy-safe and cheap).
main.add_command(build)  # railcosim build [vehicle|...|all]
main.add_command(cosim)  # railcosim cosim CASE.toml
main.add_command(receptance)  # railcosim receptance [--subsoil ...]
main.add_command(reference)  # railcosim reference CASE.toml --method monolithic|unreduced
main.add_command(track_cache)  # railcosim track-cache [--subsoil ...] [--bays N]
main.add_command(ssp)  # railcosim ssp export CASE.toml / ssp run FILE.ssp
main.add_command(run)  # railcosim run [CASE.toml | built-in case name]
main.add_command(figures)  # railcosim figures [--size paper|ci] [-o DIR]
main.add_command(case)  # railcosim case [NAME] [-o FILE]: a commented case file
