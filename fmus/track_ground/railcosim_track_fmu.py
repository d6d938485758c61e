"""pythonfmu script of the railcosim track-ground FMU (FMI 2.0 co-simulation).

Thin adapter: every variable and every FMI call is forwarded to
:class:`railcosim_fmus.track_ground.fmu_core.TrackFmuCore`. The module name is unique
(``railcosim_track_fmu``) because pythonfmu imports each FMU script as a top-level module and two
FMUs whose scripts share a name cannot live in one process.

Imports: pythonfmu puts the FMU's ``resources`` folder first on ``sys.path`` before importing
this module. The build packs the physics as ``resources/railcosim_fmus/track_ground``
(``railcosim_fmus`` is a namespace package, so the ``railcosim_fmus`` folders of several project
FMUs merge). All imports are done here at import time, so the FMU keeps working if its extracted
folder is removed later.

Resources: ``railcosim_track.json`` fixes the number of contacts at build time
(``{"contact_count": 2}``; 2 if the file is absent) and ``irregularity_default.csv`` is the
profile used for ``irregularity = 'default'``.

The FMI glue (state machine, guarded getters and setters, discard, state save/restore, what status
a host sees) is the shared adapter :mod:`railcosim_fmus.fmi_adapter.glue`, packed into the FMU
under a versioned name by ``railcosim.build.fmubuild``.
"""

from __future__ import annotations

import json
from pathlib import Path

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status
from railcosim_fmus.fmi_adapter import glue as adapter
from railcosim_fmus.track_ground.fmu_core import DEFAULT_CONTACT_COUNT, TrackFmuCore

CONFIG_FILE = "railcosim_track.json"
DEFAULT_PROFILE_FILE = "irregularity_default.csv"
MODEL_NAME = "railcosim_track"


def _read_contact_count(resources: str | None) -> int:
    if resources:
        config = Path(resources) / CONFIG_FILE
        if config.is_file():
            return int(json.loads(config.read_text())["contact_count"])
    return DEFAULT_CONTACT_COUNT


@adapter.fmi_callbacks
class RailcosimTrack(Fmi2Slave):  # literal: pythonfmu's C layer finds the class by this line
    author = "railcosim"
    description = (
        "Modal track-ground model (rail, pads, sleepers, ballast, layered subsoil) under moving "
        "wheel loads, with rail irregularity; z downward, SI units, force positive in "
        "compression"
    )
    do_step = adapter.do_step  # exception -> logged reason + fmi2Discard

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = MODEL_NAME
        profile = Path(self.resources) / DEFAULT_PROFILE_FILE if self.resources else None
        core = TrackFmuCore(_read_contact_count(self.resources), default_profile=profile,
                            log=lambda message: self.log(message.replace("%", "%%"),
                                                         Fmi2Status.ok))
        adapter.attach(self, core)
