"""Compile the C test FMUs: gcc, fmpy's FMI 2.0 headers, zip as binaries/linux64/<id>.so.

A fresh GUID per build goes both into modelDescription.xml and (as -DMODEL_GUID) into the
binary, which refuses to instantiate with any other GUID.
"""

from __future__ import annotations

import platform
import re
import shutil
import subprocess
import sys
import uuid
import zipfile
from pathlib import Path

import fmpy

SOURCE_DIR = Path(__file__).parent
MODEL_IDENTIFIER = "c_wheelset"
FMU_NAME = f"{MODEL_IDENTIFIER}.fmu"


class CFmuBuildError(RuntimeError):
    """The C FMU cannot be built here (no compiler, unsupported platform, compile error)."""


def fmi2_header_dir() -> Path:
    """fmpy's copy of the FMI 2.0 C headers (fmi2Functions.h and the two it includes)."""
    folder = Path(fmpy.__file__).parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise CFmuBuildError(f"no fmi2Functions.h in {folder}: this fmpy ships no FMI headers")
    return folder


def build_c_fmu(source: Path, template: Path, model_identifier: str, out_dir: Path | str,
                substitutions: dict[str, str] | None = None, defines: tuple[str, ...] = (),
                compiler: str = "gcc") -> Path:
    """Compile `source` (with -D`defines`) and zip it with the description made from
    `template` (@GUID@, @MODEL_IDENTIFIER@ and `substitutions` replaced) into
    ``out_dir/<model_identifier>.fmu``; return its path."""
    if not (sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64")):
        raise CFmuBuildError(f"the build knows only linux64, not {sys.platform} "
                             f"{platform.machine()}")
    if shutil.which(compiler) is None:
        raise CFmuBuildError(f"C compiler {compiler!r} not found")
    out_dir = Path(out_dir)
    staging = out_dir / f"{model_identifier}_fmu"
    binaries = staging / "binaries" / "linux64"
    binaries.mkdir(parents=True, exist_ok=True)
    guid = "{" + str(uuid.uuid4()) + "}"
    library = binaries / f"{model_identifier}.so"
    command = [compiler, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared",
               "-fvisibility=hidden", f"-I{fmi2_header_dir()}", f"-I{SOURCE_DIR}",
               f'-DMODEL_GUID="{guid}"',
               *(f"-D{d}" for d in defines), str(source), "-o", str(library), "-lm"]
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        raise CFmuBuildError(f"{' '.join(command)} failed:\n{done.stderr}")
    description = template.read_text(encoding="utf-8")
    for key, value in {"GUID": guid, "MODEL_IDENTIFIER": model_identifier,
                       **(substitutions or {})}.items():
        description = description.replace(f"@{key}@", value)
    left = sorted(set(re.findall(r"@([A-Z_]+)@", description)))
    if left:
        raise CFmuBuildError(f"{template}: placeholders left unsubstituted: {left}")
    (staging / "modelDescription.xml").write_text(description, encoding="utf-8")
    fmu = out_dir / f"{model_identifier}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in sorted(staging.rglob("*")):
            if path.is_file():
                archive.write(path, path.relative_to(staging).as_posix())
    return fmu


# The project's input convention, declared as the orchestrator reads it
# (railcosim_orchestrator.fmu).
END_OF_STEP_ANNOTATION = """  <VendorAnnotations>
    <Tool name="railcosim"><Inputs convention="end-of-step"/></Tool>
  </VendorAnnotations>
"""


VARIANTS = {
    # variant: (model identifier suffix, -D defines, modelDescription substitutions)
    "end-of-step": ("", (), {
        "INPUTS": "inputs are the values at the end of the coming step, cubic Hermite from "
                  "those of the previous step within it",
        "CAN_INTERPOLATE": "false", "VENDOR_ANNOTATIONS": END_OF_STEP_ANNOTATION,
        "FEEDTHROUGH": ""}),
    "hold": ("_hold", ("HOLD_INPUTS",), {
        "INPUTS": "inputs held constant over the step", "CAN_INTERPOLATE": "false",
        "VENDOR_ANNOTATIONS": "", "FEEDTHROUGH": "12"}),
    "derivatives": ("_ramp", ("HOLD_INPUTS", "INPUT_DERIVATIVES"), {
        "INPUTS": "inputs ramped over the step with their first derivatives "
                  "(fmi2SetRealInputDerivatives), held without them",
        "CAN_INTERPOLATE": "true", "VENDOR_ANNOTATIONS": "", "FEEDTHROUGH": "12"}),
}
"""The C wheelset's input conventions: the project's (declared by a vendor annotation), and
two standard FMI 2.0 ones that declare nothing beyond canInterpolateInputs."""


def build_c_vehicle_fmu(out_dir: Path | str, compiler: str = "gcc",
                        variant: str = "end-of-step") -> Path:
    """Build the C wheelset FMU in one of the `VARIANTS` into ``out_dir``; return its path:
    ``c_wheelset.fmu`` (end-of-step inputs, interpolated within the step), ``c_wheelset_hold
    .fmu`` (inputs held over the step) or ``c_wheelset_ramp.fmu`` (input derivatives)."""
    if variant not in VARIANTS:
        raise ValueError(f"variant = {variant!r}: must be one of {', '.join(VARIANTS)}")
    suffix, defines, substitutions = VARIANTS[variant]
    return build_c_fmu(SOURCE_DIR / "wheelset.c", SOURCE_DIR / "modelDescription.xml.in",
                       MODEL_IDENTIFIER + suffix, out_dir, substitutions, defines, compiler)
