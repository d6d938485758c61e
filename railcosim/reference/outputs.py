"""Outputs of the reference solvers, named and written as the co-simulation writes them.

Both solvers produce one :class:`Snapshot` per output time. Here the snapshots become rows
whose columns carry the co-simulation's names ('instance.variable' of the two FMUs, e.g.
``vehicle.contact[1].force``, ``track.contact[1].rail_z``, ``track.probe.sleeper.az``), and
are written with the orchestrator's own :class:`railcosim_orchestrator.recording.Recorder`: the same
``results.csv`` / ``steps.csv`` / ``results.mat`` files, so that a co-simulation and a
reference run of one case file can be compared column by column.

Columns: ``time``, then the interface variables in the order the co-simulation lists them
(the outputs feeding the FMU that comes first in the case, then those feeding the other one),
then the case's ``[output].variables`` that the reference solvers compute (every vehicle and
track output; ``OutputTable.all_names()`` lists them).

In steps.csv, a 'step' is one output interval; ``iterations`` counts the Newton iterations on
the contact forces in it (summed over the solver's internal steps), ``residual`` is the
largest final Newton correction relative to its tolerance.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from railcosim_fmus.vehicle.parameters import VehicleParameters
from railcosim_fmus.vehicle.train import TrainParameters

from .case import ReferenceCase

__all__ = ["Snapshot", "OutputTable", "PROBE_GROUPS"]

PROBE_GROUPS = ("rail_at_sleeper", "sleeper", "ballast_bottom", "rail", "soil_surface")
"""Probe groups of the track FMU (z, vz, az each)."""


@dataclass
class Snapshot:
    """Every output quantity at one instant (SI units, z positive downward).

    Attributes:
        time: s.
        x: (n,) wheel positions, m.
        force: (n,) contact forces, N.
        compression: (n,) Hertz compression wheel_z - rail_z, m.
        rail_deflection: (n,) rail deflection under each wheel (no irregularity), m.
        irregularity: (n,) irregularity under each wheel, m.
        rail_vz: (n,) total time derivative of rail deflection + irregularity following the
            wheel, m/s (Eq. 17).
        positions, velocities, accelerations: vehicle dofs (frame z, [pitch], wheel z ...).
        probes: group -> (z, vz, az).
    """

    time: float
    x: np.ndarray
    force: np.ndarray
    compression: np.ndarray
    rail_deflection: np.ndarray
    irregularity: np.ndarray
    rail_vz: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    probes: dict[str, tuple[float, float, float]] = field(default_factory=dict)


def _vehicle_outputs(n: int, has_pitch: bool | None, wheel0: int = 0,
                     dof0: int = 0) -> dict[str, tuple[str, int]]:
    """Vehicle output name -> (kind, index) for a vehicle whose wheels are the train's wheels
    wheel0 ... and whose dofs start at dof0 in the train's q; ``has_pitch`` None: a vehicle
    that is not the bogie model (only its contact outputs are named)."""
    out: dict[str, tuple[str, int]] = {}
    for i in range(n):
        out[f"contact[{i + 1}].x"] = ("x", wheel0 + i)
        out[f"contact[{i + 1}].force"] = ("force", wheel0 + i)
        out[f"contact[{i + 1}].compression"] = ("compression", wheel0 + i)
    if has_pitch is None:
        return out
    first = dof0 + (2 if has_pitch else 1)
    for i in range(n):
        out[f"wheel[{i + 1}].z"] = ("positions", first + i)
        out[f"wheel[{i + 1}].vz"] = ("velocities", first + i)
        out[f"wheel[{i + 1}].az"] = ("accelerations", first + i)
    out["frame.z"] = ("positions", dof0)
    out["frame.vz"] = ("velocities", dof0)
    out["frame.az"] = ("accelerations", dof0)
    if has_pitch:
        out["frame.pitch"] = ("positions", dof0 + 1)
        out["frame.pitch_rate"] = ("velocities", dof0 + 1)
        out["frame.pitch_acceleration"] = ("accelerations", dof0 + 1)
    return out


def _vehicles(case: ReferenceCase) -> list[tuple[str, int, dict[str, tuple[str, int]]]]:
    """(instance name, wheel count, outputs) of each vehicle of the case, leading first."""
    vehicle = case.vehicle
    if not isinstance(vehicle, TrainParameters):
        return [(case.instance_names[0], case.wheel_count,
                 _vehicle_outputs(case.wheel_count, vehicle.has_pitch))]
    out = []
    for name, model, wheels, dofs in zip(case.vehicle_instances, vehicle.vehicles,
                                         vehicle.wheel_slices(), vehicle.dof_slices(),
                                         strict=True):
        parameters = model.parameters
        pitch = parameters.has_pitch if isinstance(parameters, VehicleParameters) else None
        count = wheels.stop - wheels.start
        out.append((name, count, _vehicle_outputs(count, pitch, wheels.start, dofs.start)))
    return out


def _track_outputs(n: int) -> dict[str, tuple[str, int]]:
    """Track output name -> (kind, index)."""
    out: dict[str, tuple[str, int]] = {}
    for i in range(n):
        out[f"contact[{i + 1}].rail_z"] = ("rail_z", i)
        out[f"contact[{i + 1}].rail_vz"] = ("rail_vz", i)
        out[f"contact[{i + 1}].rail_deflection"] = ("rail_deflection", i)
        out[f"contact[{i + 1}].irregularity"] = ("irregularity", i)
    for group in PROBE_GROUPS:
        for j, suffix in enumerate(("z", "vz", "az")):
            out[f"probe.{group}.{suffix}"] = (f"probe:{group}", j)
    return out


def _value(snapshot: Snapshot, kind: str, index: int) -> float:
    if kind == "rail_z":
        return float(snapshot.rail_deflection[index] + snapshot.irregularity[index])
    if kind.startswith("probe:"):
        return float(snapshot.probes[kind[6:]][index])
    return float(getattr(snapshot, kind)[index])


def _column(arrays: dict[str, np.ndarray], kind: str, index: int) -> np.ndarray:
    """:func:`_value` at every output time of a run given as arrays (one row per output
    time, the fields of :class:`Snapshot`; probes (n_out, 5, 3) in PROBE_GROUPS order)."""
    if kind == "rail_z":
        return arrays["rail_deflection"][:, index] + arrays["irregularity"][:, index]
    if kind.startswith("probe:"):
        return arrays["probes"][:, PROBE_GROUPS.index(kind[6:]), index]
    return arrays[kind][:, index]


class OutputTable:
    """Column names of a case and the rows of its snapshots."""

    def __init__(self, case: ReferenceCase) -> None:
        n = case.wheel_count
        track_name = case.instance_names[1]
        vehicles = _vehicles(case)
        track = _track_outputs(n)
        feeds_vehicle = [f"{track_name}.contact[{i + 1}].{q}" for i in range(n)
                         for q in ("rail_z", "rail_vz")]
        feeds_track = [f"{name}.contact[{i + 1}].{q}" for name, count, _ in vehicles
                       for i in range(count) for q in ("x", "force")]
        interface = feeds_vehicle + feeds_track if case.vehicle_first else \
            feeds_track + feeds_vehicle
        self.available: dict[str, tuple[str, int]] = {
            **{f"{name}.{k}": v for name, _, outputs in vehicles for k, v in outputs.items()},
            **{f"{track_name}.{k}": v for k, v in track.items()},
        }
        if case.interface:  # the co-simulation's order; what the solvers lack is skipped
            interface = [name for name in case.interface if name in self.available]
        self.skipped: list[str] = [r for r in (*case.interface, *case.records)
                                   if r not in self.available]
        records = [r for r in dict.fromkeys(case.records)
                   if r in self.available and r not in interface]
        self.names: list[str] = interface + records
        self._columns = [self.available[name] for name in self.names]

    def row(self, snapshot: Snapshot) -> np.ndarray:
        return np.array([_value(snapshot, kind, index) for kind, index in self._columns])

    def values(self, arrays: dict[str, np.ndarray]) -> np.ndarray:
        """The rows of every output time at once, from a run given as arrays (see
        :func:`_column`; the compiled monolithic run's): ``row`` of each snapshot."""
        values = np.empty((arrays["time"].size, len(self.names)))
        for j, (kind, index) in enumerate(self._columns):
            values[:, j] = _column(arrays, kind, index)
        return values

    def series(self, snapshots: Sequence[Snapshot], name: str) -> np.ndarray:
        """Time series of output ``name`` over ``snapshots`` (any available output)."""
        if name not in self.available:
            raise KeyError(f"{name!r} is not an output of the reference solvers; available: "
                           f"{', '.join(self.available)}")
        kind, index = self.available[name]
        return np.array([_value(s, kind, index) for s in snapshots])

    def all_names(self) -> list[str]:
        """Every output the reference solvers can write for this case."""
        return list(self.available)


def write_results(table: OutputTable, snapshots: Sequence[Snapshot], step_stats: Sequence,
                  directory: str | Path | None, write_mat: bool = True):
    """Record the snapshots (and per-interval statistics) with the orchestrator's Recorder;
    returns its ``Result`` (on disk too if ``directory`` is given)."""
    from railcosim_orchestrator.recording import Recorder

    recorder = Recorder(directory, write_mat=write_mat)
    recorder.start(table.names)
    try:
        for snapshot in snapshots:
            recorder.record(float(snapshot.time), table.row(snapshot))
        for stats in step_stats:
            recorder.record_step(stats)
    finally:
        recorder.close()
    return recorder.result()
