"""Shared pytest fixtures (each area adds its own below)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from shared_runs import file_lock, shared_folder

# The monolithic reference runs its numpy path in the tests (subprocesses inherit it): the
# compiled kernel's cold compilation takes 20-75 s, paid once by the tests that check the
# compiled run against the numpy one (tests/test_reference_compiled.py, marked slow)
os.environ.setdefault("RAILCOSIM_REFERENCE_KERNEL", "numpy")


@pytest.fixture(scope="session")
def vehicle_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The vehicle FMU built once per test session with the project's build function."""
    from railcosim.build.fmubuild import build_project_fmu

    return build_project_fmu("vehicle", tmp_path_factory.mktemp("vehicle_fmu"))


@pytest.fixture(scope="session")
def car_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The car FMU (X2000 power car, contact[1..4]) built once per test session."""
    from railcosim.build.fmubuild import build_project_fmu

    return build_project_fmu("car", tmp_path_factory.mktemp("car_fmu"))


@pytest.fixture(scope="session")
def oscillator_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The two-mass oscillator benchmark FMUs (orchestrator tests), {instance name: path}."""
    from railcosim.build.fmubuild import build_fmu

    scripts = Path(__file__).parent / "fmus_oscillator"
    out = tmp_path_factory.mktemp("oscillator_fmus")
    return {
        "mass1": build_fmu(scripts / "osc_mass_wall.py", out),
        "mass2": build_fmu(scripts / "osc_coupled_mass.py", out),
    }


# -- swap test (issue 5, item 5): a C vehicle FMU and single-contact project FMUs ----------
@pytest.fixture(scope="session")
def c_vehicle_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The single-wheelset vehicle FMU written in C (tests/c_vehicle_fmu), compiled once."""
    from c_vehicle_fmu.build import build_c_vehicle_fmu

    return build_c_vehicle_fmu(tmp_path_factory.mktemp("c_vehicle_fmu"))


@pytest.fixture(scope="session")
def single_contact_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The project's track FMU with one contact and vehicle FMU with one wheel, built once.

    Same scripts and packages as ``railcosim build``; only the build-time count in the
    resource file differs. {"track": path, "vehicle": path}.
    """
    import json

    from railcosim.build.fmubuild import PROJECT_FMUS, build_fmu

    paths = {}
    for key, name, config in (("track", "track_ground", {"contact_count": 1}),
                              ("vehicle", "vehicle", {"wheelset_count": 1})):
        spec = PROJECT_FMUS[name]
        files = dict(spec.resource_files)
        (config_file,) = [f for f in files if f.endswith(".json")]
        files[config_file] = json.dumps(config)
        paths[key] = build_fmu(spec.script_path(), tmp_path_factory.mktemp(f"{key}_1"),
                               packages=spec.packages, resource_files=files)
    return paths


@pytest.fixture(scope="session")
def swap_cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Modal cache folder of the swap tests' track (the track FMU's cache_directory), shared
    by the xdist workers (``shared_folder``)."""
    return shared_folder(tmp_path_factory, "swap_modal_cache")


# -- track-ground FMU (issue 4) --------------------------------------------------------------
@pytest.fixture(scope="session")
def track_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The track-ground FMU built once per test session with the project's build function."""
    from railcosim.build.fmubuild import build_project_fmu

    return build_project_fmu("track_ground", tmp_path_factory.mktemp("track_fmu"))


@pytest.fixture(scope="session")
def track_cache_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """RAILCOSIM_CACHE_DIR of the track tests: the modal models are reduced once per run
    into ``<root>/modal`` (the FMU parameter cache_directory of the tests points there too).
    The folder is shared by the xdist workers (``shared_folder``): a model one worker reduced
    is loaded by the other (``ci_track`` locks each model while it is reduced)."""
    root = shared_folder(tmp_path_factory, "track_cache")
    (root / "modal").mkdir(exist_ok=True)
    return root


