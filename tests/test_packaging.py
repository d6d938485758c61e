"""The installed import names (pyproject.toml, README "Import names"): every package of the
source tree is installed, under the unique names railcosim, railcosim_fmus.* and
railcosim_orchestrator, and nothing is installed under the generic folder names."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _setuptools() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def _import_name(folder: Path) -> str:
    """The import name of a source folder under the package-dir mapping of pyproject.toml."""
    mapping = {source: name for name, source in _setuptools()["package-dir"].items()}
    parts = folder.relative_to(ROOT).parts
    top = mapping.get(parts[0], parts[0])
    return ".".join((top, *parts[1:]))


def test_every_source_package_is_installed_under_its_unique_name():
    folders = [init.parent for top in ("railcosim", "fmus", "orchestrator")
               for init in (ROOT / top).rglob("__init__.py")]
    expected = sorted(_import_name(folder) for folder in folders)
    assert sorted(_setuptools()["packages"]) == expected
    assert all(name.split(".")[0] in ("railcosim", "railcosim_fmus", "railcosim_orchestrator")
               for name in expected)


def test_the_generic_names_are_not_importable_from_the_install():
    """Outside the source tree (whose folders are on sys.path only when Python starts there),
    'fmus' and 'orchestrator' do not resolve to this project, so another distribution's
    package of that name cannot clash with it; the unique names resolve to the source
    folders."""
    for name, folder in (("railcosim_fmus.vehicle", "fmus/vehicle"),
                         ("railcosim_orchestrator", "orchestrator")):
        spec = importlib.util.find_spec(name)
        assert spec is not None and spec.origin is not None
        assert Path(spec.origin).parent == ROOT / folder
    saved = list(sys.path)
    try:
        sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != ROOT]
        for generic in ("fmus", "orchestrator"):
            spec = importlib.util.find_spec(generic)
            assert spec is None or not str(spec.origin or "").startswith(str(ROOT)), generic
    finally:
        sys.path[:] = saved


def test_a_build_leaves_the_installed_packages_in_place(tmp_path):
    """Building an FMU in a process that has not imported its physics yet: afterwards the
    packages resolve to the source tree, not to the build's deleted staging folder (the staged
    resources are a namespace portion that would precede an editable install's)."""
    import subprocess

    script = (
        "import importlib.util, sys\n"
        "from railcosim.build.fmubuild import build_project_fmu\n"
        f"build_project_fmu('track_ground', {str(tmp_path)!r})\n"
        "for name in ('railcosim_fmus.track_ground', 'railcosim_fmus.common'):\n"
        "    print(importlib.util.find_spec(name).origin)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr
    origins = [Path(line) for line in done.stdout.splitlines()[-2:]]
    assert origins == [ROOT / "fmus" / "track_ground" / "__init__.py",
                       ROOT / "fmus" / "common" / "__init__.py"]
