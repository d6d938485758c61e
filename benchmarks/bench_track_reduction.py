"""Benchmark: assembly and complex modal reduction of the paper's track-ground mesh.

For the paper case (100 bays, stiff and soft subsoil) prints: free dofs, soil modes, soil cut-
off used, Krylov and shifted soil vectors ('kryl'), real modes below the cut-off, modes
entering the complex eigen-solve, assembly time, cold reduction time (cache empty), cached load
time, and the peak resident memory of the process that did it. Each case runs in its own
process so that the peak memory is its own.

Targets (issue 2, this 2-core machine): cold reduction <= 60 s, cached <= 1 s, peak <= 4 GB.

    python benchmarks/bench_track_reduction.py [--bays 100] [--cases stiff soft rigid]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import tempfile
import time
from pathlib import Path


def _case(ground: str, bays: int, queue) -> None:
    from railcosim_fmus.track_ground import MeshParameters, TrackParameters, assemble
    from railcosim_fmus.track_ground.cache import load_or_reduce
    from railcosim_fmus.track_ground.modal import ModalParameters

    params = TrackParameters.paper(ground, mesh=MeshParameters(bays=bays))
    t0 = time.perf_counter()
    system = assemble(params)
    t_assembly = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        model, cached = load_or_reduce(params, ModalParameters(), directory=Path(tmp))
        t_cold = time.perf_counter() - t0
        assert not cached
        t0 = time.perf_counter()
        _, cached = load_or_reduce(params, ModalParameters(), directory=Path(tmp))
        t_cached = time.perf_counter() - t0
        assert cached
        size = sum(f.stat().st_size for f in Path(tmp).iterdir())
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    queue.put(dict(case=ground, dofs=system.n_dofs, soil=model.n_soil_modes,
                   krylov=model.n_soil_krylov, below=model.n_below_cutoff,
                   soil_cut=model.soil_cutoff_used,
                   real=model.n_real_modes, stored=model.n_modes, assembly=t_assembly,
                   cold=t_cold, cached=t_cached, peak=peak_mb, file_mb=size / 1e6))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bays", type=int, default=100)
    ap.add_argument("--cases", nargs="+", default=["stiff", "soft"])
    args = ap.parse_args()
    ctx = mp.get_context("spawn")
    rows = []
    for ground in args.cases:
        q = ctx.Queue()
        proc = ctx.Process(target=_case, args=(ground, args.bays, q))
        proc.start()
        rows.append(q.get())
        proc.join()
    head = (f"{'case':6} {'dofs':>6} {'soil':>5} {'f_soil':>6} {'kryl':>5} {'<cut':>5} {'real':>5} "
            f"{'stored':>6} {'asm s':>6} {'cold s':>7} {'cache s':>8} {'peak MB':>8} "
            f"{'file MB':>8}")
    print(f"track-ground reduction, {args.bays} bays, default ModalParameters")
    print(head)
    for r in rows:
        print(f"{r['case']:6} {r['dofs']:6d} {r['soil']:5d} {r['soil_cut']:6.1f} "
              f"{r['krylov']:5d} {r['below']:5d} "
              f"{r['real']:5d} {r['stored']:6d} {r['assembly']:6.2f} {r['cold']:7.1f} "
              f"{r['cached']:8.3f} {r['peak']:8.0f} {r['file_mb']:8.1f}")
    print("targets: cold <= 60 s, cached <= 1 s, peak <= 4096 MB")


if __name__ == "__main__":
    main()
