"""The vehicle and track FMUs coupled in libcosim, from the files the project writes (issue 8).

libcosim (PyPI libcosimpy, the Open Simulation Platform's co-simulation engine) loads the
OspSystemStructure.xml written by :func:`railcosim_orchestrator.ssp.write_osp` for the host
case (tests/conftest.py: the bogie at 200 km/h on the 30-bay CI track on a rigid base, 0.05 s)
and runs its fixed-step algorithm. That algorithm is non-iterative: in every step all FMUs
run in parallel on the outputs the others had at the start of the step. The project FMUs take
their inputs as end-of-step values, so each side sees the other one step late and the loop
through the contact is delayed by about two steps. The lightly damped wheel-rail mode (P1,
about 1 kHz, damping ratio 2.6 % with this track) then loses damping as the step grows and
turns unstable above about 2.5e-5 s (:func:`p1_mode`, measured: stable at 2.5e-5, growing
at 3e-5, diverging at 4e-5 and 5e-5 s). The test step is 1e-5 s (P1 keeps 60 % of its
damping). The project's master iterates every step to convergence, so nothing is delayed and
it runs the same case at 1e-4 s.

Figures are printed (``pytest -s`` not needed: they bypass the capture).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from libcosimpy.CosimExecution import CosimExecution  # libcosimpy: a test extra (pyproject)
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from railcosim_fmus.vehicle.parameters import x2000_parameters
from railcosim_orchestrator.api import run_case
from railcosim_orchestrator.case import load_case
from railcosim_orchestrator.ssp import describe_case, write_osp, write_ssp

# slow: libcosim runs at 1e-5 s
pytestmark = [pytest.mark.usefixtures("host_modal_cache"), pytest.mark.slow]

FIXED_STEP = 1e-5
"""libcosim step of the comparison, s."""
UNSTABLE_STEP = 5e-5
"""A step at which the delayed P1 mode has negative damping, s."""
FORCES = ("contact[1].force", "contact[2].force")


def run_libcosim(execution: CosimExecution, stop_time: float, step: float,
                 slave: str = "vehicle", variables: tuple[str, ...] = FORCES
                 ) -> tuple[np.ndarray, np.ndarray, bool]:
    """Step ``execution`` to ``stop_time``; times (s), values after each step (one row per
    step, one column per variable of ``slave``) and whether every step succeeded."""
    index = {info.name.decode(): info.index for info in execution.slave_infos()}[slave]
    references = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    steps = round(stop_time / step)
    values = np.full((steps, len(variables)), np.nan)
    completed = True
    for k in range(steps):
        if not execution.step(1):  # an fmi2Discard ends libcosim's run
            completed = False
            break
        values[k] = observer.last_real_values(index, [references[v] for v in variables])
    # libcosim counts time in integer nanoseconds
    assert execution.status().current_time == round((k + completed) * step * 1e9)
    return step * np.arange(1, steps + 1), values, completed


@pytest.fixture(scope="module")
def host_system(host_case):
    return describe_case(load_case(host_case), name="host_case")


@pytest.fixture(scope="module")
def quiet_libcosim():
    log_output_level(CosimLogLevel.WARNING)


@pytest.fixture(scope="module")
def master_forces(host_case) -> tuple[np.ndarray, np.ndarray]:
    """The project master on the host case (iterative Gauss-Seidel, IQN-ILS, 1e-4 s)."""
    result = run_case(load_case(host_case), progress=False)
    assert result.rejections == 0
    return result.time, np.column_stack([result[f"vehicle.{name}"] for name in FORCES])


@pytest.fixture(scope="module")
def libcosim_forces(host_system, tmp_path_factory, quiet_libcosim):
    """libcosim's fixed-step run of the OSP file written for the host case."""
    config = write_osp(host_system, tmp_path_factory.mktemp("osp"), base_step=FIXED_STEP)
    execution = CosimExecution.from_osp_config_file(str(config))
    times, forces, completed = run_libcosim(execution, host_system.case.stop_time, FIXED_STEP)
    assert completed
    return times, forces


