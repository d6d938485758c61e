"""The paper's study end to end on CI-sized cases (issue 7).

The session fixture ``ci_figures`` runs ``railcosim figures --size ci`` once: the built-in
cases ci-stiff-smooth, ci-stiff-irregular and ci-soft-irregular (30 bays of 0.65 m, probes at
sleeper 15, X2000 bogie at 200 km/h for 0.16 s) and Figs. 3-7. The tests read its files back
as a user would and check the physics of the summaries against independent estimates.
"""

from __future__ import annotations

import csv
import json
import struct
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from railcosim.study.simulate import load_run_output

# slow: the ci_figures fixture runs three CI-size paper runs
pytestmark = pytest.mark.slow

STATIC_WHEEL_LOAD = 18250.0 / 2 * 9.81  # N, Table 1: P0 = 18.25 t per axle, half per wheel
OUTPUT_TIMES = 1601  # 0 ... 0.16 s every 1e-4 s


def _run(folder: Path, name: str):
    return load_run_output(folder / "runs" / f"ci-{name}")


def _summary(folder: Path, name: str) -> dict:
    return json.loads((folder / "runs" / f"ci-{name}" / "summary.json").read_text())


# ------------------------------------------------------------------------------- physics
def test_mean_contact_force_equals_the_static_wheel_load_on_a_smooth_rail(ci_figures):
    """On a smooth rail the weight is carried by the contact forces on average; what is left
    is the change of the bogie's momentum over the window divided by its length (the sleeper
    passing makes the forces oscillate, not drift). 1 % as in the issue; measured 0.02-0.2 %."""
    summary = _summary(ci_figures, "stiff-smooth")
    assert summary["static_wheel_load_N"] == pytest.approx(STATIC_WHEEL_LOAD, rel=1e-12)
    for wheel in ("wheel_1", "wheel_2"):
        mean = summary["contact_force"][wheel]["mean_N"]
        assert abs(mean / STATIC_WHEEL_LOAD - 1.0) < 0.01, (wheel, mean)


def test_irregularities_add_dynamic_contact_forces(ci_figures):
    """The dynamic part of the force (its RMS about the mean) grows with the irregularity:
    on the smooth rail it is the sleeper-passing variation alone (85 Hz at 200 km/h, about
    5-6 kN RMS measured), with the 6 mm profile 12-14 kN. Asserted: above 10 % of the wheel
    load and at least 1.8 times the smooth rail's (measured 2.1 and 2.9)."""
    smooth = _summary(ci_figures, "stiff-smooth")["contact_force"]
    irregular = _summary(ci_figures, "stiff-irregular")["contact_force"]
    for wheel in ("wheel_1", "wheel_2"):
        rough = irregular[wheel]["dynamic_rms_N"]
        assert rough > 0.1 * STATIC_WHEEL_LOAD, (wheel, rough)
        assert rough > 1.8 * smooth[wheel]["dynamic_rms_N"], wheel


def test_force_from_the_irregularity_follows_the_unsprung_mass_riding_the_profile(ci_figures):
    """Independent estimate: a wheel that follows the rail profile z(x) at speed v is
    accelerated by v^2 z''(x), so the contact force changes by about -m_u v^2 z''(x) (m_u the
    unsprung mass; z positive downward). The co-simulated change is the irregular run minus
    the smooth run (which removes the sleeper passing). The estimate ignores the compliance
    of the contact, the track and the primary suspension, which amplify the short waves near
    the P2 resonance (about 50-100 Hz here, i.e. 0.5-1 m waves): hence a correlation above
    0.7 (measured 0.82 and 0.89) and an RMS ratio within 0.8-1.6 (measured 1.15 and 1.27)."""
    smooth, irregular = _run(ci_figures, "stiff-smooth"), _run(ci_figures, "stiff-irregular")
    problem = irregular.case.problem
    surface = problem.surface
    window = irregular.time >= 0.05  # the summary's window (start transient excluded)
    for wheel in (1, 2):
        names = irregular.variables
        change = irregular[names.force(wheel)] - smooth[names.force(wheel)]
        x = irregular[names.position(wheel)]
        curvature = surface.scale * surface.profile.curvature(x + surface.offset)
        estimate = -problem.vehicle.unsprung_mass * problem.speed**2 * curvature
        a, b = change[window], estimate[window]
        assert np.corrcoef(a, b)[0, 1] > 0.7, wheel
        ratio = np.sqrt(np.mean(a**2) / np.mean(b**2))
        assert 0.8 < ratio < 1.6, (wheel, ratio)


