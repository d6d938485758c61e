"""``railcosim receptance``: rail receptance of the track-ground model as CSV files."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("receptance")
@click.option("--subsoil", type=click.Choice(["stiff", "soft", "rigid"]), default="stiff",
              show_default=True, help="Paper ground case (rigid: ballast on a rigid base).")
@click.option("--bays", type=click.IntRange(min=2), default=100, show_default=True,
              help="Number of sleeper bays.")
@click.option("--sleeper", type=int, default=None,
              help="Sleeper index (1-based) of the points [default: middle of the track].")
@click.option("--fmin", type=click.FloatRange(min=0.0), default=5.0, show_default=True,
              help="Lowest frequency, Hz.")
@click.option("--fmax", type=click.FloatRange(min=0.0, min_open=True), default=1500.0,
              show_default=True, help="Highest frequency, Hz.")
@click.option("--df", type=click.FloatRange(min=0.0, min_open=True), default=5.0,
              show_default=True, help="Frequency step, Hz.")
@click.option("--method", "methods", type=click.Choice(["modal", "unreduced"]), multiple=True,
              default=("modal", "unreduced"), show_default=True,
              help="Modal model, unreduced FE model, or both (repeat the option).")
@click.option("--out-dir", "-o", type=click.Path(file_okay=False, path_type=Path),
              default=Path("results") / "receptance", show_default=True)
def receptance(subsoil: str, bays: int, sleeper: int | None, fmin: float, fmax: float,
               df: float, methods: tuple[str, ...], out_dir: Path) -> None:
    """Point and transfer receptance of the rail above a sleeper and at midspan (CSV files
    with columns f, re, im, abs in Hz and m/N)."""
    import numpy as np
    from railcosim_fmus.track_ground import MeshParameters, TrackParameters

    from railcosim.study.receptance_tables import (
        compute_receptances,
        standard_points,
        write_receptance_csv,
    )

    if fmax <= fmin:
        raise click.BadParameter(f"--fmax = {fmax} must exceed --fmin = {fmin}",
                                 param_hint="--fmax")
    params = TrackParameters.paper(subsoil, mesh=MeshParameters(bays=bays))
    points = standard_points(params, sleeper if sleeper is not None else bays // 2)
    f = np.arange(fmin, fmax + 0.5 * df, df)
    results = compute_receptances(params, f, points, tuple(dict.fromkeys(methods)))
    for (name, method), h in results.items():
        path = write_receptance_csv(out_dir / f"{subsoil}_{name}_{method}.csv", f, h,
                                    comment=f"railcosim receptance, {subsoil} subsoil, {bays} "
                                            f"bays, {method} model, {name}")
        click.echo(f"wrote {path}")