def test_libcosim_matches_the_master_on_the_same_case(master_forces, libcosim_forces, capsys):
    """Mean force within 1 %, RMS of the dynamic part (force minus its mean) within 5 %, at
    the master's output times (0.1 ms to 50 ms).

    Why these are met with room to spare: the mean is the static wheel load (89.5 kN) plus a
    mean dynamic part that both runs resolve; the dynamic part (sleeper passing at 85 Hz and
    the start from statics, RMS about 5.9 kN) is resolved by both, libcosim with a phase lag
    of about one step from the exchange delay. The pointwise difference is that lag: first
    order in the step (measured 14 %, 5.4 % and 2.6 % of the dynamic RMS at 2e-5, 1e-5 and
    5e-6 s), asserted below 10 % here.
    """
    time, master = master_forces
    lib_time, lib = libcosim_forces
    # libcosim's outputs at the master's output times (both are multiples of 1e-5 s)
    index = np.rint(time[1:] / FIXED_STEP).astype(int) - 1
    assert np.allclose(lib_time[index], time[1:], rtol=0, atol=1e-12)
    master, lib = master[1:], lib[index]
    mean_error = lib.mean(axis=0) / master.mean(axis=0) - 1
    master_dynamic = master - master.mean(axis=0)
    lib_dynamic = lib - lib.mean(axis=0)
    master_rms = np.sqrt(np.mean(master_dynamic ** 2, axis=0))
    rms_error = np.sqrt(np.mean(lib_dynamic ** 2, axis=0)) / master_rms - 1
    pointwise = np.sqrt(np.mean((lib - master) ** 2, axis=0)) / master_rms
    with capsys.disabled():
        print(f"\nlibcosim fixed step {FIXED_STEP:g} s vs project master 1e-4 s, "
              f"{len(time) - 1} output times to {time[-1]:g} s:")
        lib_rms = np.sqrt(np.mean(lib_dynamic ** 2, axis=0))
        for k, name in enumerate(FORCES):
            print(f"  {name}: mean {lib.mean(axis=0)[k]:.1f} vs {master.mean(axis=0)[k]:.1f} N "
                  f"({mean_error[k]:+.2e}); dynamic RMS {lib_rms[k]:.1f} vs "
                  f"{master_rms[k]:.1f} N ({rms_error[k]:+.2%}); pointwise RMS difference "
                  f"{pointwise[k]:.1%} of the dynamic RMS")
    assert np.all(np.abs(mean_error) < 0.01)
    assert np.all(np.abs(rms_error) < 0.05)
    assert np.all(pointwise < 0.10)
    # the comparison is not empty: there is a dynamic part of several kN to compare
    assert np.all(master_rms > 3e3)


def p1_mode(track_model, contact_x: float, delay: float) -> complex:
    """Root s (1/s) of the wheel-rail (P1) mode with the contact loop delayed by ``delay`` s.

    Linear model at the static wheel load: the wheel (unsprung mass m, free at ~1 kHz, where
    the primary suspension adds 0.004 % to its impedance) on the linearised Hertz spring k on
    the rail with the track model's receptance alpha(s) (complex modes plus residual
    flexibility). The contact force F = k (z_wheel - z_rail) with z_wheel = -F / (m s^2) and
    the rail deflection seen by the wheel, alpha(s) F, delayed: the characteristic equation
    1 + k / (m s^2) + k alpha(s) exp(-s delay) = 0, solved by Newton from the peak of the
    undelayed dynamic contact stiffness and followed as the delay grows.
    """
    vehicle = x2000_parameters()
    k, m = vehicle.linearised_contact_stiffness, vehicle.unsprung_mass
    point = track_model.rail_point(contact_x)
    row = track_model.rail_row(point)
    eigenvalues, pair = track_model.eigenvalues, track_model.weight > 1.5
    residual = track_model.residual_between(point, point)

    def receptance(s: complex) -> complex:
        modal = row * row / (s - eigenvalues)
        conjugate = np.where(pair, np.conj(row) ** 2 / (s - np.conj(eigenvalues)), 0.0)
        return complex((modal + conjugate).sum() + residual)

    def characteristic(s: complex, tau: float) -> complex:
        return 1 + k / (m * s * s) + k * receptance(s) * np.exp(-s * tau)

    frequencies = np.arange(300.0, 3000.0, 1.0)
    stiffness = [abs(1 / characteristic(2j * math.pi * f, 0.0)) for f in frequencies]
    s = complex(-50.0, 2 * math.pi * frequencies[int(np.argmax(stiffness))])
    # follow the P1 root from no delay to the delay asked for (the delay term has infinitely
    # many roots; continuation in small delay increments stays on this one)
    for tau in np.linspace(0.0, delay, 1 + math.ceil(delay / 2e-6)):
        for _ in range(30):
            ds = 1e-6 * abs(s)
            f = characteristic(s, tau)
            s -= f / ((characteristic(s + ds, tau) - f) / ds)
    assert abs(characteristic(s, delay)) < 1e-9
    return s


