"""Write the stored reference results of tests/test_reference_regression.py.

    python tests/data/reference/make_reference_data.py

Case (the same as ``regression_case()`` below, used by the test): the X2000 bogie (2 wheels,
Table 1 split to one rail) at 200 km/h on the 30-bay CI track on a RIGID base (the track
FMU's parameters subsoil = 'rigid', bays = 30, everything else default: modal cut-off
2000 Hz), the shipped default irregularity (railcosim/data/irregularity_default.csv), leading
wheel from x = 5.9023 m, 0.05 s from static equilibrium, outputs every 0.5 ms, probes at
sleeper 15 (x = 9.425 m), rail probe at 9.75 m. Solvers: monolithic modal (Radau IIA,
max_step 2.5e-5 s) and unreduced FE (Newmark, step 5e-6 s). Written with the reference
solvers' own writer (the co-simulation's results.csv format), one folder per method.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
RECORDS = ("track.probe.rail_at_sleeper.z", "track.probe.sleeper.z", "track.probe.sleeper.az",
           "vehicle.wheel[1].z", "vehicle.frame.z")
MONOLITHIC_STEP = 2.5e-5
NEWMARK_STEP = 5e-6


def regression_case(cache_directory: Path | None = None):
    """The stored results' case (see the module docstring)."""
    from railcosim_fmus.track_ground.fmu_core import model_parameters
    from railcosim_fmus.vehicle.parameters import x2000_parameters

    from railcosim.irregularity import default_profile_path
    from railcosim.reference import ProbePoints, RailSurface, ReferenceCase

    track, modal = model_parameters({"subsoil": "rigid", "bays": 30})
    return ReferenceCase(vehicle=x2000_parameters(2), track=track, modal=modal,
                         stop_time=0.05, output_interval=5e-4, first_wheel_position=5.9023,
                         surface=RailSurface.from_csv(default_profile_path()),
                         probes=ProbePoints(15, 9.75, 9.5), records=RECORDS,
                         cache_directory=cache_directory)


def main() -> None:
    from railcosim.reference import solve_monolithic, solve_unreduced
    from railcosim.reference.monolithic import MonolithicSettings
    from railcosim.reference.unreduced import UnreducedSettings

    with tempfile.TemporaryDirectory() as cache:
        case = regression_case(Path(cache))
        runs = {"monolithic": solve_monolithic(case, MonolithicSettings(max_step=MONOLITHIC_STEP),
                                               output_dir=HERE / "monolithic", write_mat=False),
                "unreduced": solve_unreduced(case, UnreducedSettings(step=NEWMARK_STEP),
                                             output_dir=HERE / "unreduced", write_mat=False)}
    for method, run in runs.items():
        print(f"{method}: {HERE / method / 'results.csv'} ({len(run.time)} rows)",
              file=sys.stderr)
    shutil.rmtree(HERE / "__pycache__", ignore_errors=True)


if __name__ == "__main__":
    main()