def test_soft_subsoil_gives_larger_rail_displacement_than_stiff(ci_figures):
    """Rail above sleeper 15, irregular rail: the soft bottom layer (1.2e7 Pa instead of
    1.2e9 Pa) makes the track softer; the static FE deflection under one wheel is 1.8 times
    the stiff one on the paper's track, and near the soil's critical speed the dynamic one
    more (measured 2.4 here). Asserted: 1.5 times."""
    stiff = _summary(ci_figures, "stiff-irregular")["peak_rail_displacement_m"]
    soft = _summary(ci_figures, "soft-irregular")["peak_rail_displacement_m"]
    assert stiff > 1e-4  # a real deflection, not noise
    assert soft > 1.5 * stiff, (soft, stiff)


def test_smooth_rail_displacement_is_the_moving_static_deflection_amplified(ci_figures):
    """Independent check with the unreduced FE statics: the static rail deflection above
    sleeper 15 under the two static wheel loads at their positions over time (influence line
    N(x_k) K^-1 N(x)^T by reciprocity, one sparse solve). At 200 km/h the moving load runs at
    about half the Rayleigh speed of the embankment (115 m/s), which amplifies the peak
    slightly; the sleeper-passing force variation adds a few per cent. Asserted: the
    co-simulated peak is 1.0-1.3 times the static one (measured 1.16)."""
    import scipy.sparse.linalg as sla
    from railcosim_fmus.track_ground import assemble
    from railcosim_fmus.track_ground.receptance import rail_load_vector

    run = _run(ci_figures, "stiff-smooth")
    problem = run.case.problem
    system = assemble(problem.track)
    x_k = problem.track.sleeper_position(problem.probes.sleeper)
    response = sla.spsolve(system.K.tocsc(), rail_load_vector(system, x_k))
    names = run.variables
    static = np.zeros_like(run.time)
    for wheel in (1, 2):
        for j, x in enumerate(run[names.position(wheel)]):
            static[j] += problem.vehicle.static_wheel_load * float(
                rail_load_vector(system, x) @ response)
    peak = run.summary.peak_rail_displacement
    assert 1.0 < peak / np.max(static) < 1.3, (peak, np.max(static))


# ------------------------------------------------------------------------------- figures
FIGURES = {
    "fig3_irregularity": ["track_position_m", "irregularity_m"],
    "fig4_contact_forces": ["time_s", "smooth_wheel_1_force_N", "irregular_wheel_1_force_N",
                            "smooth_wheel_2_force_N", "irregular_wheel_2_force_N"],
    "fig5_rail_displacement": ["time_s", "smooth_rail_displacement_m",
                               "irregular_rail_displacement_m"],
    "fig6_sleeper_acceleration": ["time_s", "smooth_sleeper_acceleration_m_s2",
                                  "irregular_sleeper_acceleration_m_s2"],
    "fig7_rail_displacement_stiff_soft": ["time_s", "stiff_rail_displacement_m",
                                          "soft_rail_displacement_m"],
}


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    return struct.unpack(">II", data[16:24])


