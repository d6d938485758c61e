"""Tests of the built track-ground FMU through fmpy (issue 4).

Every test runs the FMU built by ``railcosim build track_ground`` (session fixture
``track_fmu``) on the CI-sized track of the fixture ``ci_track`` (30 bays, probes at sleeper
15), whose modal models are reduced once per session into a temporary cache that the FMU
reads through its ``cache_directory`` parameter (or $RAILCOSIM_CACHE_DIR).
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse.linalg as sla
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from railcosim_fmus.track_ground.dynamics import MovingLoadTrack
from railcosim_fmus.track_ground.fmu_core import _Probes
from railcosim_fmus.track_ground.profile import SmoothProfile, read_profile_csv
from railcosim_fmus.track_ground.receptance import rail_load_vector

from railcosim.build.fmubuild import validate
from railcosim.irregularity import default_profile_path

N = 2  # contacts of the default FMU
SPEED = 200.0 / 3.6  # the paper's train speed, m/s
WHEEL_LOAD = 89.5e3  # about the X2000 static wheel load, N
WHEELBASE = 2.9  # m

CONTACT_OUTPUTS = [f"contact[{i}].{q}" for i in (1, 2)
                   for q in ("rail_z", "rail_vz", "rail_deflection", "irregularity")]
PROBES = [f"probe.{g}.{q}" for g in ("rail_at_sleeper", "sleeper", "ballast_bottom", "rail",
                                     "soil_surface") for q in ("z", "vz", "az")]
OUTPUTS = CONTACT_OUTPUTS + PROBES

FMU_LOG: list[tuple[int, str]] = []
"""(status, message) of every message the FMUs in this module logged."""


def _record(environment, instance, status, category, message) -> None:
    FMU_LOG.append((status, message.decode("utf-8", "replace")))


# Unproxied callbacks that live as long as the module (fmpy's logger proxy keeps one
# process-wide pointer; see tests/test_vehicle_fmu.py).
_LOGGER = fmi2CallbackLoggerTYPE(_record)
_ALLOCATE = fmi2CallbackAllocateMemoryTYPE(calloc)
_FREE = fmi2CallbackFreeMemoryTYPE(free)
CALLBACKS = fmi2CallbackFunctions(logger=_LOGGER, allocateMemory=_ALLOCATE, freeMemory=_FREE)
DISCARD, ERROR = 2, 3


def logged(status: int) -> str:
    """All messages of ``status`` logged since the last FMU_LOG.clear(), one per line."""
    return "\n".join(message for level, message in FMU_LOG if level == status)


class Track:
    """A running instance of the built FMU with name-based access (a test helper)."""

    def __init__(self, fmu: FMU2Slave, variables: dict) -> None:
        self.fmu = fmu
        self.variables = variables
        self.time = 0.0

    def vr(self, name: str) -> int:
        return self.variables[name].valueReference

    def set_parameters(self, **values) -> None:
        for name, value in values.items():
            kind = self.variables[name].type
            if kind == "Real":
                self.fmu.setReal([self.vr(name)], [float(value)])
            elif kind == "Integer":
                self.fmu.setInteger([self.vr(name)], [int(value)])
            else:
                self.fmu.setString([self.vr(name)], [str(value)])

    def set_inputs(self, x, force) -> None:
        names = [f"contact[{i + 1}].x" for i in range(N)]
        names += [f"contact[{i + 1}].force" for i in range(N)]
        self.fmu.setReal([self.vr(n) for n in names], [*x, *force])

    def get(self, *names: str) -> list[float]:
        return self.fmu.getReal([self.vr(n) for n in names])

    def step(self, x, force, h: float) -> None:
        """Set end-of-step inputs and advance by h from the FMU's time."""
        self.set_inputs(x, force)
        self.fmu.doStep(self.time, h)
        self.time += h