@pytest.fixture(scope="session")
def ci_track(track_cache_root: Path):
    """The CI-sized tracks of the track tests: ``get(subsoil)`` -> (FMU parameter values,
    TrackParameters, assembled TrackSystem, ModalModel), each reduced once per session.

    30 bays (19.5 m; the paper has 100) with probes at sleeper 15 in the middle, default modal
    settings (soil cut-off 100 Hz with the shifted soil vectors: receptance within 0.94 % of
    the unreduced one up to 1 kHz; see test_track_modal). The cache is shared by the xdist
    workers; each model is reduced under a file lock, so that the second worker waits for the
    first one's model and loads it.
    """
    from railcosim_fmus.track_ground import assemble
    from railcosim_fmus.track_ground.cache import cache_key
    from railcosim_fmus.track_ground.fmu_core import load_modal_model, model_parameters

    cache = track_cache_root / "modal"
    memo: dict = {}

    def get(subsoil: str = "stiff"):
        if subsoil not in memo:
            values = {"subsoil": subsoil, "bays": 30, "probe_sleeper": 15, "probe_rail_x": 9.75,
                      "probe_soil_x": 9.5, "cache_directory": str(cache)}
            params, modal = model_parameters(
                {k: v for k, v in values.items() if not k.startswith(("probe", "cache"))})
            with file_lock(cache / f"{cache_key(params, modal)}.lock"):
                model = load_modal_model(params, modal, cache)
            memo[subsoil] = (values, params, assemble(params), model)
        return memo[subsoil]

    return get


# -- third-party FMI hosts (issue 8) ---------------------------------------------------------
HOST_CASE = """\
# The bogie at 200 km/h on the 30-bay CI track on a rigid base (the ci_track "rigid" model),
# flat rail: the force varies with the sleeper passing (85 Hz) and the start from statics.
[simulation]
stop_time = 0.05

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
parameters = {{ speed = 55.55555555555556, first_wheel_position = 8.0 }}

[[fmu]]
name = "track"
path = "{track}"
parameters = {{ subsoil = "rigid", bays = 30, probe_sleeper = 15, probe_rail_x = 9.75, \
probe_soil_x = 9.5, initial_speed = 55.55555555555556 }}

[output]
variables = ["vehicle.contact[1].compression"]
"""


@pytest.fixture(scope="session")
def host_case(tmp_path_factory: pytest.TempPathFactory, vehicle_fmu: Path, track_fmu: Path
              ) -> Path:
    """TOML case of the third-party host tests (HOST_CASE with the session's two FMUs).

    The track finds its modal model through $RAILCOSIM_CACHE_DIR (fixture host_modal_cache),
    not through a cache_directory parameter, so that the written SSP/OSP files hold no
    machine path.
    """
    path = tmp_path_factory.mktemp("host_case") / "host_case.toml"
    path.write_text(HOST_CASE.format(vehicle=vehicle_fmu.as_posix(), track=track_fmu.as_posix()))
    return path


@pytest.fixture(scope="module")
def host_modal_cache(track_cache_root: Path):
    """$RAILCOSIM_CACHE_DIR = the session's track cache root for one test module (the modal
    model of ci_track("rigid") is reduced there once per session)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("RAILCOSIM_CACHE_DIR", str(track_cache_root))
        yield track_cache_root


# -- reference solvers and the coupled regression (issue 6) ----------------------------------
@pytest.fixture(scope="session")
def reference_study(tmp_path_factory: pytest.TempPathFactory, vehicle_fmu: Path,
                    track_fmu: Path, track_cache_root: Path, ci_track):
    """Case files and memoised co-simulation / reference runs of the CI case
    (tests/reference_support.py), on the ci_track("stiff") model of the shared cache."""
    from reference_support import ReferenceStudy

    ci_track("stiff")  # reduced once per run into the shared cache
    ci_track("rigid")
    return ReferenceStudy(tmp_path_factory.mktemp("reference"), vehicle_fmu, track_fmu,
                          track_cache_root / "modal",
                          shared_folder(tmp_path_factory, "reference_runs"))


# -- the paper's study end to end (issue 7) --------------------------------------------------
@pytest.fixture(scope="session")
def paper_fmu_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Folder of the project FMUs as ``railcosim run`` builds them on demand
    (``railcosim.build.project_fmus``), built once per session."""
    from railcosim.build.project_fmus import ensure_project_fmus

    folder = tmp_path_factory.mktemp("paper_fmus")
    ensure_project_fmus(folder)
    return folder


