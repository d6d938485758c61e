"""``railcosim receptance``: rail receptance of the track-ground model as CSV files.

Methods (``--method``, repeatable), one per way the track FMU can model the track
(``solver.method``, docs/track_fmu.md "Methods"):

* ``modal``: the complex modal model (from the modal cache, reduced on a miss: costly for long
  tracks);
* ``unreduced`` or its synonym ``direct``: the FE model itself, solved per frequency (what
  ``solver.method = 'direct'`` integrates in time; no reduction, any number of bays);
* ``segments``: the FE model with its soil reduced by segments (what ``solver.method =
  'segments'`` integrates in time), solved per frequency, with the ``segments.*`` settings.
"""

from __future__ import annotations

from pathlib import Path

import click

from .track_cache import _parse_settings

_METHODS = ("modal", "unreduced", "direct", "segments")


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
@click.option("--method", "methods", type=click.Choice(_METHODS), multiple=True,
              default=("modal", "unreduced"), show_default=True,
              help="modal: the modal model; unreduced (= direct): the FE model, no "
                   "reduction, for any length; segments: the FE model with its soil reduced "
                   "by segments. Repeat the option for several.")
@click.option("--set", "settings", multiple=True, metavar="NAME=VALUE",
              help="Another track FMU model parameter, e.g. pad.stiffness=3e8, "
                   "modal.cutoff=1500 or segments.cutoff=300 (repeatable).")
@click.option("--out-dir", "-o", type=click.Path(file_okay=False, path_type=Path),
              default=Path("results") / "receptance", show_default=True)
def receptance(subsoil: str, bays: int, sleeper: int | None, fmin: float, fmax: float,
               df: float, methods: tuple[str, ...], settings: tuple[str, ...],
               out_dir: Path) -> None:
    """Point and transfer receptance of the rail above a sleeper and at midspan (CSV files
    with columns f, re, im, abs in Hz and m/N)."""
    import numpy as np
    from railcosim_fmus.track_ground import assemble
    from railcosim_fmus.track_ground.fmu_parameters import method_parameters, model_parameters
    from railcosim_fmus.track_ground.receptance import unreduced_receptance
    from railcosim_fmus.track_ground.segments import reduce_segments

    from railcosim.study.receptance_tables import (
        compute_receptances,
        standard_points,
        write_receptance_csv,
    )

    if fmax <= fmin:
        raise click.BadParameter(f"--fmax = {fmax} must exceed --fmin = {fmin}",
                                 param_hint="--fmax")
    values = {**_parse_settings(settings), "subsoil": subsoil, "bays": bays}
    params, modal = model_parameters(values)
    points = standard_points(params, sleeper if sleeper is not None else bays // 2)
    f = np.arange(fmin, fmax + 0.5 * df, df)
    chosen = tuple(dict.fromkeys(methods))
    # 'direct' is the unreduced FE receptance under the FMU method's name
    library = tuple(dict.fromkeys("unreduced" if m == "direct" else m for m in chosen
                                  if m != "segments"))
    results = compute_receptances(params, f, points, library, modal) if library else {}
    if "direct" in chosen:
        for p in points:
            results[(p.name, "direct")] = results[(p.name, "unreduced")]
        if "unreduced" not in chosen:
            results = {key: h for key, h in results.items() if key[1] != "unreduced"}
    if "segments" in chosen:
        system = reduce_segments(assemble(params), method_parameters(values).segments)
        for p in points:
            results[(p.name, "segments")] = unreduced_receptance(system, f, p.response_x,
                                                                 p.load_x)
    for (name, method), h in results.items():
        path = write_receptance_csv(out_dir / f"{subsoil}_{name}_{method}.csv", f, h,
                                    comment=f"railcosim receptance, {subsoil} subsoil, {bays} "
                                            f"bays, {method} model, {name}")
        click.echo(f"wrote {path}")
