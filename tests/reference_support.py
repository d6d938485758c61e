"""The CI-sized coupled case of the reference tests (issue 6) and its runs, made once per session.

The case: the X2000 bogie (2 wheels) at 200 km/h on the 30-bay stiff CI track of the track tests
(``ci_track("stiff")``: default modal settings, probes at sleeper 15 in the middle), from x =
5.9023 m (leading wheel; the trailing one starts at 3.0 m) for 0.15 s, with the shipped default
irregularity ('default') or a smooth rail ('none'). Both wheels pass the probe sleeper (x = 9.425
m) at 0.063 s and 0.116 s. Comparison quantities are taken after a 0.03 s lead-in (the start from
statics). The start position is not a multiple of the element length divided by the speed step: a
wheel never sits exactly on a rail node at an output time, where the rail slope (hence rail_vz)
jumps and which side a rounding picks would be arbitrary.

``ReferenceStudy`` writes the co-simulation case files and runs the co-simulation (both FMUs
through the orchestrator), the monolithic and the unreduced reference on demand, memoised, so
that the test modules share the runs.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

SPEED = 200.0 / 3.6
FIRST_WHEEL = 5.9023
STOP_TIME = 0.15
LEAD_IN = 0.03
PROBE = {"probe_sleeper": 15, "probe_rail_x": 9.75, "probe_soil_x": 9.5}
RECORDS = ["track.probe.rail_at_sleeper.z", "track.probe.sleeper.z", "track.probe.sleeper.az",
           "vehicle.contact[1].compression"]

CASE = """\
# CI case of the reference tests (tests/reference_support.py)
[simulation]
stop_time = {stop}

[step]
max_step = {step}

[coupling]
interface = ["contact[*].*"]

[[coupling.tolerance]]
unit = "N"
atol = 1.0e-3
rtol = 1.0e-6

[[fmu]]
name = "vehicle"
path = "{vehicle}"
parameters = {{ speed = {speed!r}, first_wheel_position = {first} }}

[[fmu]]
name = "track"
path = "{track}"
parameters = {{ subsoil = "{subsoil}", bays = 30, probe_sleeper = 15, \
probe_rail_x = 9.75, probe_soil_x = 9.5, initial_speed = {speed!r}, \
irregularity = "{irregularity}", cache_directory = "{cache}" }}

[output]
variables = [{records}]
{interval}mat = false
progress = false
"""


class ReferenceStudy:
    """Case files and memoised runs of the CI case (see the module docstring)."""

    def __init__(self, folder: Path, vehicle_fmu: Path, track_fmu: Path, cache: Path) -> None:
        self.folder = Path(folder)
        self.vehicle_fmu = Path(vehicle_fmu)
        self.track_fmu = Path(track_fmu)
        self.cache = Path(cache)
        self._runs: dict = {}

    def case_file(self, irregularity: str = "default", step: float = 1e-4,
                  interval: float | None = None, stop_time: float = STOP_TIME,
                  subsoil: str = "stiff") -> Path:
        """Write (once) and return the TOML case file (``subsoil``: 'stiff', or 'rigid' for
        the same case on a rigid base)."""
        name = f"ci_{subsoil}_{irregularity}_{step:g}_{interval or 0:g}_{stop_time:g}"
        path = self.folder / f"{name}.toml"
        if not path.exists():
            path.write_text(CASE.format(
                stop=stop_time, step=step, vehicle=self.vehicle_fmu.as_posix(),
                track=self.track_fmu.as_posix(), speed=SPEED, first=FIRST_WHEEL,
                irregularity=irregularity, cache=self.cache.as_posix(), subsoil=subsoil,
                records=", ".join(f'"{r}"' for r in RECORDS),
                interval=f"interval = {interval}\n" if interval else ""))
        return path

    def cosim(self, irregularity: str = "default", step: float = 1e-4,
              interval: float | None = None, subsoil: str = "stiff"):
        """Co-simulation result (orchestrator Result) of the case, written to disk too."""
        key = ("cosim", irregularity, step, interval, subsoil)
        if key not in self._runs:
            from railcosim_orchestrator.api import run_case
            from railcosim_orchestrator.case import load_case

            path = self.case_file(irregularity, step, interval, subsoil=subsoil)
            self._runs[key] = run_case(load_case(path), output_dir=path.with_suffix(""))
        return self._runs[key]

    def reference_case(self, irregularity: str = "default", step: float = 1e-4,
                       subsoil: str = "stiff"):
        from railcosim.reference import load_reference_case

        return load_reference_case(self.case_file(irregularity, step, subsoil=subsoil))

    def monolithic(self, irregularity: str = "default", step: float = 1e-4,
                   max_step: float = 5e-5, subsoil: str = "stiff", **changes):
        """Monolithic modal reference on the co-simulation's output grid (step)."""
        key = ("monolithic", irregularity, step, max_step, subsoil,
               tuple(sorted(changes.items())))
        if key not in self._runs:
            from railcosim.reference import solve_monolithic
            from railcosim.reference.monolithic import MonolithicSettings

            case = replace(self.reference_case(irregularity, step, subsoil), **changes)
            self._runs[key] = solve_monolithic(case, MonolithicSettings(max_step=max_step),
                                               write_mat=False)
        return self._runs[key]

    def unreduced(self, irregularity: str = "default", step: float = 1e-4,
                  newmark_step: float = 1e-5):
        """Unreduced reference on the co-simulation's output grid."""
        key = ("unreduced", irregularity, step, newmark_step)
        if key not in self._runs:
            from railcosim.reference import solve_unreduced
            from railcosim.reference.unreduced import UnreducedSettings

            self._runs[key] = solve_unreduced(self.reference_case(irregularity, step),
                                              UnreducedSettings(step=newmark_step),
                                              write_mat=False)
        return self._runs[key]
