"""The two FMUs' defaults form a working pair (issue 12 item 3), run in fmpy.

The libcosim run of the default pair is not written yet.

A host loads both FMUs, connects the contact interface by name and sets nothing; the one
exception is the track size (``bays = 30``, 19.5 m instead of the paper's 100 bays, to keep the
modal reduction short; wheel 1 starts at 9.0023 m and stays on the track for 0.19 s).
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from test_fmi_conformance import Instance

STATIC_WHEEL_LOAD = 18250.0 / 2 * 9.81  # N, P0/2 g of the default X2000 bogie
H = 1e-5  # Jacobi with a one-step delay is unstable at 1e-4 s here (libcosim: 5e-5 s)
STOP = 0.02


def _pairs(n: int = 2) -> list[tuple[str, str]]:
    """(output of one FMU, input of the other) by name: the contact interface."""
    pairs = []
    for i in range(1, n + 1):
        pairs += [(f"contact[{i}].x", f"contact[{i}].x"),
                  (f"contact[{i}].force", f"contact[{i}].force")]
    return pairs


@pytest.mark.slow
def test_default_pair_in_fmpy(vehicle_fmu: Path, track_fmu: Path, track_cache_root: Path,
                              monkeypatch: pytest.MonkeyPatch, capsys):
    """Jacobi coupling in fmpy (every input from the other FMU's output at t), nothing set but
    bays: every output finite, the first force the static wheel load, and no start transient:
    the force stays within 20 % of the static load (measured: 77.7 to 98.9 kN, the sleeper
    passing on stiff ground; a wheel dropped onto the deflected rail or a track started
    unloaded loses contact or doubles the load)."""
    monkeypatch.setenv("RAILCOSIM_CACHE_DIR", str(track_cache_root))
    vehicle, track = Instance(vehicle_fmu, "vehicle"), Instance(track_fmu, "track")
    for inst in (vehicle, track):
        inst.fmu.setupExperiment(startTime=0.0)
        inst.fmu.enterInitializationMode()
    track.fmu.setInteger([track.ref["bays"]], [30])
    for inst in (vehicle, track):
        inst.fmu.exitInitializationMode()
    to_track = _pairs()
    to_vehicle = [(f"contact[{i}].{q}", f"contact[{i}].{q}") for i in (1, 2)
                  for q in ("rail_z", "rail_vz")]
    forces = []
    t = 0.0
    for _ in range(round(STOP / H)):
        v_out = vehicle.fmu.getReal([vehicle.ref[a] for a, _ in to_track])
        t_out = track.fmu.getReal([track.ref[a] for a, _ in to_vehicle])
        assert all(math.isfinite(value) for value in (*v_out, *t_out))
        forces.append(v_out[1])
        track.fmu.setReal([track.ref[b] for _, b in to_track], v_out)
        vehicle.fmu.setReal([vehicle.ref[b] for _, b in to_vehicle], t_out)
        vehicle.fmu.doStep(t, H)
        track.fmu.doStep(t, H)
        t += H
    deviation = max(abs(f - STATIC_WHEEL_LOAD) for f in forces)
    with capsys.disabled():
        print(f"\ndefault pair in fmpy, Jacobi at {H:g} s to {STOP:g} s: first force "
              f"{forces[0]:.2f} N, largest deviation from the static load {deviation:.0f} N")
    assert forces[0] == pytest.approx(STATIC_WHEEL_LOAD, rel=1e-12)
    assert deviation < 0.20 * STATIC_WHEEL_LOAD
    for inst in (vehicle, track):
        inst.fmu.terminate()
        inst.free()


@pytest.mark.slow
def test_default_pair_in_libcosim(vehicle_fmu: Path, track_fmu: Path, track_cache_root: Path,
                                  monkeypatch: pytest.MonkeyPatch, capsys):
    """The same in libcosim (fixed step 1e-5 s, outputs at t to inputs): the contact interface
    connected by name, only bays set; every step completes and the force stays within 20 % of
    the static load (measured: 77.7 to 98.9 kN, the fmpy loop's figures: the same scheme)."""
    execution_module = pytest.importorskip("libcosimpy.CosimExecution")
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    monkeypatch.setenv("RAILCOSIM_CACHE_DIR", str(track_cache_root))
    log_output_level(CosimLogLevel.WARNING)
    execution = execution_module.CosimExecution.from_step_size(round(H * 1e9))
    index = {name: execution.add_local_slave(CosimLocalSlave(str(path), name))
             for name, path in (("vehicle", vehicle_fmu), ("track", track_fmu))}
    refs = {name: {v.name.decode(): v.reference for v in execution.slave_variables(i)}
            for name, i in index.items()}
    execution.integer_initial_value(index["track"], refs["track"]["bays"], 30)
    for i in (1, 2):
        for source, target, quantity in (("vehicle", "track", "x"),
                                         ("vehicle", "track", "force"),
                                         ("track", "vehicle", "rail_z"),
                                         ("track", "vehicle", "rail_vz")):
            name = f"contact[{i}].{quantity}"
            execution.connect_real_variables(index[source], refs[source][name],
                                             index[target], refs[target][name])
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    forces = []
    for _ in range(round(STOP / H)):
        assert execution.step(1)
        forces.append(observer.last_real_values(
            index["vehicle"], [refs["vehicle"]["contact[1].force"]])[0])
    deviation = max(abs(f - STATIC_WHEEL_LOAD) for f in forces)
    with capsys.disabled():
        print(f"\ndefault pair in libcosim at {H:g} s to {STOP:g} s: force {min(forces):.0f} "
              f"to {max(forces):.0f} N, largest deviation from the static load {deviation:.0f} N")
    assert all(math.isfinite(f) for f in forces)
    assert deviation < 0.20 * STATIC_WHEEL_LOAD