@pytest.fixture(scope="session")
def ci_figures(tmp_path_factory: pytest.TempPathFactory, paper_fmu_dir: Path,
               track_cache_root: Path, ci_track) -> Path:
    """``railcosim figures --size ci`` run once per session: the three CI-sized runs
    (30 bays, probes at sleeper 15) and Figs. 3-7. Returns its output folder. While it runs,
    $RAILCOSIM_CACHE_DIR is the session's track cache root, so the modal models land in the
    shared session cache. Their models (30 bays, default modal settings: the cache keys of
    ci_track's) are taken from ci_track first, so that a model another worker is reducing
    is waited for, not reduced a second time."""
    from click.testing import CliRunner

    from railcosim.cli import main

    ci_track("stiff")
    ci_track("soft")
    out = tmp_path_factory.mktemp("ci_figures")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("RAILCOSIM_CACHE_DIR", str(track_cache_root))
        result = CliRunner().invoke(main, ["figures", "--size", "ci", "-o", str(out),
                                           "--fmu-dir", str(paper_fmu_dir), "--no-progress"])
    assert result.exit_code == 0, f"{result.output}\n{result.exception!r}"
    return out


# -- small case files of the file, folder and signal tests (test_bad_files, test_signals,
# test_run_folder) ---------------------------------------------------------------------------
def _oscillator_case_text(mass1: Path, mass2: Path, stop_time: float = 0.01,
                          directory: str | None = None) -> str:
    output = f'directory = "{directory}"\n' if directory is not None else ""
    return f"""
[simulation]
stop_time = {stop_time!r}
[step]
max_step = 1.0e-3
[coupling]
interface = ["coupling.*"]
[[fmu]]
name = "mass1"
path = "{Path(mass1).as_posix()}"
[[fmu]]
name = "mass2"
path = "{Path(mass2).as_posix()}"
[output]
{output}progress = false
"""


def _rigid16_case_text(stop_time: float, speed: float | None = None) -> str:
    vehicle = (f'[[fmu]]\nname = "vehicle"\n[fmu.parameters]\nspeed = {speed!r}\n'
               if speed is not None else "")
    initial = f"initial_speed = {speed!r}\n" if speed is not None else ""
    return f"""
[simulation]
stop_time = {stop_time!r}
[output]
progress = false
{vehicle}[[fmu]]
name = "track"
[fmu.parameters]
subsoil = "rigid"
bays = 16
irregularity = "none"
{initial}probe_sleeper = 8
probe_rail_x = 5.2
probe_soil_x = 4.875
"""


@pytest.fixture(scope="session")
def oscillator_case():
    """``oscillator_case(mass1, mass2, stop_time=0.01, directory=None)`` -> the TOML text of
    an orchestrator case of the two-mass oscillator FMUs at the paths given (interface
    ``coupling.*``, max step 1 ms, no progress bar; ``directory``: [output] directory)."""
    return _oscillator_case_text


@pytest.fixture(scope="session")
def rigid16_case():
    """``rigid16_case(stop_time, speed=None)`` -> the TOML text of a ``railcosim run`` case:
    the project FMUs' defaults on a 16-bay rigid-base smooth track (probes at sleeper 8 in the
    middle), no progress bar; ``speed`` (m/s) sets the vehicle's speed and the track's
    initial_speed."""
    return _rigid16_case_text
