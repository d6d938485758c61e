"""Each FMU alone in FMPy's ``simulate_fmu`` with an input table (issue 8, item 4).

``simulate_fmu`` is the one-call simulation of a third-party tool: it sets the start values,
initialises, and before every ``fmi2DoStep(t, h)`` sets the inputs to the table interpolated
at t, the START of the step, while the project FMUs read their inputs as END-of-step values.
Driven by a table this way, an FMU therefore sees its inputs one step (here 1 ms) late;
both tests below use slowly varying inputs, for which that lag is far below their tolerances
(a host that wants exact end-of-step inputs shifts the table one step earlier, see
docs/hosts.md).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.linalg as sla
from fmpy import simulate_fmu
from railcosim_fmus.track_ground.receptance import rail_load_vector
from railcosim_fmus.vehicle.parameters import x2000_parameters

pytestmark = pytest.mark.usefixtures("host_modal_cache")

STEP = 1e-3  # s, fmpy's output interval = the communication step for co-simulation FMUs


def table(columns: dict[str, np.ndarray]) -> np.ndarray:
    """FMPy's input format: a structured array with 'time' first."""
    dtype = [(name, np.float64) for name in columns]
    return np.array(list(zip(*columns.values(), strict=True)), dtype=dtype)


def test_track_fmu_under_a_constant_force_moving_along_the_track(track_fmu, ci_track):
    """89.5 kN moving at 1 m/s from 8.0 to 8.5 m (over sleeper 13 at 8.125 m and the next
    midspan at 8.45 m) on the CI track on a rigid base: the rail deflection under the load is the
    static deflection of the unreduced FE model at the position the FMU was given within
    0.1 % (measured 2.6e-5).

    Why 0.1 %: the modal model's static correction makes its statics equal the FE solution to
    round-off, and at 1 m/s inertia and damping change the deflection by much less (the track
    tests measure < 0.1 % at 2 m/s). The comparison uses the position at the previous
    communication point, which is what the table-driven FMU received: on this rigid base the
    static deflection varies by 14 % between sleeper and midspan, up to 0.15 % per mm of
    travel, so comparing with the table at the output time itself shows the one-step lag.
    """
    values, _, system, _ = ci_track("rigid")
    start_values = {k: v for k, v in values.items() if k != "cache_directory"}
    force, speed, start, stop = 89.5e3, 1.0, 8.0, 8.5
    duration = (stop - start) / speed
    time = np.linspace(0.0, duration, 11)
    inputs = table({"time": time, "contact[1].x": start + speed * time,
                    "contact[1].force": np.full_like(time, force),
                    "contact[2].x": np.full_like(time, 3.0),  # the other contact: unloaded
                    "contact[2].force": np.zeros_like(time)})
    result = simulate_fmu(str(track_fmu), start_values=start_values, input=inputs,
                          stop_time=duration, output_interval=STEP,
                          output=["contact[1].rail_deflection", "contact[1].rail_z"])
    assert len(result) == round(duration / STEP) + 1
    lu = sla.splu(system.K.tocsc())

    def static_deflection(x: float) -> float:
        load = rail_load_vector(system, x)
        return force * (load @ lu.solve(load))

    errors, lagless_errors, statics = [], [], []
    for row in result[::25]:
        given = start + speed * max(row["time"] - STEP, 0.0)  # what the FMU was given
        static = static_deflection(given)
        errors.append(abs(row["contact[1].rail_deflection"] / static - 1))
        lagless_errors.append(abs(row["contact[1].rail_deflection"]
                                  / static_deflection(start + speed * row["time"]) - 1))
        statics.append(static)
    assert len(errors) == 21
    assert max(errors) < 1e-3  # measured 2.6e-5
    # the lag is real: against the table's value at the output time itself the deviation is
    # that of 1 mm of travel, up to 0.15 % of the deflection where it changes fastest
    assert max(lagless_errors) > 5 * max(errors)
    # without irregularity the rail surface is the deflection
    assert np.array_equal(result["contact[1].rail_z"], result["contact[1].rail_deflection"])
    # the load passed sleepers and a midspan: the deflection itself varies along the way
    assert (max(statics) - min(statics)) / max(statics) > 0.1
    assert 3e-4 < min(statics) and max(statics) < 5e-4  # about 0.4 mm on a rigid base


