"""Compile the held-input C track FMU (rail_support.c) with the C vehicle FMU's build."""

from __future__ import annotations

from pathlib import Path

from c_vehicle_fmu.build import build_c_fmu

SOURCE_DIR = Path(__file__).parent
MODEL_IDENTIFIER = "c_rail_support"


def build_c_track_fmu(out_dir: Path | str, compiler: str = "gcc") -> Path:
    """Build ``c_rail_support.fmu`` into ``out_dir`` and return its path."""
    return build_c_fmu(SOURCE_DIR / "rail_support.c", SOURCE_DIR / "modelDescription.xml.in",
                       MODEL_IDENTIFIER, out_dir, compiler=compiler)