def test_the_step_limit_is_the_delayed_wheel_rail_mode(ci_track, host_system,
                                                       tmp_path_factory, quiet_libcosim,
                                                       capsys):
    """Theory: P1 at about 1 kHz, damping ratio 2.6 % without delay; with the loop delayed
    by two steps (each FMU sees the other's output one step late) it keeps positive damping
    at 1e-5 s and has negative damping at 5e-5 s, with the boundary between 2e-5 and 3e-5 s.
    Measurement: libcosim at 5e-5 s diverges (the test run at 1e-5 s is stable, see above):
    the force grows past 3x the static load or the vehicle discards the step (Hertz
    compression above 1 mm)."""
    _, _, _, model = ci_track("rigid")
    contact_x = host_system.component("vehicle").start_values["first_wheel_position"]

    def damping(step: float) -> tuple[float, float]:
        s = p1_mode(model, contact_x, 2 * step)
        return s.imag / (2 * math.pi), -s.real / abs(s)

    frequency, undelayed = damping(0.0)
    assert 900 < frequency < 1200 and 0.02 < undelayed < 0.04
    assert damping(FIXED_STEP)[1] > 0.5 * undelayed
    assert damping(2e-5)[1] > 0 > damping(3e-5)[1]
    assert damping(UNSTABLE_STEP)[1] < -0.02

    config = write_osp(host_system, tmp_path_factory.mktemp("osp_unstable"),
                       base_step=UNSTABLE_STEP)
    execution = CosimExecution.from_osp_config_file(str(config))
    times, forces, completed = run_libcosim(execution, host_system.case.stop_time,
                                            UNSTABLE_STEP)
    static = x2000_parameters().static_wheel_load
    reached = np.nanmax(forces)
    with capsys.disabled():
        print(f"\nP1 mode {frequency:.0f} Hz, damping ratio {undelayed:.2%} undelayed, "
              f"{damping(FIXED_STEP)[1]:.2%} at {FIXED_STEP:g} s, "
              f"{damping(UNSTABLE_STEP)[1]:.2%} at {UNSTABLE_STEP:g} s; libcosim at "
              f"{UNSTABLE_STEP:g} s: peak force {reached / static:.1f}x static, "
              f"{'completed' if completed else 'stopped by a discard'} after "
              f"{np.count_nonzero(~np.isnan(forces[:, 0]))} steps")
    assert not completed or reached > 3 * static


def test_libcosim_runs_the_ssp_archive_like_the_osp_file(host_system, tmp_path_factory,
                                                         quiet_libcosim):
    """libcosim's own SSP loader reads the archive written with the OSP algorithm annotation
    (step, parameter bindings, connections): its first 2 ms equal the OSP run bit for bit."""
    folder = tmp_path_factory.mktemp("ssp_libcosim")
    ssp = write_ssp(host_system, folder / "host_case.ssp", fixed_step=FIXED_STEP)
    osp = write_osp(host_system, folder / "osp", base_step=FIXED_STEP)
    _, from_ssp, ok_ssp = run_libcosim(CosimExecution.from_ssp_file(str(ssp)), 2e-3,
                                       FIXED_STEP)
    _, from_osp, ok_osp = run_libcosim(CosimExecution.from_osp_config_file(str(osp)), 2e-3,
                                       FIXED_STEP)
    assert ok_ssp and ok_osp
    assert np.array_equal(from_ssp, from_osp)
    # the parameters reached the FMUs: the wheels moved at 200 km/h from 8 m
    _, x, _ = run_libcosim(CosimExecution.from_ssp_file(str(ssp)), 1e-4, FIXED_STEP,
                           variables=("contact[1].x", "speed"))
    assert x[-1, 0] == pytest.approx(8.0 + 200 / 3.6 * 1e-4, rel=1e-12)
    assert x[-1, 1] == pytest.approx(200 / 3.6, rel=1e-15)