@contextmanager
def running_track(path: Path, parameters: dict, x=(9.0, 6.1), force=(0.0, 0.0),
                  name: str = "track"):
    """Instantiated track FMU in initialisation mode with parameters and inputs set."""
    description = read_model_description(str(path))
    unzipped = extract(str(path))
    fmu = FMU2Slave(guid=description.guid, unzipDirectory=unzipped,
                    modelIdentifier=description.coSimulation.modelIdentifier,
                    instanceName=name)
    variables = {v.name: v for v in description.modelVariables}
    fmu.instantiate(callbacks=CALLBACKS, loggingOn=True)
    track = Track(fmu, variables)
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        track.set_parameters(**parameters)
        track.set_inputs(x, force)
        yield track
    finally:
        try:
            fmu.terminate()
        except FMICallException as refused:  # not stepping (e.g. a failed initialisation)
            assert refused.status == ERROR
        fmu.freeInstance()
        shutil.rmtree(unzipped, ignore_errors=True)


def static_solution(system, positions, forces) -> np.ndarray:
    load = sum(f * rail_load_vector(system, x) for x, f in zip(positions, forces, strict=True))
    return sla.spsolve(system.K.tocsc(), load)


def bogie_inputs(k: int, h: float, lead: float = 7.0, speed: float = SPEED):
    """Two wheels at constant speed, end of step k (positions m, forces N)."""
    x1 = lead + speed * k * h
    return [x1, x1 - WHEELBASE], [WHEEL_LOAD, WHEEL_LOAD]


def varying_inputs(k: int):
    """Deterministic, varying inputs for step k (rollback tests)."""
    x1 = 8.0 + 0.0056 * k
    return ([x1, x1 - WHEELBASE],
            [WHEEL_LOAD * (1 + 0.1 * math.sin(0.7 * k)),
             WHEEL_LOAD * (1 + 0.1 * math.cos(1.3 * k))])


STEP_SIZES = [1e-4, 2.5e-4, 7e-5, 4e-4]  # variable communication steps