@pytest.mark.slow
def test_vehicle_fmu_on_a_rigid_rail_that_is_raised_by_one_millimetre(vehicle_fmu):
    """Both wheels on a rigid rail (inputs rail_z, rail_vz from a table) that rises smoothly
    by 1 mm between 0.1 and 0.3 s: the wheel loads start at and return to the static load
    P0/2 g = 89 516 N (Table 1 axle load), and the bogie frame ends 1 mm higher.

    Tolerances: at t = 0 the FMU starts in exact static equilibrium (to round-off); the
    frame's bounce (3.9 Hz, damping ratio 0.26) excited by the ramp has decayed by t = 1.5 s
    to force errors of 0.08 N and a frame offset of 0.09 um (measured), so 1e-5 relative
    (0.9 N) on the forces and the Hertz compression, 0.1 % of the 1 mm lift on the frame.
    """
    vehicle = x2000_parameters()
    static_load = vehicle.static_wheel_load
    lift, ramp_start, ramp_time = -1e-3, 0.1, 0.2  # z is downward: raising is negative
    time = np.linspace(0.0, 1.5, 1501)
    phase = np.clip((time - ramp_start) / ramp_time, 0.0, 1.0)
    rail_z = lift * (1 - np.cos(np.pi * phase)) / 2
    rail_vz = np.where((phase > 0) & (phase < 1),
                       lift * np.pi / (2 * ramp_time) * np.sin(np.pi * phase), 0.0)
    inputs = table({"time": time, "contact[1].rail_z": rail_z, "contact[1].rail_vz": rail_vz,
                    "contact[2].rail_z": rail_z, "contact[2].rail_vz": rail_vz})
    result = simulate_fmu(str(vehicle_fmu), input=inputs, stop_time=1.5, output_interval=STEP,
                          output=["contact[1].force", "contact[2].force",
                                  "contact[1].compression", "frame.z"])
    assert len(result) == 1501
    first, last = result[0], result[-1]
    for name in ("contact[1].force", "contact[2].force"):
        assert first[name] == pytest.approx(static_load, rel=1e-12)
        assert last[name] == pytest.approx(static_load, rel=1e-5)
    # the ramp is felt: the rail's upward acceleration loads the wheels while it lasts
    assert result["contact[1].force"].max() > static_load * (1 + 1e-3)  # measured 0.44 %
    assert last["contact[1].compression"] == pytest.approx(vehicle.static_compression,
                                                           rel=1e-5)
    assert last["frame.z"] - first["frame.z"] == pytest.approx(lift, rel=1e-3)


def test_a_table_shifted_one_step_earlier_gives_end_of_step_inputs(track_fmu, ci_track):
    """The recipe of docs/hosts.md for table-driven hosts: put at table time t the
    value for t + h, and give the start value first at a repeated t0 (fmpy applies the value
    left of a discontinuity in initialisation and the right one from the first step). Then
    the FMU at time t carries the load at x(t): the deviation from the FE statics there is
    as small as above (< 1e-3, measured 3e-5), against 0.14 % one step late."""
    values, _, system, _ = ci_track("rigid")
    start_values = {k: v for k, v in values.items() if k != "cache_directory"}
    force, speed, start, duration = 89.5e3, 1.0, 8.0, 0.3
    time = np.linspace(0.0, duration, 31)
    table_time = np.concatenate([[0.0], time])
    positions = np.concatenate([[start], start + speed * (time + STEP)])
    inputs = table({"time": table_time, "contact[1].x": positions,
                    "contact[1].force": np.full_like(table_time, force),
                    "contact[2].x": np.full_like(table_time, 3.0),
                    "contact[2].force": np.zeros_like(table_time)})
    result = simulate_fmu(str(track_fmu), start_values=start_values, input=inputs,
                          stop_time=duration, output_interval=STEP,
                          output=["contact[1].rail_deflection"])
    lu = sla.splu(system.K.tocsc())

    def deviation(row, x: float) -> float:
        load = rail_load_vector(system, x)
        return abs(row["contact[1].rail_deflection"] / (force * (load @ lu.solve(load))) - 1)

    at_time = [deviation(row, start + speed * row["time"]) for row in result[::10]]
    one_step_late = [deviation(row, start + speed * max(row["time"] - STEP, 0.0))
                     for row in result[::10]]
    assert len(at_time) == 31
    assert max(at_time) < 1e-3
    assert max(one_step_late) > 5 * max(at_time)
