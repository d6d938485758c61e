"""Per-pass cost of the modal track FMU core, a base revision against this tree, in one process.

The base revision's ``fmus`` folder (``git archive``, default the commit before issue 15's
affine passes) is imported as the package ``railcosim_fmus_base`` next to this tree's
``railcosim_fmus``; both cores run the same protocol in alternating blocks, so both see the
same load, and each figure is the best block of the repeats (time.perf_counter).

Per step, as the project's master iterates it: snapshot; pass 1 with the positions the
master's predictor sends (2e-15 m off the exact ones: new positions), forces, do_step, the
rail outputs read; the step Jacobian read (every ``jacobian.*`` value, as the Newton coupling
does after the first pass); pass 2: restore, the exact positions, other forces; pass 3:
restore, the same positions, other forces; the probes read once (every ``probe.*`` value).
Outputs are read through the getters of the core's ``variables()`` table as the FMI glue
calls them (grouped getters: each group source once per read). Printed:
microseconds of each (a pass = restore + inputs + do_step + rail outputs) and of the whole
step (also as the block's CPU time, time.process_time: what a busy machine's waits leave
out), for the numba kernels and the numpy fallback (``RAILCOSIM_NUMBA=0``). The new path
computes the modal state of a repeated pass when it is read (here by the probes), so the
whole step is the fair comparison.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_track_pass.py [--base REV] [--bays 100]
        [--contacts 2] [--steps 100] [--repeats 5] [--compare STEPS]

``--compare 300`` compares instead: every value read (rail outputs of each pass, Jacobian,
probes) over 300 steps, base against new, how many are equal and the largest difference
relative to its series' peak.

The modal model comes from the on-disk cache (reduced first if missing: a minute for 100
bays). ``--contacts 16``: a train's wheels 1.8 m apart.
"""

from __future__ import annotations

import argparse
import importlib
import io
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
SPEED = 200.0 / 3.6
H = 1e-4
BASE = "3eb50f0"
"""The tree before the affine passes, the fused Jacobian and the compiled geometry."""


