"""The track FMU's choice of method (``solver.method``, fmus/track_ground/solver.py; issue 14).

* 'direct' in the FMU core is ``DirectTrack`` itself: the same outputs, probes and step
  compliance bit for bit as the stepper driven directly on the same assembled system;
* a coupled run (both project FMUs through the orchestrator) with 'direct' against the
  unreduced reference (railcosim/reference/unreduced.py): with the same trapezoidal rule and
  the same step h on the track, the difference is the co-simulation's (the vehicle FMU's RK4
  against the reference's Newmark, the master's coupling iterations); against 'modal' it is
  the modal reduction and its exponential integrator as well;
* snapshots restore bit-exactly; bad values are named with what is allowed; the modal cache
  key of the default method is the one before the method existed, and 'direct' writes no
  cache file.

Track of the core tests: the paper's stiff ground, 16 bays (1,218 dofs), probes at sleeper 8.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from railcosim_fmus.common.errors import ParameterError
from railcosim_fmus.track_ground import assemble
from railcosim_fmus.track_ground.cache import cache_key
from railcosim_fmus.track_ground.direct import DirectSettings, DirectTrack
from railcosim_fmus.track_ground.elements import linear_interpolation
from railcosim_fmus.track_ground.fmu_core import STUDY_PARAMETERS, TrackFmuCore
from railcosim_fmus.track_ground.fmu_parameters import (
    METHOD_FIELDS,
    method_parameters,
    model_parameters,
    parameter_problems,
)
from railcosim_fmus.track_ground.segments import SegmentSettings, reduce_segments

from railcosim.config.schema import flatten_parameters, track_entry, track_problems

H = 1e-4
SPEED = 55.5
VALUES = {"subsoil": "stiff", "bays": 16, "probe_sleeper": 8, "probe_rail_x": 5.0,
          "probe_soil_x": 4.9, "initial_speed": SPEED}
START = np.array([6.0, 3.1])


def _core(method: str = "direct", log=None, **values) -> TrackFmuCore:
    core = TrackFmuCore(2, log=log)
    for name, value in {**VALUES, "solver.method": method, **values}.items():
        core.set_parameter(name, value)
    for i in range(2):
        core.set_input("x", i, START[i])
    return core


def _forces(k: int) -> np.ndarray:
    """Contact forces of step k (N): the static load with a swing of a few kN."""
    return np.array([89.5e3 + 3e3 * np.sin(0.7 * k), 88.0e3 - 2e3 * np.cos(0.5 * k)])


def _step(core: TrackFmuCore, k: int) -> None:
    """Step k (1-based) of the test runs: contacts at START + SPEED k H."""
    x = START + SPEED * H * k
    for i, (xi, fi) in enumerate(zip(x, _forces(k), strict=True)):
        core.set_input("x", i, xi)
        core.set_input("force", i, fi)
    assert core.do_step((k - 1) * H, H) is None


def _outputs(core: TrackFmuCore) -> list[float]:
    out = core.current_outputs()
    return [*out.rail_z, *out.rail_vz, *(v for name in sorted(out.probes)
                                          for v in out.probes[name])]


@pytest.mark.parametrize("method, scheme", [("direct", "radau"), ("direct", "trapezoidal"),
                                            ("segments", "radau")])
def test_the_fmu_core_is_direct_track_itself(method, scheme):
    """The core's outputs, probes and step Jacobian equal those of a DirectTrack built here
    on the same system (assembled; for 'segments' then reduced with the default
    SegmentSettings) with the probe points of the FMU's parameters (the soil probe
    interpolated between the two surface nodes around probe_soil_x) and the scheme of
    ``direct.scheme``: bit for bit."""
    core = _core(method, **{"direct.scheme": scheme})
    assert core.exit_initialisation() is None
    params, _ = model_parameters({k: VALUES[k] for k in ("subsoil", "bays")})
    system = assemble(params)
    if method == "segments":
        full = system.n_dofs  # 1,218 on the 16 stiff bays
        system = reduce_segments(system, SegmentSettings())
        assert system.n_dofs < full
    soil_x, _ = system.soil_surface()
    nodes, weights = linear_interpolation(soil_x, VALUES["probe_soil_x"])
    k = VALUES["probe_sleeper"] - 1
    track = DirectTrack(system, {"sleeper": np.array([k]), "ballast_bottom": np.array([k]),
                                 "rail": np.array([params.sleeper_position(k + 1), 5.0]),
                                 "soil_surface": nodes}, DirectSettings(scheme=scheme))
    force = np.array([core.input_value("force", i) for i in range(2)])
    state = track.static_state(START, force, speed=SPEED)
    table = {spec.name: getter for spec, getter, _ in core.variables()}
    assert (table["mode_count"](), table["dof_count"]()) == (0, system.n_dofs)

    def expected(out) -> dict[str, float]:
        p = out.probes
        values = {"contact[1].rail_deflection": out.rail_z[0],
                  "contact[2].rail_deflection": out.rail_z[1],
                  "contact[1].rail_z": out.rail_z[0], "contact[2].rail_vz": out.rail_vz[1]}
        for q, s in (("z", "z"), ("vz", "v"), ("az", "a")):
            values[f"probe.sleeper.{q}"] = p["sleeper"][s][0]
            values[f"probe.ballast_bottom.{q}"] = p["ballast_bottom"][s][0]
            values[f"probe.rail_at_sleeper.{q}"] = p["rail"][s][0]
            values[f"probe.rail.{q}"] = p["rail"][s][1]
            values[f"probe.soil_surface.{q}"] = float(weights @ p["soil_surface"][s])
        return values

    def check(out) -> None:
        for name, value in expected(out).items():
            assert table[name]() == float(value), name

    check(track.outputs(state))
    for step in range(1, 6):
        _step(core, step)
        state, out = track.step(state, START + SPEED * H * step, _forces(step), H)
        check(out)
    d_z, d_vz = track.compliance(state.x, state.speed, H, H)
    np.testing.assert_array_equal(core.step_compliance()[0], d_z)
    np.testing.assert_array_equal(core.step_compliance()[1], d_vz)
    assert 1e-10 < d_z[0, 0] < 3e-10  # a stiff rail under the wheel: ~0.15-0.25 mm/MN


def test_snapshots_restore_the_direct_track_bit_exactly():
    """A state saved after two steps and restored twice gives the same three further steps
    bit for bit, and the same outputs as the run that never rolled back."""
    core = _core()
    assert core.exit_initialisation() is None
    for step in (1, 2):
        _step(core, step)
    saved, saved_outputs = core.snapshot(), _outputs(core)
    straight = []
    for step in (3, 4, 5):
        _step(core, step)
        straight.append(_outputs(core))
    for _ in range(2):
        core.restore(saved)
        assert _outputs(core) == saved_outputs
        replay = []
        for step in (3, 4, 5):
            _step(core, step)
            replay.append(_outputs(core))
        assert replay == straight


def test_direct_needs_no_modal_cache_and_logs_its_method(tmp_path):
    """'direct' writes nothing to the cache folder and says at initialisation which method
    ran and what it cost; 'modal' stores its model there and counts its complex modes in
    dof_count."""
    lines: list[str] = []
    core = _core(log=lines.append, cache_directory=str(tmp_path))
    assert core.exit_initialisation() is None
    assert list(tmp_path.iterdir()) == []
    assert len(lines) == 1 and lines[0].startswith("solver.method = direct: FE model of 16 "
                                                   "bays assembled (1218 dofs, no reduction)")
    assert " s CPU)" in lines[0] and "no modal cache" in lines[0]
    lines.clear()  # 'modal' on a rigid base (77 modes, reduced in 0.1 s) writes its file
    modal = _core("modal", log=lines.append, cache_directory=str(tmp_path), subsoil="rigid")
    assert modal.exit_initialisation() is None
    table = {spec.name: getter for spec, getter, _ in modal.variables()}
    (stored,) = tmp_path.glob("*.npz")
    assert lines[-1].startswith("solver.method = modal: modal track-ground model (16 bays, ")
    assert str(stored) in lines[-1]
    assert table["dof_count"]() == table["mode_count"]() == modal.setup().track.model.n_modes


def test_bad_method_values_are_named_with_what_is_allowed():
    """Without an FMU model (parameter_problems, the case validation) and in the core: the
    parameter, the value and the allowed values or range."""
    problems = dict(parameter_problems({"solver.method": "fast", "direct.dissipation": 2.0,
                                        "bays": 16}))
    assert "solver.method = 'fast': must be one of modal, direct, segments" in \
        problems["solver.method"]
    assert "direct.dissipation = 2.0: must be a number in [0, 1]" in \
        problems["direct.dissipation"]
    assert dict(parameter_problems({"direct.scheme": "euler"}))["direct.scheme"].startswith(
        "direct.scheme = 'euler': must be one of trapezoidal, radau")
    cases = track_problems({"solver.method": "Direct", "segments.segment_bays": 0})
    assert {tuple(names) for names, _ in cases} == {("solver.method",),
                                                    ("segments.segment_bays",)}
    with pytest.raises(ParameterError, match=r"solver.method = 'x': must be one of modal, "
                                             r"direct, segments"):
        method_parameters({"solver.method": "x"})
    core = _core("segment")
    reason = core.exit_initialisation()
    assert reason is not None and "solver.method = 'segment'" in reason and \
        "modal, direct, segments" in reason
    assert core.do_step(0.0, H) == reason


# Modal cache keys computed with the code of commit e723023, before solver.method existed
# (cache_key(*model_parameters(values))): the default method must hit the same cache files.
KEYS_BEFORE = [
    ({}, "5523d8e6e3989256f2daa676"),
    ({"subsoil": "stiff", "bays": 20}, "b05a8193a78a6df6e92360d0"),
    ({"subsoil": "soft", "bays": 300}, "21b83d472e461cdb44c7d7f8"),
    ({"subsoil": "rigid", "bays": 16, "pad.stiffness": 3e8}, "3704b1f577fc10f77b494cbd"),
]


@pytest.mark.parametrize("values, key", KEYS_BEFORE, ids=lambda v: str(v))
def test_the_modal_cache_key_is_the_one_before_the_method_existed(values, key):
    assert cache_key(*model_parameters(values)) == key
    # the method's own parameters do not enter the modal model
    assert cache_key(*model_parameters({**values, "solver.method": "modal",
                                        "direct.dissipation": 0.5,
                                        "segments.cutoff": 300.0})) == key


def test_the_method_parameters_are_fmu_parameters_and_case_entries():
    """solver.method and every direct.* / segments.* field is an FMU parameter with its
    default; a case entry that sets the method writes them all, one that does not is
    written as before (the stored cases/*.toml stay as they are)."""
    declared = {p.name: p for p in STUDY_PARAMETERS}
    assert declared["solver.method"].default == "modal"
    for spec in METHOD_FIELDS:
        assert declared[spec.name].default == spec.default and spec.doc and spec.source
    assert {s.name.split(".")[0] for s in METHOD_FIELDS} == {"solver", "direct", "segments"}
    run = {"probe_sleeper": (30, "[-] probe")}
    plain, _ = track_entry({"bays": 16}, run)
    assert not any(name in plain for name in declared if name.startswith("solver."))
    chosen, comments = track_entry({"bays": 16, "solver.method": "direct"}, run)
    assert chosen["solver.method"] == "direct" and "modal, direct, segments" in \
        comments["solver.method"]
    assert {s.name for s in METHOD_FIELDS} <= set(chosen)
    # a case may give them as nested tables too
    assert flatten_parameters({"solver": {"method": "segments"}, "segments": {
        "cutoff": 300.0}}) == {"solver.method": "segments", "segments.cutoff": 300.0}
    docs = (Path(__file__).resolve().parents[1] / "docs" / "track_fmu.md").read_text()
    for spec in METHOD_FIELDS:
        assert f"| `{spec.name}` |" in docs, spec.name


# -- the coupled run -----------------------------------------------------------------------
CASE = """\
[simulation]
stop_time = 0.04
[step]
max_step = 1.0e-4
[coupling]
interface = ["contact[*].*"]
[[coupling.tolerance]]
unit = "N"
atol = 1.0e-3
rtol = 1.0e-6
[[fmu]]
name = "vehicle"
path = "{vehicle}"
parameters = {{ speed = 55.55555555555556, first_wheel_position = 6.0023 }}
[[fmu]]
name = "track"
path = "{track}"
parameters = {{ subsoil = "stiff", bays = 20, probe_sleeper = 10, probe_rail_x = 6.5, \
probe_soil_x = 6.175, initial_speed = 55.55555555555556, irregularity = "default", \
cache_directory = "{cache}", "solver.method" = "{method}", \
"direct.scheme" = "trapezoidal" }}
[output]
variables = ["track.probe.rail_at_sleeper.z", "track.probe.sleeper.z", \
"track.probe.sleeper.az", "track.probe.soil_surface.z"]
mat = false
progress = false
"""


@pytest.fixture(scope="module")
def coupled_runs(tmp_path_factory, vehicle_fmu, track_fmu, track_cache_root):
    """The 20-bay stiff case with the default irregularity, 0.04 s at 0.1 ms: co-simulation
    with 'direct' (the trapezoidal rule, ``direct.scheme``, the reference's Newmark) and with
    'modal', and the unreduced reference with the same 0.1 ms step."""
    from railcosim_orchestrator.api import run_case
    from railcosim_orchestrator.case import load_case

    from railcosim.reference import load_reference_case, solve_unreduced
    from railcosim.reference.unreduced import UnreducedSettings

    folder = tmp_path_factory.mktemp("direct_coupled")
    runs = {}
    for method in ("direct", "modal"):
        path = Path(folder) / f"{method}.toml"
        path.write_text(CASE.format(vehicle=Path(vehicle_fmu).as_posix(),
                                    track=Path(track_fmu).as_posix(), method=method,
                                    cache=(track_cache_root / "modal").as_posix()))
        runs[method] = run_case(load_case(path), output_dir=path.with_suffix(""))
    runs["unreduced"] = solve_unreduced(load_reference_case(path), UnreducedSettings(step=H),
                                        write_mat=False)
    return runs


FORCES = ("vehicle.contact[1].force", "vehicle.contact[2].force")
DISPLACEMENTS = ("track.probe.rail_at_sleeper.z", "track.probe.sleeper.z",
                 "track.probe.soil_surface.z")


# slow: two co-simulations and a reference run (about 6 s CPU, one modal reduction of 20 bays)
@pytest.mark.slow
def test_a_direct_coupled_run_equals_the_unreduced_reference(coupled_runs):
    """Differences after a 10 ms lead-in, max |a - b| / max |b| over the common output times
    (measured, 20 bays): direct - unreduced: forces 2.5e-4 when the master keeps the 0.1 ms
    step, 0.6-1.8e-3 after one step it halved (a vehicle discard at 14.5 ms in one of the
    measured runs: two steps of 0.05 ms change the trajectory at that level), rail, sleeper
    and soil displacement 2-8e-5, sleeper acceleration 0.8-2.1e-2, peak and RMS forces within
    1.7e-3; modal - unreduced: forces 1.5-1.6e-2, displacements 1.9-8.4e-4, peak force
    -4.0e-3, mostly the reference's own Newmark error at 0.1 ms (its forces are 1.45e-2 off
    a 0.01 ms run, against which modal is within 3.8e-3). Asserted with margins of 2-3 over
    the worst measured, and that direct is at least 4 times closer to the reference than
    modal in the forces and the rail displacement (measured 9-60): the same
    discretisation."""
    from railcosim.reference.metrics import relative_differences, series_error, summary

    direct, modal, reference = (coupled_runs[m] for m in ("direct", "modal", "unreduced"))
    lead_in = 0.01
    for name in FORCES:
        error = series_error(direct, reference, name, lead_in)
        assert error <= 5e-3, (name, error)
        assert 4 * error <= series_error(modal, reference, name, lead_in) <= 0.05, name
    for name in DISPLACEMENTS:
        assert series_error(direct, reference, name, lead_in) <= 2e-4, name
        assert series_error(modal, reference, name, lead_in) <= 4e-3, name
    rail = DISPLACEMENTS[0]
    assert 4 * series_error(direct, reference, rail, lead_in) <= \
        series_error(modal, reference, rail, lead_in)
    assert series_error(direct, reference, "track.probe.sleeper.az", lead_in) <= 0.05
    differences = relative_differences(summary(direct, lead_in=lead_in),
                                       summary(reference, lead_in=lead_in))
    for name in ("peak_force", "rms_force[1]", "rms_force[2]", "peak_rail_displacement"):
        assert abs(differences[name]) <= 5e-3, (name, differences[name])
    modal_peak = relative_differences(summary(modal, lead_in=lead_in),
                                      summary(reference, lead_in=lead_in))["peak_force"]
    assert abs(modal_peak) <= 0.02


# -- the command line ----------------------------------------------------------------------
def test_railcosim_run_takes_the_method_from_the_case_file(tmp_path, paper_fmu_dir,
                                                           rigid16_case, track_cache_root,
                                                           monkeypatch):
    """``railcosim run FILE`` with ``"solver.method" = "direct"`` and ``"direct.scheme" =
    "trapezoidal"`` under the track's parameters (the 16-bay rigid-base case, 10 ms): it
    runs, the case as run keeps the method, and the rail above the probe sleeper starts at
    the static deflection of the
    unreduced FE model under the wheels' start forces (an independent sparse solve,
    reference/unreduced.py; relative 1e-12: the same K u = f by another factorisation).
    The contact forces follow the unreduced reference within 5e-3 of their peak (measured
    1.3-2.0e-4; up to 1.8e-3 where the master halves a step, see the coupled test below; the
    same case with 'modal': 1.7-2.0e-2; with the default scheme 'radau' about 1.3e-2, the
    reference's own Newmark error), so the run was the direct one with the trapezoidal rule
    (both case parameters reached the FMU)."""
    from click.testing import CliRunner
    from railcosim_fmus.track_ground.fmu_parameters import model_parameters as parameters

    from railcosim.cli import main
    from railcosim.reference import load_reference_case, solve_unreduced
    from railcosim.reference.metrics import series_error
    from railcosim.reference.unreduced import UnreducedSettings, static_rail_deflection
    from railcosim.study.simulate import load_run_output

    monkeypatch.setenv("RAILCOSIM_CACHE_DIR", str(track_cache_root))
    case = tmp_path / "direct16.toml"
    case.write_text(rigid16_case(0.01) + '"solver.method" = "direct"\n'
                    '"direct.scheme" = "trapezoidal"\n')
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["run", str(case), "-o", str(out), "--settle-time", "0",
                                       "--fmu-dir", str(paper_fmu_dir), "--no-progress"])
    assert result.exit_code == 0, f"{result.output}\n{result.exception!r}"
    run = load_run_output(out)
    assert run.case.track_method == "direct"
    assert run.summary.to_dict()["run"]["steps"] == 100
    x0 = [run.result[f"vehicle.contact[{i}].x"][0] for i in (1, 2)]
    f0 = [run.result[f"vehicle.contact[{i}].force"][0] for i in (1, 2)]
    params, _ = parameters({"subsoil": "rigid", "bays": 16})
    static = static_rail_deflection(assemble(params), np.array(x0), np.array(f0),
                                    np.array([params.sleeper_position(8)]))
    z0 = run[run.variables.rail_displacement][0]
    assert z0 == pytest.approx(static.rail[0], rel=1e-12) and z0 > 1e-5  # 4 m from wheel 1
    reference = solve_unreduced(load_reference_case(out / "case.toml"),
                                UnreducedSettings(step=H), write_mat=False)
    for i in (1, 2):
        name = f"vehicle.contact[{i}].force"
        assert series_error(run.result, reference, name) <= 5e-3, name


def test_track_cache_has_nothing_to_do_for_the_time_domain_methods(tmp_path):
    from click.testing import CliRunner

    from railcosim.cli import main

    for method in ("direct", "segments"):
        result = CliRunner().invoke(main, ["track-cache", "--bays", "1000", "--subsoil",
                                           "soft", "--set", f"solver.method={method}",
                                           "--cache-dir", str(tmp_path)])
        assert result.exit_code == 0, result.output
        assert f"solver.method = {method}:" in result.output and "nothing to cache" in \
            result.output
    assert list(tmp_path.iterdir()) == []
    bad = CliRunner().invoke(main, ["track-cache", "--set", "solver.method=fast",
                                    "--cache-dir", str(tmp_path)])
    assert bad.exit_code == 1 and "must be one of modal, direct, segments" in bad.output


def test_receptance_of_the_direct_and_segments_methods(tmp_path):
    """``--method direct`` writes the unreduced FE receptance (the same numbers as
    ``unreduced``); ``--method segments`` that of the soil-reduced system, which stays
    within 0.1 % of it to 600 Hz on 12 stiff bays (measured 9.7e-5 above the sleeper,
    1.5-1.7e-4 at midspan and for the transfer, with the default segments settings of
    h-segments 5321d1a; 4e-4 with its first defaults)."""
    from click.testing import CliRunner

    from railcosim.cli import main

    result = CliRunner().invoke(main, ["receptance", "--subsoil", "stiff", "--bays", "12",
                                       "--fmin", "10", "--fmax", "600", "--df", "20",
                                       "--method", "direct", "--method", "unreduced",
                                       "--method", "segments", "-o", str(tmp_path)])
    assert result.exit_code == 0, result.output

    def read(method: str) -> np.ndarray:
        data = np.loadtxt(tmp_path / f"stiff_point_sleeper6_{method}.csv", delimiter=",",
                          skiprows=2)
        return data[:, 1] + 1j * data[:, 2]

    direct = read("direct")
    np.testing.assert_array_equal(direct, read("unreduced"))
    # the segment reduction's receptance error: measured 0.97-1.7e-4 (docs/track_segments.md)
    assert np.max(np.abs(read("segments") - direct) / np.abs(direct)) < 1e-3
    assert len(list(tmp_path.iterdir())) == 9  # 3 point pairs x 3 methods


def test_the_long_builtin_case_is_a_direct_run_clear_of_the_track_ends(paper_fmu_dir):
    """long-stiff: 300 bays, 'direct'; the case loads (no model is built to read it, and the
    loader checks that the wheels stay on the irregularity profile), the wheels stay 50 m or
    more from either track end and pass the probe sleeper."""
    from railcosim.config import load_run_case

    case = load_run_case("long-stiff", fmu_dir=paper_fmu_dir)
    problem = case.problem
    assert case.track_method == "direct" and problem.track.mesh.bays == 300
    start = problem.wheel_positions(problem.start_time)
    end = problem.wheel_positions(problem.stop_time)
    length = problem.track.track_length
    assert min(start) >= 50.0 and max(end) <= length - 50.0
    x_probe = problem.track.sleeper_position(problem.probes.sleeper)
    assert max(start) < x_probe < min(end)


def test_time_domain_log_notes_a_soil_mesh_coarser_than_six_elements_per_wavelength():
    """The mesh's elements per shear wavelength, against the hand formula c_s / f / size with
    c_s = sqrt(E / (2 (1 + nu) rho)) and size the larger side of the layer's quads; the
    time-domain methods' log line names the under-resolved layers and the setting."""
    import math

    from railcosim_fmus.track_ground import MeshParameters, TrackParameters
    from railcosim_fmus.track_ground.solver import _mesh_note

    params = TrackParameters.paper("soft", mesh=MeshParameters(bays=4))
    counts = params.mesh.elements_per_wavelength(params.subsoil.layers, 0.65, 80.0)
    # embankment 8e7 Pa, 0.30, 2000 kg/m3; soft 1.2e7 Pa, 0.45, 1600 kg/m3; 0.5 m rows, 0.325 m
    expected = [math.sqrt(8e7 / (2 * 1.3 * 2000)) / 80.0 / 0.5,
                math.sqrt(1.2e7 / (2 * 1.45 * 1600)) / 80.0 / 0.5]
    assert counts == pytest.approx(expected, rel=1e-12)
    note = _mesh_note(params)
    assert "layer 0 (124 m/s: 3.1), layer 1 (51 m/s: 1.3)" in note
    assert "mesh.soil_elements_per_wavelength = 6" in note
    fine = TrackParameters.paper("soft", mesh=MeshParameters(bays=4,
                                                             soil_elements_per_wavelength=6))
    assert min(fine.mesh.elements_per_wavelength(fine.subsoil.layers, 0.65, 80.0)) >= 6.0
    assert _mesh_note(fine) == "" and _mesh_note(TrackParameters.paper("rigid")) == ""
