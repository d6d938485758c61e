"""libcosim's fixed step for the project's vehicle + track FMUs: stability, accuracy, cost.

Run: ``python benchmarks/bench_libcosim_step.py [STEP ...]`` (builds both FMUs and reduces
the 30-bay rigid-base track into a temporary folder). Runs the host case of the third-party
tests (tests/conftest.py HOST_CASE, 0.05 s) with the project master (1e-4 s) and with
libcosim's fixed-step algorithm from the written OspSystemStructure.xml at each step, and
prints per step: whether the run completed, the peak force, the dynamic RMS error of both
wheel forces against the master, the pointwise RMS difference (in % of the dynamic RMS), the
damping ratio the delayed P1 model predicts (tests/test_third_party_libcosim.py::p1_mode) and
the wall time.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TESTS = Path(__file__).resolve().parent.parent / "tests"
sys.path.insert(0, str(TESTS))
from conftest import HOST_CASE  # noqa: E402
from test_third_party_libcosim import FORCES, p1_mode, run_libcosim  # noqa: E402

STEPS = (1e-4, 5e-5, 4e-5, 3e-5, 2.5e-5, 2e-5, 1e-5, 5e-6)


def main(steps: tuple[float, ...]) -> None:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from railcosim_fmus.track_ground.fmu_core import load_modal_model, model_parameters
    from railcosim_orchestrator.api import run_case
    from railcosim_orchestrator.case import load_case
    from railcosim_orchestrator.ssp import describe_case, write_osp

    from railcosim.build.fmubuild import build_project_fmu

    log_output_level(CosimLogLevel.ERROR)
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        os.environ["RAILCOSIM_CACHE_DIR"] = str(root / "cache")
        vehicle = build_project_fmu("vehicle", root)
        track = build_project_fmu("track_ground", root)
        case_file = root / "host_case.toml"
        case_file.write_text(HOST_CASE.format(vehicle=vehicle.as_posix(),
                                              track=track.as_posix()))
        case = load_case(case_file)
        system = describe_case(case)
        track_values = system.component("track").start_values
        params, modal = model_parameters({k: track_values[k] for k in ("subsoil", "bays")})
        model = load_modal_model(params, modal)
        contact_x = system.component("vehicle").start_values["first_wheel_position"]

        started = time.perf_counter()
        result = run_case(case, progress=False)
        wall = time.perf_counter() - started
        master_time = result.time[1:]
        master = np.column_stack([result[f"vehicle.{n}"] for n in FORCES])[1:]
        master_rms = master.std(axis=0)
        print(f"master 1e-4 s: {len(master_time)} steps, {result.mean_iterations:.2f} passes "
              f"per step, dynamic RMS {master_rms[0]:.0f} / {master_rms[1]:.0f} N, "
              f"{wall:.1f} s")
        print("step      completed  peak/static  RMS error 1, 2     pointwise 1, 2   "
              "P1 zeta   wall")
        for step in steps:
            config = write_osp(system, root / f"osp_{step:g}", base_step=step)
            execution = CosimExecution.from_osp_config_file(str(config))
            started = time.perf_counter()
            lib_time, lib, completed = run_libcosim(execution, case.stop_time, step)
            wall = time.perf_counter() - started
            s = p1_mode(model, contact_x, 2 * step)
            zeta = -s.real / abs(s)
            peak = np.nanmax(lib) / 89516.25
            line = f"{step:8.1e}  {str(completed):9s}  {peak:11.2f}  "
            grid = np.rint(master_time / step).astype(int) - 1
            if completed and abs(step * round(1e-4 / step) - 1e-4) < 1e-12 and peak < 2:
                sample = lib[grid]
                rms_error = sample.std(axis=0) / master_rms - 1
                pointwise = np.sqrt(np.mean((sample - master) ** 2, axis=0)) / master_rms
                line += (f"{rms_error[0]:+7.2%} {rms_error[1]:+7.2%}   "
                         f"{pointwise[0]:6.1%} {pointwise[1]:6.1%}  ")
            else:
                line += f"{'-':>16s}   {'-':>13s}  "
            print(line + f"{zeta:+7.2%}  {wall:5.1f} s")
        print(f"P1 without delay: {p1_mode(model, contact_x, 0.0).imag / 2 / math.pi:.0f} Hz")


if __name__ == "__main__":
    main(tuple(float(a) for a in sys.argv[1:]) or STEPS)