def _base_package(rev: str, folder: Path) -> str:
    """Extract ``fmus`` of revision ``rev`` as ``folder/railcosim_fmus_base``; its name."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "fmus"], check=True,
                             capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(folder, filter="data")
    (folder / "fmus").rename(folder / "railcosim_fmus_base")
    sys.path.insert(0, str(folder))
    return "railcosim_fmus_base"


def _core(package: str, numba: bool, bays: int, contacts: int, x0: list[float]):
    os.environ["RAILCOSIM_NUMBA"] = "1" if numba else "0"
    os.environ["RAILCOSIM_REUSE"] = "1"
    jit = importlib.import_module(f"{package}.common.jit")
    jit._LOADED.clear()  # the kernel choice follows RAILCOSIM_NUMBA of this core
    core_module = importlib.import_module(f"{package}.track_ground.fmu_core")
    from railcosim.irregularity import default_profile_path

    core = core_module.TrackFmuCore(contacts, default_profile=default_profile_path())
    probe = min(30, bays)
    for name, value in {"subsoil": "stiff", "bays": bays, "irregularity": "default",
                        "probe_sleeper": probe, "probe_rail_x": (probe - 0.5) * 0.65 + 0.325,
                        "probe_soil_x": (probe - 0.5) * 0.65}.items():
        core.set_parameter(name, value)
    for i, x in enumerate(x0):
        core.set_input("x", i, x)
    assert core.exit_initialisation() is None
    assert core.setup().track.compiled == numba
    getters = {spec.name: get for spec, get, _ in core.variables()}
    n = len(x0)
    core.bench_reads = {
        "rail": [getters[f"contact[{i + 1}].{q}"] for i in range(n) for q in ("rail_z",
                                                                            "rail_vz")],
        "jacobian": [get for name, get in getters.items() if name.startswith("jacobian.")],
        "probes": [get for name, get in getters.items() if name.startswith("probe.")]}
    return core


def _read(getters: list) -> list[float]:
    """The values of ``getters`` as the FMI glue reads them: each distinct group source once
    and indexed (grouped getters, issue 15), else every getter."""
    values, sources = [], {}
    for get in getters:
        source = getattr(get, "group_source", None)
        if source is None:
            values.append(float(get()))
            continue
        if source not in sources:
            sources[source] = source()
        values.append(sources[source][get.group_index])
    return values


def _set_pass(core, x0: list[float], k: int, p: int) -> None:
    """The inputs of pass ``p`` of step ``k`` (the protocol of :func:`_block`): the wheels at
    x0 + v h k (the first pass 2e-15 m off, as the master's extrapolation sends them), forces
    varying from step to step and from pass to pass."""
    import math

    for i in range(len(x0)):
        core.set_input("x", i, x0[i] + SPEED * H * k + (2e-15 if p == 0 else 0.0))
        core.set_input("force", i, 89.5e3 + 2e3 * math.sin(k / 9 + i) + 10.0 * p)


def _block(core, x0: list[float], k0: int, steps: int) -> dict[str, float]:
    """Seconds per part over ``steps`` steps from step k0."""
    reads = core.bench_reads
    parts = dict.fromkeys(("pass 1 (new positions)", "pass 2 (exact positions)",
                           "pass 3 (same positions)", "Jacobian read", "probes read",
                           "snapshot"), 0.0)
    names = list(parts)
    t = core._run.time
    cpu = time.process_time()
    for k in range(k0, k0 + steps):
        started = time.perf_counter()
        saved = core.snapshot()
        parts["snapshot"] += time.perf_counter() - started
        for p in range(3):
            started = time.perf_counter()
            if p:
                core.restore(saved)
            _set_pass(core, x0, k, p)
            assert core.do_step(t, H) is None
            _read(reads["rail"])
            parts[names[p]] += time.perf_counter() - started
            if p == 0:
                started = time.perf_counter()
                _read(reads["jacobian"])
                parts["Jacobian read"] += time.perf_counter() - started
        started = time.perf_counter()
        _read(reads["probes"])
        parts["probes read"] += time.perf_counter() - started
        t += H
    cpu = time.process_time() - cpu
    parts["whole step (all above)"] = sum(parts.values())
    parts["whole step, CPU time"] = cpu
    return {key: value / steps for key, value in parts.items()}


def _outputs(core, x0: list[float], steps: int) -> dict[str, list[list[float]]]:
    """Every value the protocol of :func:`_block` reads over ``steps`` steps: the rail
    outputs of each pass, the Jacobian after the first, the probes once a step."""
    t = core._run.time
    rows: dict[str, list[list[float]]] = {"rail": [], "jacobian": [], "probes": []}
    for k in range(1, steps + 1):
        saved = core.snapshot()
        for p in range(3):
            if p:
                core.restore(saved)
            _set_pass(core, x0, k, p)
            assert core.do_step(t, H) is None
            rows["rail"].append(_read(core.bench_reads["rail"]))
            if p == 0:
                rows["jacobian"].append(_read(core.bench_reads["jacobian"]))
        rows["probes"].append(_read(core.bench_reads["probes"]))
        t += H
    return rows


def _compare(cores: dict, x0: list[float], steps: int) -> None:
    """Print how the new path's outputs differ from the base's (--compare)."""
    import numpy as np

    for numba in (True, False):
        base = _outputs(cores[("base", numba)], x0, steps)
        new = _outputs(cores[("new", numba)], x0, steps)
        equal = total = 0
        worst = {}
        for label in base:
            a, b = np.array(base[label]), np.array(new[label])
            equal, total = equal + int(np.sum(a == b)), total + a.size
            worst[label] = float(np.max(np.max(np.abs(a - b), axis=0)
                                        / np.maximum(np.max(np.abs(a), axis=0), 1e-300)))
        print(f"{'numba' if numba else 'numpy'}: {equal} of {total} values "
              f"equal over {steps} steps; largest difference / its series' peak: "
              + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default=BASE, help="git revision of the old path")
    ap.add_argument("--bays", type=int, default=100)
    ap.add_argument("--contacts", type=int, default=2)
    ap.add_argument("--steps", type=int, default=100, help="steps per block")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--compare", type=int, default=0, metavar="STEPS",
                    help="instead of timing: compare the outputs over STEPS steps")
    args = ap.parse_args()
    x0 = [9.0023 - (2.9 if args.contacts == 2 else 1.8) * i for i in range(args.contacts)]
    if args.contacts > 2:
        x0 = [2.5 + 1.8 * (args.contacts - 1 - i) for i in range(args.contacts)]
    with tempfile.TemporaryDirectory(prefix="bench_track_pass_") as work:
        base = _base_package(args.base, Path(work))
        variants = {(label, numba): (package, numba)
                    for numba in (True, False)
                    for label, package in (("base", base), ("new", "railcosim_fmus"))}
        cores = {key: _core(package, numba, args.bays, args.contacts, x0)
                 for key, (package, numba) in variants.items()}
        if args.compare:
            _compare(cores, x0, args.compare)
            return
        best: dict[tuple, dict[str, float]] = {}
        k0 = 1
        for _ in range(args.repeats):
            for key, core in cores.items():
                figures = _block(core, x0, k0, args.steps)
                kept = best.setdefault(key, figures)
                for part, value in figures.items():
                    kept[part] = min(kept[part], value)
            k0 += args.steps
    print(f"load {os.getloadavg()[0]:.2f} (1 min) on {os.cpu_count()} cores; {args.bays} "
          f"bays, {args.contacts} contacts, base {args.base}; best of {args.repeats} blocks "
          f"of {args.steps} steps; microseconds")
    for numba in (True, False):
        kind = "numba" if numba else "numpy"
        print(f"\n| {kind} | base us | new us | base / new |\n|---|---|---|---|")
        for part in best[("base", numba)]:
            old, new = best[("base", numba)][part] * 1e6, best[("new", numba)][part] * 1e6
            print(f"| {part} | {old:.1f} | {new:.1f} | {old / new:.1f} |")


if __name__ == "__main__":
    main()