# ---------------------------------------------------------------------- build
def test_built_fmu_passes_fmpy_validate(track_fmu):
    assert validate(track_fmu) == []
    result = subprocess.run(
        [sys.executable, "-c", "from fmpy.cli import main; main()", "validate", str(track_fmu)],
        capture_output=True, text=True, check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "No problems found" in result.stdout


def test_model_description_declares_the_interface(track_fmu):
    description = read_model_description(str(track_fmu))
    cosim = description.coSimulation
    assert cosim.modelIdentifier == "railcosim_track"
    assert cosim.canGetAndSetFMUstate and cosim.canHandleVariableCommunicationStepSize
    variables = {v.name: v for v in description.modelVariables}
    expected = {"x": ("input", "m"), "force": ("input", "N"),
                "rail_z": ("output", "m"), "rail_vz": ("output", "m/s")}
    for i in (1, 2):
        for quantity, (causality, unit) in expected.items():
            variable = variables[f"contact[{i}].{quantity}"]
            assert (variable.causality, variable.unit) == (causality, unit)
    assert "contact[3].x" not in variables
    parameters = {v.name: v for v in description.modelVariables if v.causality == "parameter"}
    study = {"subsoil", "embankment_modulus", "subsoil_modulus", "pad_stiffness", "pad_damping",
             "ballast_modulus", "ballast_damping", "bays", "modal_cutoff", "soil_cutoff",
             "irregularity", "irregularity_offset", "irregularity_scale", "probe_sleeper",
             "probe_rail_x", "probe_soil_x"}
    assert study <= set(parameters)
    units = {"embankment_modulus": "Pa", "pad_stiffness": "N/m", "pad_damping": "N.s/m",
             "ballast_damping": "N.s/m", "soil_cutoff": "Hz", "probe_rail_x": "m"}
    for name, variable in parameters.items():
        assert variable.variability == "fixed" and variable.description, name
        if variable.type == "Real":
            assert variable.unit, name
    assert {name: parameters[name].unit for name in units} == units
    assert (parameters["subsoil"].type, parameters["subsoil"].start) == ("String", "stiff")
    assert (parameters["bays"].type, parameters["bays"].start) == ("Integer", "100")
    for name in PROBES + CONTACT_OUTPUTS:
        assert variables[name].unit and variables[name].description, name
    with zipfile.ZipFile(track_fmu) as archive:
        names = set(archive.namelist())
        packed_profile = archive.read("resources/irregularity_default.csv")
    packed = "resources/railcosim_fmus/track_ground"
    assert {f"{packed}/fmu_core.py", f"{packed}/modal.py", f"{packed}/profile.py",
            "resources/railcosim_track_fmu.py", "resources/railcosim_track.json"} <= names
    # railcosim_fmus stays a namespace package
    assert "resources/railcosim_fmus/__init__.py" not in names
    assert not any(n.startswith("resources/railcosim/") for n in names)  # no shadow package
    assert packed_profile == default_profile_path().read_bytes()


# ------------------------------------------------------------------ statics
@pytest.mark.slow  # slow: unreduced FE statics of the 30-bay models (8 s)
def test_initial_outputs_are_the_unreduced_static_deflection(track_fmu, ci_track):
    values, params, system, model = ci_track("stiff")
    x, force = (9.525, 6.625), (WHEEL_LOAD, 1.1 * WHEEL_LOAD)
    # at rest: initial_speed 0 (the default is the paper's 55.6 m/s, which moves the load)
    with running_track(track_fmu, {**values, "initial_speed": 0.0}, x=x, force=force) as track:
        during = track.get(*OUTPUTS)
        track.fmu.exitInitializationMode()
        after = dict(zip(OUTPUTS, track.get(*OUTPUTS), strict=True))
        mode_count = track.fmu.getInteger([track.vr("mode_count")])[0]
        length = track.get("track_length")[0]
    assert during == list(after.values())  # init-mode outputs are the initial state's
    assert (mode_count, length) == (model.n_modes, 19.5)
    u = static_solution(system, x, force)
    soil_x, soil = system.soil_surface()
    j = int(np.searchsorted(soil_x, 9.5)) - 1
    s = (9.5 - soil_x[j]) / (soil_x[j + 1] - soil_x[j])
    expected = {
        "contact[1].rail_z": rail_load_vector(system, x[0]) @ u,
        "contact[2].rail_z": rail_load_vector(system, x[1]) @ u,
        "probe.rail_at_sleeper.z": rail_load_vector(system, params.sleeper_position(15)) @ u,
        "probe.sleeper.z": system.sleepers()[14] @ u,
        "probe.ballast_bottom.z": system.ballast_bottom()[14] @ u,
        "probe.rail.z": rail_load_vector(system, 9.75) @ u,
        # the surface displacement is linear between the quads' nodes
        "probe.soil_surface.z": (1 - s) * (soil[j] @ u) + s * (soil[j + 1] @ u),
    }
    # exact statics (static correction): 1e-8 is round-off of the eigen-solve and the LU
    for name, value in expected.items():
        assert after[name] == pytest.approx(float(np.ravel(value)[0]), rel=1e-8), name
    assert after["contact[1].rail_z"] == after["contact[1].rail_deflection"]
    assert after["contact[1].irregularity"] == 0.0
    assert abs(after["probe.sleeper.vz"]) < 1e-12  # at rest


@pytest.mark.slow
def test_constant_force_moving_slowly_follows_the_unreduced_static_deflection(track_fmu,
                                                                              ci_track):
    """A 100 kN force moving at 2 m/s over the middle of the track (8-11 m, 4.6 bays) gives
    rail_z equal to the static deflection of the unreduced model at each position within 1 %.

    Steps of 1 ms (2 mm of travel, 1/80 of a rail element): the in-step update is exact for
    loads linear in time, and the load's shape-function weights are smooth over 2 mm. Inertia
    and damping at 2 m/s change the deflection by far less than 1 % (measured below 0.1 %).
    """
    values, params, system, model = ci_track("stiff")
    lu = sla.splu(system.K.tocsc())
    force = 100e3
    h, speed, start, stop = 1e-3, 2.0, 8.0, 11.0
    steps = round((stop - start) / (speed * h))
    with running_track(track_fmu, values, x=(start, 3.0), force=(force, 0.0)) as track:
        track.fmu.exitInitializationMode()
        errors, deflections = [], []
        for k in range(1, steps + 1):
            x = start + speed * k * h
            track.step([x, 3.0], [force, 0.0], h)
            if k % 25 == 0:
                z = track.get("contact[1].rail_z")[0]
                load = rail_load_vector(system, x)
                static = force * (load @ lu.solve(load))
                errors.append(abs(z / static - 1))
                deflections.append(static)
    assert len(errors) == 60
    assert max(errors) < 0.01
    # the positions cover sleepers and midspans: the static deflection itself varies
    assert (max(deflections) - min(deflections)) / max(deflections) > 0.01


@pytest.mark.slow
def test_step_size_independence_of_a_moving_bogie(track_fmu, ci_track):
    """Two 89.5 kN wheels at 200 km/h over sleeper 15: peaks of rail_z under the leading wheel
    and of the rail above sleeper 15 agree within 0.5 % between steps of 1e-4 s and 2.5e-5 s,
    so the in-step integration is not what limits the accuracy."""
    values, *_ = ci_track("stiff")
    duration = 0.08  # the leading wheel runs 7.0 -> 11.4 m
    peaks, histories = {}, {}
    for h in (1e-4, 2.5e-5):
        x0, f0 = bogie_inputs(0, h)
        with running_track(track_fmu, values, x=x0, force=f0, name=f"h{h}") as track:
            track.fmu.exitInitializationMode()
            history = []
            for k in range(1, round(duration / h) + 1):
                track.step(*bogie_inputs(k, h), h)
                history.append(track.get("contact[1].rail_z", "probe.rail_at_sleeper.z"))
        history = np.array(history)
        peaks[h] = history.max(axis=0)
        histories[h] = history[round(1e-4 / h) - 1::round(1e-4 / h)]  # at the common instants
    np.testing.assert_allclose(peaks[1e-4], peaks[2.5e-5], rtol=5e-3)
    difference = np.abs(histories[1e-4] - histories[2.5e-5]).max(axis=0)
    assert np.all(difference < 5e-3 * peaks[2.5e-5])


# ------------------------------------------------------------------ rollback
def test_rollback_is_bit_identical_after_three_restores(track_fmu, ci_track):
    values, *_ = ci_track("stiff")
    with running_track(track_fmu, values, *varying_inputs(0)) as track:
        track.fmu.exitInitializationMode()
        fmu = track.fmu

        def do(k: int, t: float) -> float:
            h = STEP_SIZES[k % len(STEP_SIZES)]
            track.set_inputs(*varying_inputs(k))
            fmu.doStep(t, h)
            return t + h

        t = do(1, 0.0)
        saved_outputs = track.get(*OUTPUTS)
        state = fmu.getFMUstate()
        do(3, do(2, t))
        reference = track.get(*OUTPUTS)
        assert reference != saved_outputs
        for _ in range(3):
            fmu.setFMUstate(state)
            assert track.get(*OUTPUTS) == saved_outputs
            do(3, do(2, t))
            assert track.get(*OUTPUTS) == reference  # bit for bit
        fmu.freeFMUstate(state)


def test_fmu_steps_equal_the_pure_model(track_fmu, ci_track):
    # One source of truth: the FMU runs MovingLoadTrack.step on the cached model, bit for bit.
    values, params, _, model = ci_track("stiff")
    # the FMU's probes (rail above sleeper 15, then probe_rail_x; sleeper, ballast, soil): the
    # same stacked rows give the same round-off
    probes = _Probes(params, model.probe_x.get("soil_surface"), values).request()
    assert np.allclose(probes["rail"], [params.sleeper_position(15), 9.75])
    track_model = MovingLoadTrack(model, probes=probes)
    x, force = varying_inputs(0)
    state = track_model.static_state(np.array(x), np.array(force))
    with running_track(track_fmu, values, x, force) as track:
        track.fmu.exitInitializationMode()
        for k in range(1, 9):
            h = STEP_SIZES[k % len(STEP_SIZES)]
            x, force = varying_inputs(k)
            track.step(x, force, h)
            state, out = track_model.step(state, np.array(x), np.array(force), h)
            assert track.get("contact[1].rail_z", "contact[2].rail_z", "contact[1].rail_vz",
                             "contact[2].rail_vz", "probe.rail.z", "probe.rail.vz") == [
                *out.rail_z, *out.rail_vz, out.probes["rail"]["z"][1], out.probes["rail"]["v"][1]]


@pytest.mark.slow  # two cold reductions (stiff and soft, 30 bays): ~55 s in a fresh CI clone
def test_two_track_fmus_stiff_and_soft_in_one_process(track_fmu, ci_track, track_cache_root,
                                                      monkeypatch):
    # The soft instance finds its cache through $RAILCOSIM_CACHE_DIR (cache_directory empty).
    monkeypatch.setenv("RAILCOSIM_CACHE_DIR", str(track_cache_root))
    stiff_values, _, stiff_system, _ = ci_track("stiff")
    soft_values, _, soft_system, _ = ci_track("soft")
    soft_values = {**soft_values, "cache_directory": ""}
    x0, f0 = bogie_inputs(0, 1e-4)
    with running_track(track_fmu, stiff_values, x0, f0, name="stiff") as stiff, \
            running_track(track_fmu, soft_values, x0, f0, name="soft") as soft:
        for track in (stiff, soft):
            track.fmu.exitInitializationMode()
        initial = {"stiff": stiff.get("contact[1].rail_z")[0],
                   "soft": soft.get("contact[1].rail_z")[0]}
        peaks = {"stiff": 0.0, "soft": 0.0}
        for k in range(1, 601):  # the leading wheel passes sleeper 15 (9.425 m)
            for name, track in (("stiff", stiff), ("soft", soft)):
                track.step(*bogie_inputs(k, 1e-4), 1e-4)
                peaks[name] = max(peaks[name], track.get("probe.rail_at_sleeper.z")[0])
    for name, system in (("stiff", stiff_system), ("soft", soft_system)):
        u = static_solution(system, x0, f0)
        assert initial[name] == pytest.approx(rail_load_vector(system, x0[0]) @ u, rel=1e-8)
    # the soft subsoil (E = 1.2e7 instead of 1.2e9 Pa) lets the rail deflect more, statically
    # (measured 2.4 times) and when the bogie passes sleeper 15 (measured 1.9 times)
    assert initial["soft"] > 2.0 * initial["stiff"]
    assert peaks["soft"] > 1.5 * peaks["stiff"]


# ------------------------------------------------------------------ irregularity
def test_irregularity_profile_gives_rail_z_and_rail_vz(track_fmu, ci_track, tmp_path):
    """Zero forces: the track does not move and rail_z is the (offset, scaled) profile under
    the wheel, rail_vz = v dz/dx (Eq. 21), for a sinusoid sampled every 0.05 m.

    Tolerances: the not-a-knot cubic spline of a sinusoid of wavelength 2.5 m sampled every
    0.05 m errs by ~(5/384) h^4 z'''' = 3e-6 of the amplitude in z and ~1e-4 in dz/dx
    (measured 6.5e-7 and 1.6e-5).
    """
    values, *_ = ci_track("stiff")
    amplitude, wavelength, offset, scale = 2e-3, 2.5, 5.0, 0.5
    distance = np.arange(0.0, 30.0 + 1e-9, 0.05)
    rows = "\n".join(f"{d:.3f},{amplitude * math.sin(2 * math.pi * d / wavelength):.12e}"
                     for d in distance)
    csv = tmp_path / "sine.csv"
    csv.write_text("distance_m,irregularity_m\n" + rows + "\n")
    wavenumber = 2 * math.pi / wavelength

    def expected(x: float, speed: float) -> tuple[float, float]:
        phase = wavenumber * (x + offset)
        return (scale * amplitude * math.sin(phase),
                speed * scale * amplitude * wavenumber * math.cos(phase))

    speed, h = 40.0, 1e-4
    parameters = {**values, "irregularity": str(csv), "irregularity_offset": offset,
                  "irregularity_scale": scale, "initial_speed": speed}
    with running_track(track_fmu, parameters, x=(6.0, 3.1)) as track:
        track.fmu.exitInitializationMode()
        rows = [(6.0, *track.get("contact[1].rail_z", "contact[1].rail_vz",
                                 "contact[1].rail_deflection"))]
        for k in range(1, 1001):
            x1 = 6.0 + speed * k * h
            track.step([x1, x1 - WHEELBASE], [0.0, 0.0], h)
            rows.append((x1, *track.get("contact[1].rail_z", "contact[1].rail_vz",
                                        "contact[1].rail_deflection")))
    z_error = max(abs(z - expected(x, speed)[0]) for x, z, _, _ in rows)
    vz_error = max(abs(vz - expected(x, speed)[1]) for x, _, vz, _ in rows)
    assert z_error < 1e-5 * scale * amplitude
    assert vz_error < 1e-4 * speed * scale * amplitude * wavenumber
    assert all(w == 0.0 for *_, w in rows)  # no force, no deflection: exactly zero


def test_default_irregularity_is_the_shipped_profile(track_fmu, ci_track):
    values, *_ = ci_track("stiff")
    profile = SmoothProfile(read_profile_csv(default_profile_path()))
    with running_track(track_fmu, {**values, "irregularity": "default",
                                   "irregularity_offset": 10.0}, x=(9.0, 6.1)) as track:
        track.fmu.exitInitializationMode()
        z = track.get("contact[1].irregularity", "contact[2].irregularity")
    assert z == [float(profile.irregularity(19.0)), float(profile.irregularity(16.1))]
    assert max(abs(v) for v in z) > 1e-4  # a real profile, not zeros


# ------------------------------------------------------------------ discard and errors
@pytest.mark.parametrize(
    ("spoil", "reason"),
    [
        (lambda tr: tr.set_inputs([10.0, 19.6], [WHEEL_LOAD] * 2),
         "contact[2].x = 19.6 m is outside the modelled track [0, 19.5] m"),
        (lambda tr: tr.set_inputs([10.0, -0.1], [WHEEL_LOAD] * 2),
         "contact[2].x = -0.1 m is outside the modelled track"),
        (lambda tr: tr.set_inputs([10.0, 7.1], [math.nan, WHEEL_LOAD]),
         "contact[1].force = nan N is not finite"),
        (lambda tr: tr.set_inputs([math.inf, 7.1], [WHEEL_LOAD] * 2),
         "contact[1].x = inf m is not finite"),
        (lambda tr: setattr(tr, "time", tr.time + 1.0), "but the FMU is at"),
    ],
    ids=["beyond_end", "before_start", "nan_force", "infinite_x", "wrong_time"],
)
def test_discard_reports_the_reason_and_leaves_the_fmu_usable(track_fmu, ci_track, spoil,
                                                              reason):
    values, *_ = ci_track("stiff")
    with running_track(track_fmu, values, *varying_inputs(0)) as track:
        track.fmu.exitInitializationMode()
        for k in range(1, 4):
            track.step(*varying_inputs(k), 1e-4)
        saved = track.fmu.getFMUstate()
        before = track.get(*OUTPUTS)
        time = track.time
        FMU_LOG.clear()
        spoil(track)
        with pytest.raises(FMICallException) as failure:
            track.fmu.doStep(track.time, 1e-4)
        assert failure.value.status == DISCARD
        assert reason in logged(DISCARD)
        assert track.get(*OUTPUTS) == before  # nothing moved
        # usable again: restore, repeat the step with good inputs; the result equals a path
        # that never failed
        track.fmu.setFMUstate(saved)
        track.time = time
        track.step(*varying_inputs(4), 1e-4)
        recovered = track.get(*OUTPUTS)
        track.fmu.freeFMUstate(saved)
    with running_track(track_fmu, values, *varying_inputs(0), name="clean") as clean:
        clean.fmu.exitInitializationMode()
        for k in range(1, 5):
            clean.step(*varying_inputs(k), 1e-4)
        assert clean.get(*OUTPUTS) == recovered


def test_contact_off_the_irregularity_profile_is_a_discard(track_fmu, ci_track):
    values, *_ = ci_track("stiff")
    # the default profile covers 0-80 m: with offset 70 m, a wheel beyond x = 10 m is off it
    with running_track(track_fmu, {**values, "irregularity": "default",
                                   "irregularity_offset": 70.0}, x=(9.99, 7.0)) as track:
        track.fmu.exitInitializationMode()
        FMU_LOG.clear()
        with pytest.raises(FMICallException) as failure:
            track.step([10.01, 7.1], [0.0, 0.0], 1e-4)
        assert failure.value.status == DISCARD
        assert "contact[1].x = 10.01 m is outside the irregularity profile" in logged(DISCARD)


def test_parameters_are_fixed_after_initialisation(track_fmu, ci_track):
    values, *_ = ci_track("stiff")
    with running_track(track_fmu, values, x=(9.0, 6.1), force=(WHEEL_LOAD,) * 2) as track:
        track.fmu.exitInitializationMode()
        before = track.get("contact[1].rail_z")
        FMU_LOG.clear()
        for name, value in (("pad_stiffness", 1e8), ("subsoil", "soft")):
            with pytest.raises(FMICallException) as refused:
                track.set_parameters(**{name: value})
            assert refused.value.status == ERROR
        assert "pad_stiffness is a fixed parameter" in logged(ERROR)
        assert "subsoil is a fixed parameter" in logged(ERROR)
        assert track.get("pad_stiffness") == [500e6]
        assert track.fmu.getString([track.vr("subsoil")]) == [b"stiff"]
        track.step([9.0, 6.1], [WHEEL_LOAD] * 2, 1e-4)  # still usable, same model
        # a load at rest stays at its static deflection (1e-9: round-off of the update)
        assert track.get("contact[1].rail_z")[0] == pytest.approx(before[0], rel=1e-9)


def test_invalid_parameters_make_every_step_discard_with_the_reason(track_fmu, ci_track):
    values, *_ = ci_track("stiff")
    with running_track(track_fmu, {**values, "probe_sleeper": 31}) as track:
        FMU_LOG.clear()
        with pytest.raises(FMICallException) as failed:
            track.fmu.exitInitializationMode()
        assert failed.value.status == ERROR
        assert "sleeper index = 31: must be an integer in 1..30" in logged(ERROR)
        with pytest.raises(FMICallException) as failure:
            track.fmu.doStep(0.0, 1e-4)
        assert failure.value.status == DISCARD
        assert "initialisation failed" in logged(DISCARD)


# ------------------------------------------------------------------ packed FMU alone
CLEAN_PROCESS = '''
import importlib.util, json, shutil, sys
sys.path.append(sys.argv[1])  # site-packages only: no railcosim, no source tree
assert importlib.util.find_spec("railcosim_fmus") is None
assert importlib.util.find_spec("railcosim") is None
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
md = read_model_description(sys.argv[2])
folder = extract(sys.argv[2])
fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                modelIdentifier=md.coSimulation.modelIdentifier, instanceName="alone")
vr = {v.name: v.valueReference for v in md.modelVariables}
fmu.instantiate()
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.setInteger([vr["bays"], vr["probe_sleeper"]], [30, 15])
fmu.setReal([vr["soil_cutoff"], vr["probe_rail_x"], vr["probe_soil_x"]], [100.0, 9.75, 9.5])
fmu.setString([vr["cache_directory"], vr["irregularity"]], [sys.argv[3], "default"])
fmu.setReal([vr["contact[1].x"], vr["contact[2].x"], vr["contact[1].force"],
             vr["contact[2].force"]], [9.0, 6.1, 89.5e3, 89.5e3])
fmu.exitInitializationMode()
out = [vr["contact[1].rail_z"], vr["contact[1].irregularity"], vr["contact[1].rail_deflection"]]
print(json.dumps({"rail": fmu.getReal(out),
                  "module": sys.modules["railcosim_fmus.track_ground.fmu_core"].__file__,
                  "folder": str(folder)}))
fmu.terminate()
fmu.freeInstance()
'''


def test_packed_fmu_runs_without_railcosim(track_fmu, ci_track, tmp_path):
    values, *_ = ci_track("stiff")  # reduces the model into the cache the FMU reads
    purelib = sysconfig.get_paths()["purelib"]
    result = subprocess.run(
        [sys.executable, "-S", "-c", CLEAN_PROCESS, purelib, str(track_fmu),
         values["cache_directory"]],
        capture_output=True, text=True, cwd=tmp_path, check=False, timeout=120,
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report["module"].startswith(report["folder"])  # the packed physics ran
    with running_track(track_fmu, {**values, "irregularity": "default"}, x=(9.0, 6.1),
                       force=(89.5e3, 89.5e3)) as track:
        track.fmu.exitInitializationMode()
        here = track.get("contact[1].rail_z", "contact[1].irregularity",
                         "contact[1].rail_deflection")
    assert report["rail"] == here  # same code, same cached model: identical numbers


def test_precomputed_cache_is_what_the_fmu_loads(track_fmu, tmp_path):
    from click.testing import CliRunner

    from railcosim.cli import main

    cache = tmp_path / "cache"
    command = ["track-cache", "--subsoil", "rigid", "--bays", "10", "--set",
               "pad_stiffness=3e8", "--cache-dir", str(cache)]
    first = CliRunner().invoke(main, command)
    assert first.exit_code == 0, first.output
    assert "(10 bays," in first.output and "reduced and stored in" in first.output
    (stored,) = cache.glob("*.npz")
    again = CliRunner().invoke(main, command)
    assert f"loaded from {stored}" in again.output
    bad = CliRunner().invoke(main, [*command[:-2], "--set", "probe_sleeper=3"])
    assert bad.exit_code != 0 and "not a parameter of the modal model" in bad.output
    parameters = {"subsoil": "rigid", "bays": 10, "pad_stiffness": 3e8, "probe_sleeper": 5,
                  "probe_rail_x": 3.0, "probe_soil_x": 3.0, "cache_directory": str(cache)}
    FMU_LOG.clear()
    with running_track(track_fmu, parameters, x=(4.0, 1.1)) as track:
        track.fmu.exitInitializationMode()
    assert f"loaded from {stored}" in "\n".join(message for _, message in FMU_LOG)
    assert list(cache.glob("*.npz")) == [stored]


def test_modal_settings_from_the_fmu_parameters():
    """The FMU's string soil_shifts (spaces or commas) and max_soil_modes reach
    ModalParameters; the defaults give exactly ModalParameters() (same cache key); bad values
    name the parameter."""
    from railcosim_fmus.track_ground.fmu_core import model_parameters
    from railcosim_fmus.track_ground.modal import ModalParameters
    from railcosim_fmus.track_ground.parameters import ParameterError

    assert model_parameters({})[1] == ModalParameters()
    modal = model_parameters({"soil_shifts": "1.2, 2 4", "max_soil_modes": 50})[1]
    assert modal.soil_shifts == (1.2, 2.0, 4.0) and modal.max_soil_modes == 50
    assert model_parameters({"soil_shifts": ""})[1].soil_shifts == ()
    with pytest.raises(ParameterError, match="soil_shifts = '1.1 x'"):
        model_parameters({"soil_shifts": "1.1 x"})
    with pytest.raises(ParameterError, match=r"modal.soil_shifts\[1\] = -1.0"):
        model_parameters({"soil_shifts": "1.1 -1"})
