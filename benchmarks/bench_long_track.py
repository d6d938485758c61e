"""Benchmark (issue 14): long tracks with the three track-ground methods.

For each method, track length (bays) and ground prints: the dofs stepped in time (complex
modes for ``modal``), the cold preparation time (assembly, reduction, the factorisation of the
step matrix; CPU seconds of the process, ``time.process_time``, one BLAS thread), the peak
resident memory of the process, what is stored on disk (the modal cache file; nothing for the
other two), the warm cost of a step (two contacts, the FMU's probes: the first pass of a step
and a repeated pass from the same state with the same positions, as a co-simulation master
iterates, microseconds) and the largest receptance error against the unreduced FE model per
frequency band (point receptances above a sleeper and at midspan near the middle of the
track and the transfer receptance between them, relative to the geometric mean of the two
point receptances; computed up to ``--receptance-bays`` bays: the unreduced receptance of a
long fine-meshed track is itself the expensive part).

Methods (``solver.method`` of the track FMU, docs/track_fmu.md "Methods"):
- ``modal``: the paper's complex modal superposition (default ModalParameters);
- ``direct``: the FE model integrated in time (railcosim_fmus.track_ground.direct, default
  scheme Radau IIA): its model is the unreduced one, so its receptance error is 0 by
  construction and is not computed (printed as 0);
- ``segments``: the soil reduced by segmented Craig-Bampton (segments.py), then integrated.
The time discretisation's own error (the same for direct and segments, set by the step h and
the scheme, not by the length) is measured in tests/test_track_direct.py and
docs/track_direct.md.

Soft ground runs on the soil mesh sized from the layers' shear waves (6 elements per
wavelength at 80 Hz, ``MeshParameters.soil_elements_per_wavelength = 6``) unless
``--coarse-soft``; stiff and rigid on the default mesh. Each case runs in its own process so
that its peak memory is its own.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_long_track.py \
        [--methods direct segments] [--bays 30 100 300 1000] [--grounds stiff soft] \
        [--receptance-bays 30] [--coarse-soft]

Targets (issue 14, this 2-core machine): 100 bays stiff <= 20 s, soft <= 25 s; 300 bays
stiff <= 180 s and <= 6 GB, stored <= 200 MB; 1,000 bays <= 15 min and <= 16 GB;
receptance: rigid < 1 % to 1 kHz, stiff <= 1.5 % in 80-400 Hz and < 1 % elsewhere, soft
<= 3 % everywhere from 5 Hz.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402  (after the thread setting)

#: Frequency bands of the receptance comparison, Hz, with grids fine enough to land near the
#: resonance peaks of a 3 % damped soil and of the track.
BANDS = {"5-40": np.arange(5.0, 40.0, 2.5), "40-80": np.arange(40.0, 80.0, 2.5),
         "80-400": np.arange(80.0, 400.0, 10.0), "400-1000": np.arange(400.0, 1001.0, 20.0)}
SPEED = 200.0 / 3.6
WHEEL_LOAD = 89.5e3
WHEEL_SPACING = 2.9
STEP = 1e-4
STEPS = 200


def _points(params) -> tuple[float, float]:
    xs = params.sleeper_position(max(1, params.mesh.bays // 2))
    return xs, xs + 0.5 * params.sleeper.spacing


def receptance_errors(params, system, receptance) -> dict[str, float]:
    """Largest relative error per band of ``receptance(f, a, b)`` against the unreduced FE
    receptance of ``system`` (point above a sleeper, point at midspan, transfer)."""
    from railcosim_fmus.track_ground.receptance import unreduced_receptance

    xs, xm = _points(params)
    out = {}
    for band, f in BANDS.items():
        exact = {(a, b): unreduced_receptance(system, f, a, b)
                 for a, b in ((xs, xs), (xm, xm), (xs, xm))}
        err = 0.0
        for (a, b), h in exact.items():
            level = np.abs(h) if a == b else np.sqrt(np.abs(exact[(a, a)]) *
                                                     np.abs(exact[(b, b)]))
            err = max(err, float((np.abs(receptance(f, a, b) - h) / level).max()))
        out[band] = err
    return out


def _probes(params) -> dict:
    k = min(30, params.mesh.bays)
    return {"sleeper": np.array([k - 1]), "ballast_bottom": np.array([k - 1]),
            "rail": np.array([params.sleeper_position(k), 0.5])}


def step_costs(track, params) -> tuple[float, float]:
    """(first pass, repeated pass) CPU seconds per step of ``track`` (two contacts at
    200 km/h near a third of the track, constant wheel loads, probes read once per step)."""
    x0 = 0.3 * params.track_length + WHEEL_SPACING
    state = track.static_state(np.array([x0, x0 - WHEEL_SPACING]), np.full(2, WHEEL_LOAD))
    first = repeated = 0.0
    for n in range(1, STEPS + 1):
        x = x0 + SPEED * STEP * n
        positions = np.array([x, x - WHEEL_SPACING])
        t0 = time.process_time()
        new, out = track.step(state, positions, np.full(2, WHEEL_LOAD), STEP)
        _ = out.probes
        t1 = time.process_time()
        track.step(state, positions, np.full(2, 1.01 * WHEEL_LOAD), STEP)
        t2 = time.process_time()
        first += t1 - t0
        repeated += t2 - t1
        state = new
    return first / STEPS, repeated / STEPS


def _case(method: str, ground: str, bays: int, fine_soft: bool, receptance: bool,
          queue) -> None:
    from railcosim_fmus.track_ground import MeshParameters, TrackParameters, assemble

    fine = ground == "soft" and fine_soft
    mesh = MeshParameters(bays=bays, soil_elements_per_wavelength=6.0 if fine else 0.0)
    params = TrackParameters.paper(ground, mesh=mesh)
    row: dict = dict(method=method, case=ground + (" fine" if fine else ""), bays=bays)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.process_time()
        if method == "modal":
            from railcosim_fmus.track_ground.cache import load_or_reduce
            from railcosim_fmus.track_ground.dynamics import MovingLoadTrack
            from railcosim_fmus.track_ground.modal import ModalParameters
            from railcosim_fmus.track_ground.receptance import modal_receptance

            model, _ = load_or_reduce(params, ModalParameters(), directory=Path(tmp))
            track = MovingLoadTrack(model, probes=_probes(params))
            row["dofs"] = model.n_modes

            def response(f, a, b):
                return modal_receptance(model, f, a, b)
        else:
            from railcosim_fmus.track_ground.direct import DirectTrack
            from railcosim_fmus.track_ground.receptance import unreduced_receptance

            system = assemble(params)
            if method == "segments":
                from railcosim_fmus.track_ground.segments import SegmentSettings, reduce_segments

                system = reduce_segments(system, SegmentSettings())
            track = DirectTrack(system, probes=_probes(params))
            x = np.array([0.3 * params.track_length + WHEEL_SPACING])
            track.step(track.static_state(x, np.array([WHEEL_LOAD])), x, np.array([WHEEL_LOAD]),
                       STEP)  # the factorisation of the step matrix is part of the cold cost
            row["dofs"] = track.n_dofs
            reduced = system

            def response(f, a, b):
                return unreduced_receptance(reduced, f, a, b)
        row["cold"] = time.process_time() - t0
        row["peak"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        row["file_mb"] = sum(f.stat().st_size for f in Path(tmp).iterdir()) / 1e6
    row["first_us"], row["repeat_us"] = (1e6 * c for c in step_costs(track, params))
    if method == "direct":
        row["errors"] = dict.fromkeys(BANDS, 0.0)  # the model is the FE model itself
    elif receptance:
        row["errors"] = receptance_errors(params, assemble(params), response)
    queue.put(row)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", nargs="+", default=["direct", "segments"],
                    choices=["modal", "direct", "segments"])
    ap.add_argument("--bays", type=int, nargs="+", default=[30, 100, 300, 1000])
    ap.add_argument("--grounds", nargs="+", default=["stiff", "soft"],
                    choices=["stiff", "soft", "rigid"])
    ap.add_argument("--receptance-bays", type=int, default=30,
                    help="compute receptance errors up to this many bays")
    ap.add_argument("--coarse-soft", action="store_true",
                    help="soft ground on the default soil mesh")
    args = ap.parse_args()
    ctx = mp.get_context("spawn")
    print(f"long tracks, h = {STEP:g} s, OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS')}; errors: largest relative receptance "
          "error vs the unreduced FE model, %")
    print(f"{'method':8} {'bays':>5} {'ground':10} {'dofs':>7} {'cold s':>7} {'peak MB':>8} "
          f"{'file MB':>8} {'step us':>8} {'again us':>8} "
          + " ".join(f"{b + ' Hz':>11}" for b in BANDS), flush=True)
    for method in args.methods:
        for bays in args.bays:
            if method == "modal" and bays > 100:
                print(f"{method:8} {bays:5d} (skipped: the dense eigen-solve grows as m^3, "
                      "issue 14's estimate 25-55 min at 300 bays)", flush=True)
                continue
            for ground in args.grounds:
                q = ctx.Queue()
                proc = ctx.Process(target=_case, args=(method, ground, bays,
                                                       not args.coarse_soft,
                                                       bays <= args.receptance_bays, q))
                proc.start()
                r = q.get()
                proc.join()
                errors = r.get("errors", {})
                text = " ".join(f"{100 * errors[b]:11.3f}" if b in errors else f"{'-':>11}"
                                for b in BANDS)
                print(f"{method:8} {r['bays']:5d} {r['case']:10} {r['dofs']:7d} "
                      f"{r['cold']:7.1f} {r['peak']:8.0f} {r['file_mb']:8.1f} "
                      f"{r['first_us']:8.0f} {r['repeat_us']:8.0f} {text}", flush=True)


if __name__ == "__main__":
    main()