def _columns(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    table = np.array(rows[1:], dtype=float)
    return {name: table[:, j] for j, name in enumerate(rows[0])}


@pytest.mark.parametrize("stem", FIGURES)
def test_figure_files_and_their_data_columns(ci_figures, stem):
    width, height = _png_size(ci_figures / f"{stem}.png")
    assert width == 825 and height >= 462  # 7.5 in wide at 110 dpi; Fig. 4 has two panels
    columns = _columns(ci_figures / f"{stem}.csv")
    assert list(columns) == FIGURES[stem]
    for name, values in columns.items():
        assert np.all(np.isfinite(values)), name
    if stem != "fig3_irregularity":
        assert columns["time_s"].size == OUTPUT_TIMES
        assert columns["time_s"][-1] == pytest.approx(0.16, abs=1e-12)


def test_figure_data_are_the_runs_series(ci_figures):
    """The CSV next to each PNG holds the runs' own series (10 significant digits)."""
    runs = {name: _run(ci_figures, name)
            for name in ("stiff-smooth", "stiff-irregular", "soft-irregular")}
    names = runs["stiff-smooth"].variables
    pairs = [
        ("fig4_contact_forces", "smooth_wheel_2_force_N", runs["stiff-smooth"], names.force(2)),
        ("fig4_contact_forces", "irregular_wheel_1_force_N", runs["stiff-irregular"],
         names.force(1)),
        ("fig5_rail_displacement", "irregular_rail_displacement_m", runs["stiff-irregular"],
         names.rail_displacement),
        ("fig6_sleeper_acceleration", "smooth_sleeper_acceleration_m_s2",
         runs["stiff-smooth"], names.sleeper_acceleration),
        ("fig7_rail_displacement_stiff_soft", "soft_rail_displacement_m",
         runs["soft-irregular"], names.rail_displacement),
    ]
    for stem, column, run, name in pairs:
        values = _columns(ci_figures / f"{stem}.csv")[column]
        np.testing.assert_allclose(values, run[name], rtol=1e-9, atol=1e-12 * np.max(
            np.abs(run[name])), err_msg=f"{stem}.{column}")
    # Fig. 3: the profile as the track FMU uses it, on the modelled track [0, 19.5] m
    profile = _columns(ci_figures / "fig3_irregularity.csv")
    surface = runs["stiff-irregular"].case.problem.surface
    x = profile["track_position_m"]
    assert x[0] == pytest.approx(0.0, abs=1e-9) and x[-1] == pytest.approx(19.5, abs=1e-9)
    np.testing.assert_allclose(profile["irregularity_m"], surface.z(x), rtol=1e-9, atol=1e-15)


def test_figures_command_writes_the_runs_and_their_summaries(ci_figures):
    summaries = json.loads((ci_figures / "summaries.json").read_text())
    assert sorted(summaries) == ["ci-soft-irregular", "ci-stiff-irregular", "ci-stiff-smooth"]
    for case, summary in summaries.items():
        folder = ci_figures / "runs" / case
        expected = {"case.toml", "results.csv", "steps.csv", "results.mat", "summary.json",
                    "contact_forces.png", "rail_displacement.png", "sleeper_acceleration.png"}
        if "irregular" in case:
            expected |= {"irregularity_used.csv", "irregularity_used.json", "irregularity.png"}
        assert expected <= {p.name for p in folder.iterdir()}, case
        assert summary == json.loads((folder / "summary.json").read_text())
        # the summary's peaks are those of the recorded series in the window
        run = load_run_output(folder)
        window = run.time >= 0.05 - 1e-12
        rail = run[run.variables.rail_displacement][window]
        assert summary["peak_rail_displacement_m"] == pytest.approx(np.max(rail), rel=1e-12)
        accel = run[run.variables.sleeper_acceleration][window]
        assert summary["peak_sleeper_acceleration_m_s2"] == pytest.approx(
            np.max(np.abs(accel)), rel=1e-12)
        assert summary["run"]["rejections"] == 0 and summary["run"]["steps"] == 1600


def test_run_command_on_a_case_file(ci_figures, paper_fmu_dir, track_cache_root, tmp_path,
                                    monkeypatch):
    """``railcosim run FILE`` on a short CI-sized case written over the paper defaults (same
    30-bay model as ci-stiff-smooth, so the modal model is in the session cache)."""
    from railcosim.cli import main

    monkeypatch.setenv("RAILCOSIM_CACHE_DIR", str(track_cache_root))
    case = tmp_path / "short.toml"
    case.write_text(
        "[simulation]\nstop_time = 0.02  # s\n"
        '[[fmu]]\nname = "track"\nparameters = { bays = 30, probe_sleeper = 15, '
        'probe_rail_x = 9.75, probe_soil_x = 9.425, irregularity = "none" }\n'
        '[[fmu]]\nname = "vehicle"\nparameters = { first_wheel_position = 9.425 }\n')
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["run", str(case), "-o", str(out), "--settle-time", "0",
                                       "--fmu-dir", str(paper_fmu_dir), "--no-progress"])
    assert result.exit_code == 0, f"{result.output}\n{result.exception!r}"
    assert "summary of 'short'" in result.output and f"results in {out}" in result.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["window_s"] == [0.0, 0.02] and summary["run"]["steps"] == 200
    # wheel 1 starts above sleeper 15 at rest: the rail there is at its static deflection
    # under both wheels at t = 0, which the track FMU computes exactly (static correction)
    run = load_run_output(out)
    z0 = run[run.variables.rail_displacement][0]
    assert 1e-4 < z0 <= summary["peak_rail_displacement_m"]
