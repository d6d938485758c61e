"""``railcosim track-cache``: precompute the track FMU's modal models into the modal cache.

The track FMU loads its reduced modal model from the cache of
:mod:`railcosim_fmus.track_ground.cache` and reduces it on a miss, which for the paper's 100-bay
track takes about a minute in the first fmi2ExitInitializationMode (or first output read in
initialisation mode). This command does that work ahead, for the same parameter names and
values the FMU takes, so that the first simulation starts at once.

With ``--set solver.method=direct`` (or ``segments``) the FMU integrates the FE model in time
and uses no modal model: the command says so and stores nothing (exit status 0).
"""

from __future__ import annotations

from pathlib import Path

import click


def _parse_settings(settings: tuple[str, ...]) -> dict[str, object]:
    from railcosim_fmus.track_ground.fmu_core import MODEL_PARAMETER_NAMES as model_keys
    from railcosim_fmus.track_ground.fmu_core import STUDY_PARAMETERS

    kinds = {p.name: p.type for p in STUDY_PARAMETERS}
    values: dict[str, object] = {}
    for item in settings:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep:
            raise click.BadParameter(f"{item!r}: expected NAME=VALUE", param_hint="--set")
        if name not in model_keys:
            raise click.BadParameter(
                f"{name!r} is not a parameter of the modal model or of the method; choose "
                f"from {', '.join(k for k in model_keys if k not in ('subsoil', 'bays'))}",
                param_hint="--set")
        if kinds[name] == "String":
            values[name] = text
            continue
        if kinds[name] == "Boolean":
            if text.strip().lower() not in ("true", "false"):
                raise click.BadParameter(f"{item!r}: {text!r} is not true or false",
                                         param_hint="--set")
            values[name] = text.strip().lower() == "true"
            continue
        try:
            values[name] = int(text) if kinds[name] == "Integer" else float(text)
        except ValueError:
            raise click.BadParameter(f"{item!r}: {text!r} is not a number",
                                     param_hint="--set") from None
    return values


@click.command("track-cache")
@click.option("--subsoil", "subsoils", type=click.Choice(["stiff", "soft", "rigid"]),
              multiple=True, default=("stiff", "soft"), show_default=True,
              help="Ground case(s) to precompute (repeat the option).")
@click.option("--bays", type=click.IntRange(min=1), default=100, show_default=True,
              help="Number of sleeper bays (the FMU parameter 'bays').")
@click.option("--set", "settings", multiple=True, metavar="NAME=VALUE",
              help="Another track FMU model parameter, e.g. pad.stiffness=3e8 or "
                   "subsoil.layers[1].youngs_modulus=5e7 (repeatable).")
@click.option("--cache-dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Cache folder (the FMU parameter 'cache_directory') [default: "
                   "$RAILCOSIM_CACHE_DIR/modal or the user cache folder].")
def track_cache(subsoils: tuple[str, ...], bays: int, settings: tuple[str, ...],
                cache_dir: Path | None) -> None:
    """Reduce the track-ground model for the track FMU's parameters and store it in the cache
    (a model already there is only loaded)."""
    from railcosim_fmus.track_ground.fmu_core import load_modal_model, model_parameters
    from railcosim_fmus.track_ground.fmu_parameters import method_parameters

    extra = _parse_settings(settings)
    for subsoil in dict.fromkeys(subsoils):
        values = {**extra, "subsoil": subsoil, "bays": bays}
        params, modal = model_parameters(values)
        method = method_parameters(values).method
        if method != "modal":
            click.echo(f"solver.method = {method}: the track FMU integrates the FE model "
                       f"({subsoil}, {bays} bays) in time and uses no modal model; nothing to "
                       "cache")
            continue
        load_modal_model(params, modal, cache_dir, log=lambda line: click.echo(line))
